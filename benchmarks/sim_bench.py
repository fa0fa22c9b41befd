"""Simulator benchmark: one hour of 100 Hz IMU with every stream, simulated and written to MCAP.

    python benchmarks/sim_bench.py [--scenario trolley-rect] [--duration 3600]

Target: at most 10 s on the project's 2-core machine.
"""

from __future__ import annotations

import argparse
import os
import tempfile
import time

from gins.io import write_log
from gins.sim import simulate


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenario", default="trolley-rect")
    ap.add_argument("--duration", type=float, default=3600.0)
    args = ap.parse_args()
    t0 = time.perf_counter()
    lg = simulate(args.scenario, duration=args.duration, imu_rate=100.0, seed=0)
    t1 = time.perf_counter()
    with tempfile.TemporaryDirectory() as d:
        path = os.path.join(d, "sim.mcap")
        write_log(lg, path)
        t2 = time.perf_counter()
        size = os.path.getsize(path)
    n = sum(len(df) for df in lg.streams.values())
    print(f"scenario {args.scenario}, {args.duration:.0f} s at 100 Hz: {len(lg.streams)} streams, "
          f"{n} samples, {size / 1e6:.1f} MB")
    print(f"simulate: {t1 - t0:.2f} s   write MCAP: {t2 - t1:.2f} s   total: {t2 - t0:.2f} s "
          f"(target <= 10 s)")


if __name__ == "__main__":
    main()
