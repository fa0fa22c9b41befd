"""First run after ``pip install``: ``gins process`` and ``gins pipeline`` with an empty numba cache,
as a user gets it (``GINS_JIT`` unset: a small job runs its kernels as Python, ``gins.kernels``), with
the compile forced (``GINS_JIT=on``: every kernel compiled, what a first job too big for Python pays),
and with the cache that compile left (kernels loaded), in the same run.

    python benchmarks/first_run_bench.py [--log sample_logs/trolley-rect.mcap]

The log is aligned first (``gins align``, with a cache of its own), so that the ``process`` figure is
the filter's kernels alone; ``pipeline`` then starts from the MCAP file with a fresh cache again
(align, the three INS filters, the smoother, the report). Prints wall and CPU seconds (user + system
of the command); the machine has two shared cores, so the CPU time and the ratios are the figures to
compare. Goal: the first command <= 10 s.
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PROFILE = ROOT / "calibration" / "estimated.toml"


def timed(args: list[str], cache: Path, jit: str = "auto") -> tuple[float, float]:
    """(wall, CPU) seconds of ``python -m gins.cli.main ARGS`` with ``NUMBA_CACHE_DIR=cache`` and
    ``GINS_JIT=jit``."""
    env = dict(os.environ, NUMBA_CACHE_DIR=str(cache), PYTHONPATH=str(ROOT), GINS_JIT=jit)
    t0, c0 = time.perf_counter(), os.times()
    r = subprocess.run([sys.executable, "-m", "gins.cli.main", "-q", *args], cwd=ROOT, env=env, capture_output=True,
                       text=True)
    wall, c1 = time.perf_counter() - t0, os.times()
    if r.returncode:
        raise SystemExit(f"gins {' '.join(args)}: {(r.stderr.strip().splitlines() or ['failed'])[-1]}")
    return wall, (c1.children_user - c0.children_user) + (c1.children_system - c0.children_system)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--log", default="sample_logs/trolley-rect.mcap")
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as d:
        d = Path(d)
        timed(["align", args.log, "-o", str(d / "aligned")], d / "cache-align")
        res = {}
        for name, cmd in (("process", ["process", str(d / "aligned"), "-p", str(PROFILE), "-o", str(d / "nav")]),
                          ("pipeline", ["pipeline", args.log, "-o", str(d / "out")])):
            first = timed(cmd, d / f"cache-{name}-auto")
            compiled = timed(cmd, d / f"cache-{name}", "on")
            warm = timed(cmd, d / f"cache-{name}")
            res[name] = first, compiled, warm
    log = Path(args.log).name
    for name, ((fw, fc), (cw, cc), (ww, wc)) in res.items():
        print(f"gins {name} on {log}: first run (empty numba cache) {fw:.1f} s wall, {fc:.1f} s CPU "
              f"(goal <= 10 s); the same with the compile forced (GINS_JIT=on) {cw:.1f} s wall, {cc:.1f} s CPU; "
              f"cache warm {ww:.1f} s wall, {wc:.1f} s CPU (first/warm {fc / wc:.1f}x, compiled/warm {cc / wc:.0f}x)")


if __name__ == "__main__":
    main()
