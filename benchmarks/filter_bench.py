"""Filter benchmark: ekf-rk4 over one hour of 100 Hz IMU, magnetometer 10 Hz, speed 1 Hz,
from a Parquet folder to a Parquet folder.

    python benchmarks/filter_bench.py [--duration 3600] [--filter ekf-rk4]

Target: at most 10 s on the project's 2-core machine. The first run of a fresh
checkout compiles the kernels (numba caches them; later runs load the cache).
"""

from __future__ import annotations

import argparse
import os
import tempfile
import time

from gins.align import align
from gins.io import read_log, write_log
from gins.nav.filters import run_filter
from gins.sim import simulate
from gins.sim.defaults import SIM_TRUTH


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--duration", type=float, default=3600.0)
    ap.add_argument("--filter", default="ekf-rk4")
    args = ap.parse_args()
    lg = simulate("trolley-rect", duration=args.duration, imu_rate=100.0, aiding_rate=10.0, seed=0, clean=False,
                  truth_rate=1.0)
    lg.streams.pop("truth")
    al = align(lg, offsets={"ahrs": -0.35, "mag": 0.12, "gps": -0.2}).log
    with tempfile.TemporaryDirectory() as d:
        src, dst = os.path.join(d, "in"), os.path.join(d, "out")
        write_log(al, src)
        t_warm = time.perf_counter()
        run_filter(read_log(src), SIM_TRUTH, args.filter)  # loads (or compiles) the kernels
        t_warm = time.perf_counter() - t_warm
        t0 = time.perf_counter()
        lg2 = read_log(src)
        res = run_filter(lg2, SIM_TRUTH, args.filter)
        out = type(lg2)()
        out.add("nav", res.nav)
        write_log(out, dst)
        el = time.perf_counter() - t0
    n = len(res.nav)
    print(f"{args.filter}: {args.duration:.0f} s at 100 Hz ({n} IMU epochs, mag 10 Hz, speed 1 Hz), "
          f"Parquet to Parquet in {el:.2f} s (target <= 10 s); {el / n * 1e6:.1f} us per epoch")
    print(f"first call (kernel load or compile): {t_warm:.2f} s")


if __name__ == "__main__":
    main()
