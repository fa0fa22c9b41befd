"""Run every benchmark and write the README's performance table from their output.

    python benchmarks/run_all.py [--only NAME ...] [--check]

``--only`` runs the benchmarks named and replaces their rows; the other rows stay as they were
(each row carries the load average of its own run).

Each benchmark prints what it measured with the peer it is measured against, in the same run
(allantools, mcap_ros2, the kernel before a rebuild, the basestation's linear dead reckoning); the
table between ``<!-- begin:performance -->`` and ``<!-- end:performance -->`` in README.md holds
those lines as printed (no hand-copied numbers), with the machine's load average at the time:
the machine has two cores, shared, so compare ratios within a row, not rows across runs.
"""

from __future__ import annotations

import argparse
import os
import re
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
README = ROOT / "README.md"

# name -> (what is measured, the command's arguments after python, how many of the last lines to keep)
BENCHES: dict[str, tuple[str, list[str], int]] = {
    "startup": ("start-up: gins --help, gins info", ["benchmarks/startup_bench.py"], 1),
    "io": ("MCAP and Parquet read/write of 10^6 Imu messages, against mcap_ros2", ["benchmarks/io_bench.py"], 6),
    "first_run": ("first run after pip install: gins process and gins pipeline with an empty numba cache (a "
                  "small job's kernels as Python), with the compile forced, against the warm cache",
                  ["benchmarks/first_run_bench.py"], 2),
    "filter": ("gins process: ekf-rk4 over 1 h of 100 Hz IMU, core and end to end, against the kernel before "
               "its rebuild", ["benchmarks/filter_bench.py"], 3),
    "allan": ("gins calibrate allan end to end, 12 h at 100 Hz x 6 axes, against allantools",
              ["benchmarks/allan_bench.py", "--hours", "12"], 4),
    "sim": ("gins simulate, 1 h at 100 Hz, every stream, to MCAP", ["benchmarks/sim_bench.py"], 3),
    "align": ("gins align: clock offsets against the simulator's truth", ["benchmarks/align_bench.py"], 6),
    "heading": ("the dead reckoning's heading source on SG167 (mission magnetometer fit)",
                ["benchmarks/heading_bench.py"], 4),
    "mission": ("gins pipeline on a 200-dive Seaglider mission (dr), against the basestation's linear DR",
                ["benchmarks/mission_bench.py", "--dives", "200", "--jobs", "2"], 2),
    "memory": ("peak memory of gins process against log length (Parquet and MCAP input, with and without the "
               "smoother), against a one-minute log", ["benchmarks/memory_bench.py", "--hours", "1", "6", "24"], 17),
    "memory_convert": ("peak memory of gins convert against log length (Parquet folder to MCAP, MCAP to Parquet), "
                       "against a one-minute log",
                       ["benchmarks/memory_bench.py", "--command", "convert", "--hours", "1", "6"], 8),
}


def run(name: str) -> tuple[str, str, str]:
    what, args, keep = BENCHES[name]
    load = os.getloadavg()[0]
    t0 = time.perf_counter()
    r = subprocess.run([sys.executable, *args], cwd=ROOT, capture_output=True, text=True)
    took = time.perf_counter() - t0
    if r.returncode:
        tail = (r.stderr.strip().splitlines() or ["(no message)"])[-1]
        return what, " ".join(["python", *args]), f"failed: {tail}"
    lines = [ln.strip() for ln in r.stdout.strip().splitlines() if ln.strip()][-keep:]
    result = "<br>".join(ln.replace("|", "/") for ln in lines)
    return what, " ".join(["python", *args]), f"{result}<br>(ran {took:.0f} s, load average {load:.1f})"


def replace(text: str, table: str) -> str:
    pat = re.compile(r"(<!-- begin:performance -->\n)(?:.*?\n)?(<!-- end:performance -->)", re.S)
    if not pat.search(text):
        raise SystemExit("README.md has no <!-- begin:performance --> ... <!-- end:performance --> block")
    return pat.sub(lambda m: m.group(1) + table + "\n" + m.group(2), text)


def current_rows(text: str) -> dict[str, str]:
    """The README table's rows as they stand, by the benchmark's ``what`` (first column)."""
    m = re.search(r"<!-- begin:performance -->\n(.*?)<!-- end:performance -->", text, re.S)
    rows = {}
    for line in (m.group(1) if m else "").splitlines()[2:]:
        cells = line.split(" | ")
        if line.startswith("| ") and len(cells) >= 3:
            rows[cells[0][2:]] = line
    return rows


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--only", nargs="*", choices=list(BENCHES),
                    help="run these only: their rows are replaced, the others' kept as they stand")
    ap.add_argument("--check", action="store_true", help="print the table, do not write README.md")
    args = ap.parse_args()
    text = README.read_text()
    kept = current_rows(text) if args.only else {}
    rows = ["| benchmark | command | result, as the benchmark printed it |", "| --- | --- | --- |"]
    for name in BENCHES:
        what = BENCHES[name][0]
        if args.only and name not in args.only:
            if what in kept:
                rows.append(kept[what])
            continue
        what, cmd, result = run(name)
        print(f"{name}: {result}", flush=True)
        rows.append(f"| {what} | `{cmd}` | {result} |")
    table = "\n".join(rows)
    print(table)
    if not args.check:
        README.write_text(replace(text, table))


if __name__ == "__main__":
    main()
