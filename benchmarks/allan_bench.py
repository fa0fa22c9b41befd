"""``gins calibrate allan`` end to end against allantools ``oadev``, measured in the same run.

    python benchmarks/allan_bench.py [--hours 12] [--rate 100]

Writes a static-bench log (the simulator, six axes) to a temporary MCAP, then times
``gins calibrate allan LOG -o profile.toml`` in a subprocess (start-up, read, checks,
ADEV, the fit of six axes, the profile written) and allantools' ``oadev`` on the same
six in-memory axes at the same cluster times (its read not counted). Prints both times
and the ratio allantools / gins (goal >= 3x), the same for CPU time (user + system: the
steadier figure on a shared machine), and the largest relative difference of the ADEVs
(ours from ``gins.calib.allan.oavar``).
"""

from __future__ import annotations

import argparse
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np


def _children_cpu() -> float:
    r = resource.getrusage(resource.RUSAGE_CHILDREN)
    return r.ru_utime + r.ru_stime


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--hours", type=float, default=12.0)
    ap.add_argument("--rate", type=float, default=100.0)
    args = ap.parse_args()
    import allantools

    from gins.calib import allan
    from gins.io import write_log
    from gins.sim import simulate

    with tempfile.TemporaryDirectory() as tmp:
        log_path = Path(tmp) / "bench.mcap"
        lg = simulate("static-bench", duration=args.hours * 3600, seed=1, clean=False, truth_rate=1,
                      imu_rate=args.rate)
        lg.streams = {"imu": lg["imu"]}
        write_log(lg, log_path)
        cols = [f"{s}_{a}" for s in ("gyro", "accel") for a in "xyz"]
        y = lg["imu"][cols].to_numpy()
        del lg
        tau0 = 1 / args.rate
        ms = allan.cluster_sizes(len(y), 10)
        # warm the numba cache (a first run after install compiles; not what is measured here)
        subprocess.run([sys.executable, "-c", "from gins.calib import allan; import numpy as np; "
                        "allan.oavar(np.random.default_rng(0).standard_normal((5000, 6)), 0.01, np.array([1, 10]))"],
                       check=True)
        c0, t0 = _children_cpu(), time.perf_counter()
        subprocess.run(["gins", "-q", "calibrate", "allan", str(log_path), "-o", str(Path(tmp) / "p.toml")],
                       check=True, stdout=subprocess.DEVNULL)
        t_gins, c_gins = time.perf_counter() - t0, _children_cpu() - c0
        c0, t0 = time.process_time(), time.perf_counter()
        theirs = np.empty((len(ms), 6))
        for a in range(6):
            _, ad, _, _ = allantools.oadev(y[:, a], rate=args.rate, data_type="freq", taus=ms * tau0)
            theirs[:, a] = ad
        t_at, c_at = time.perf_counter() - t0, time.process_time() - c0
        ours = np.sqrt(allan.oavar(y, tau0, ms))
        rel = float(np.max(np.abs(ours / theirs - 1)))
    print(f"{len(y)} samples ({args.hours:g} h at {args.rate:g} Hz) x 6 axes, {len(ms)} cluster times")
    print(f"gins calibrate allan, end to end: {t_gins:.2f} s (CPU {c_gins:.2f} s)")
    print(f"allantools oadev, 6 axes:         {t_at:.2f} s (CPU {c_at:.2f} s)")
    print(f"ratio allantools/gins: {t_at / t_gins:.2f}x (goal >= 3x; CPU time {c_at / c_gins:.2f}x); "
          f"ADEV max rel. difference {rel:.1e}")


if __name__ == "__main__":
    main()
