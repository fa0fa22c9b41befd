"""Start-up of the command line: ``gins --help`` and ``gins info`` on a bundled log, best of 5,
against the interpreter's own start (``python -c pass``) in the same run.

    python benchmarks/startup_bench.py

Prints the wall time (goal: ``gins --help`` <= 0.3 s, ``gins info`` on a small log <= 0.6 s)
and the CPU time (user + system) of each; on a machine shared with other work the CPU time
is the steadier figure.
"""

from __future__ import annotations

import resource
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def _children_cpu() -> float:
    r = resource.getrusage(resource.RUSAGE_CHILDREN)
    return r.ru_utime + r.ru_stime


def best(args: list[str], n: int = 5) -> tuple[float, float]:
    """(best wall time, best CPU time) of ``n`` runs [s]."""
    wall, cpu = [], []
    for _ in range(n):
        c0, t0 = _children_cpu(), time.perf_counter()
        subprocess.run(args, cwd=ROOT, capture_output=True, check=True)
        wall.append(time.perf_counter() - t0)
        cpu.append(_children_cpu() - c0)
    return min(wall), min(cpu)


def main() -> None:
    py, py_cpu = best([sys.executable, "-c", "pass"])
    helps, helps_cpu = best([sys.executable, "-m", "gins.cli.main", "--help"])
    info, info_cpu = best([sys.executable, "-m", "gins.cli.main", "info", "sample_logs/trolley-rect.mcap"])
    print(f"python -c pass {py:.2f} s; gins --help {helps:.2f} s ({helps / py:.1f}x the interpreter); "
          f"gins info on trolley-rect.mcap {info:.2f} s ({info / py:.1f}x); CPU time: {py_cpu:.2f} s, "
          f"{helps_cpu:.2f} s, {info_cpu:.2f} s")


if __name__ == "__main__":
    main()
