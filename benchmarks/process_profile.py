"""Where ``gins process`` spends its CPU time: seconds per part of one run, end to end.

    python benchmarks/process_profile.py ALIGNED [-p PROFILE] [gins process options ...]

Runs ``gins -q process ALIGNED -p PROFILE -o TMP`` in this process (the command line's own code
path) with the parts' functions wrapped in timers on the CPU clock of the thread that runs them
(``time.thread_time``: the filter's kernel, the next window's measurements and the chunks'
solution tables run on threads of their own, at the same time), and prints their seconds: the
interpreter's start-up, the imports, reading the input, the set-up, the first compiled call
(numba's start and its cache load), the measurement tables, the kernel, the solution tables, the
Parquet output; then the process's CPU time (user + system, every thread) and its wall time.
Parts absent from the code measured (an older checkout) print as 0. Not a benchmark of its own
(no peer): run it on the same log before and after a change, at the lowest load you can get.
"""

from __future__ import annotations

import time

T_START = time.process_time()   # the interpreter's start-up, before this module ran
W_START = time.perf_counter()

import argparse  # noqa: E402
import collections  # noqa: E402
import functools  # noqa: E402
import importlib  # noqa: E402
import resource  # noqa: E402
import sys  # noqa: E402
import tempfile  # noqa: E402
import threading  # noqa: E402
from pathlib import Path  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
CPU: dict[str, float] = collections.defaultdict(float)
CALLS: collections.Counter = collections.Counter()

# (module, attribute, label): the parts, in the order a run meets them
PARTS = [
    ("gins.cli.process", "open_aligned", "read the input into the filter's tables"),
    ("gins.nav.filters", "_setup", "set-up (scan of the log, fixes, declination, layout)"),
    ("gins.nav.filters", "_prior_and_noise", "first compiled call (numba's start, cache load)"),
    ("gins.nav.windows", "Windows.measurements", "measurement tables"),
    ("gins.nav.engine", "run_chunk", "filter kernel (engine.run_chunk)"),
    ("gins.nav.filters", "solution_columns", "solution tables"),
    ("gins.nav.filters", "solution_table", "solution tables"),
    ("gins.io.parquet", "StreamWriter.write", "Parquet output: the chunks as arrow tables"),
    ("pyarrow.parquet", "ParquetWriter.write_table", "Parquet output: row groups encoded, compressed, written"),
    ("gins.io.parquet", "StreamWriter.close", "Parquet output: row groups encoded, compressed, written"),
]


_LOCAL = threading.local()


def _timed(f, label: str):
    """``f`` timed on its thread's CPU clock, less the time of the timed calls inside it (each
    second counted once, in the innermost part)."""
    @functools.wraps(f)
    def g(*args, **kw):
        stack = _LOCAL.__dict__.setdefault("stack", [])
        stack.append(0.0)   # the time of the timed calls inside this one
        c = time.thread_time()
        try:
            return f(*args, **kw)
        finally:
            spent = time.thread_time() - c
            inner = stack.pop()
            CPU[label] += spent - inner
            CALLS[label] += 1
            if stack:
                stack[-1] += spent
    return g


def _wrap(module: str, attr: str, label: str) -> None:
    mod = importlib.import_module(module)
    owner, name = (mod, attr) if "." not in attr else (getattr(mod, attr.split(".")[0]), attr.split(".")[1])
    f = getattr(owner, name, None)
    if f is not None:
        setattr(owner, name, _timed(f, label))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("aligned")
    ap.add_argument("-p", "--profile", default=str(ROOT / "calibration" / "sim-truth.toml"))
    args, rest = ap.parse_known_args()
    c = time.process_time()
    import gins.cli.main as cli_main
    importlib.import_module("gins.cli.process")
    importlib.import_module("gins.nav.filters")
    imports = time.process_time() - c
    for module, attr, label in PARTS:
        _wrap(module, attr, label)
    with tempfile.TemporaryDirectory() as tmp:
        c = time.process_time()
        try:
            cli_main.cli.main(["-q", "process", args.aligned, "-p", args.profile, "-o", str(Path(tmp) / "nav"), *rest],
                              prog_name="gins", standalone_mode=False)
        except SystemExit:
            pass
        command = time.process_time() - c
    ru = resource.getrusage(resource.RUSAGE_SELF)
    total, wall = ru.ru_utime + ru.ru_stime, time.perf_counter() - W_START
    rows = [("interpreter start-up", T_START), ("imports (click, numpy, pyarrow, numba, scipy, gins)", imports)]
    rows += [(label, CPU[label]) for label in dict.fromkeys(label for _, _, label in PARTS)]
    parts = sum(v for k, v in rows[2:])
    print(f"gins process {args.aligned}: CPU seconds per part (each on its own thread's clock)")
    for label, v in rows:
        print(f"  {v:6.3f}  {label}")
    print(f"  {command - parts:6.3f}  the rest of the command (every thread)")
    print(f"  {total:6.3f}  process CPU (user {ru.ru_utime:.2f} + system {ru.ru_stime:.2f}, every thread); "
          f"wall {wall:.2f} s; peak RSS {ru.ru_maxrss / 1024:.0f} MB", flush=True)
    sys.stdout.flush()


if __name__ == "__main__":
    main()
