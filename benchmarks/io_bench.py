"""I/O benchmark: write and read 10^6 sensor_msgs/msg/Imu messages.

Prints, from one run, our MCAP write and read times, the ratio of our read time
to ``mcap_ros2``'s ``iter_decoded_messages`` on the same file (decoding every
message), and Parquet write/read rows per second.

    python benchmarks/io_bench.py [--n 1000000] [--ros2-sample 200000]

``--ros2-sample`` decodes only the first N messages with mcap_ros2 and scales
its time to the whole file (it costs ~30 us a message); pass 0 to decode all.
"""

from __future__ import annotations

import argparse
import os
import tempfile
import time

import numpy as np
import pandas as pd

from gins.io import Log, read_log, write_log


def make_log(n: int) -> Log:
    rng = np.random.default_rng(1)
    t = 1_700_000_000 * 10**9 + np.arange(n, dtype=np.int64) * 10_000_000
    cols = {c: rng.standard_normal(n) for c in
            ["gyro_x", "gyro_y", "gyro_z", "accel_x", "accel_y", "accel_z"]}
    lg = Log()
    lg.add("imu", pd.DataFrame({"t": t, **cols}))
    return lg


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=1_000_000)
    ap.add_argument("--ros2-sample", type=int, default=200_000)
    args = ap.parse_args()
    lg = make_log(args.n)
    with tempfile.TemporaryDirectory() as d:
        path = os.path.join(d, "imu.mcap")
        t0 = time.perf_counter()
        write_log(lg, path)
        t_write = time.perf_counter() - t0
        size = os.path.getsize(path)

        t0 = time.perf_counter()
        back = read_log(path)
        t_read = time.perf_counter() - t0
        assert len(back["imu"]) == args.n

        from mcap_ros2.reader import read_ros2_messages

        limit = args.ros2_sample or args.n
        t0 = time.perf_counter()
        k = 0
        for m in read_ros2_messages(path):
            _ = m.ros_msg.angular_velocity.x
            k += 1
            if k >= limit:
                break
        t_ros2 = (time.perf_counter() - t0) * args.n / k

        pq_dir = os.path.join(d, "pq")
        t0 = time.perf_counter()
        write_log(lg, pq_dir)
        t_pw = time.perf_counter() - t0
        t0 = time.perf_counter()
        read_log(pq_dir)
        t_pr = time.perf_counter() - t0

    n = args.n
    print(f"messages:                  {n} sensor_msgs/msg/Imu ({size / 1e6:.1f} MB MCAP, zstd)")
    print(f"gins MCAP write:           {t_write:.3f} s  ({n / t_write:,.0f} msg/s)")
    print(f"gins MCAP read+decode:     {t_read:.3f} s  ({t_read / n * 1e6:.3f} us/msg)")
    scaled = f" (scaled from {k})" if k < n else ""
    print(f"mcap_ros2 read+decode:     {t_ros2:.3f} s  ({t_ros2 / n * 1e6:.3f} us/msg){scaled}")
    print(f"read speed-up vs mcap_ros2: {t_ros2 / t_read:.1f}x  (target >= 50x)")
    print(f"Parquet write:             {n / t_pw:,.0f} rows/s")
    print(f"Parquet read:              {n / t_pr:,.0f} rows/s  (target >= 1e6 rows/s)")


if __name__ == "__main__":
    main()
