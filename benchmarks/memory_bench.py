"""Peak memory of ``gins process`` against log length: a glider log of 1, 6 (and 24) hours at
100 Hz IMU, magnetometer 10 Hz, speed, depth and GPS 1 Hz, aligned, read from a Parquet folder
and from an MCAP file, run with and without ``--smooth``; each run in its own process, its peak
resident set size read from ``wait4``. The peer is the same command on a one-minute log (what
the interpreter, the libraries and the compiled kernels take before any data), and each peak is
also given as a ratio to the 1 h one of the same input: bounded memory means a ratio near 1.
``--command convert`` measures ``gins convert`` instead, both ways (the Parquet folder to MCAP,
the MCAP file to a Parquet folder).

    python benchmarks/memory_bench.py [--command process|convert] [--hours 1 6 24]
        [--input parquet mcap] [--modes no-smooth smooth] [--cache /tmp/gins-membench]

The logs are simulated once (``gins simulate glider-sawtooth``, then ``gins align``), converted
to MCAP (``gins convert``: the aligned log, zstd chunks of 1 MiB) and kept in the cache folder.
24 h (measured, load 6 on the two cores): 182 MB of Parquet, 471 MB of MCAP; the simulator makes
it whole in memory, 34-38 s of CPU and a 4.9-5.4 GB peak (its trajectory's smooth steps are
evaluated only where they change, else the quadrature over a day's 75 pitch steps alone took
minutes); ``gins align`` 17 s of CPU and 1.1 GB, ``gins convert`` 19 s and 0.3 GB.
Target (issue 14): at most 500 MB for any length, smoother included.
"""

from __future__ import annotations

import argparse
import os
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PROFILE = ROOT / "calibration" / "sim-truth.toml"


def _gins(*args: str) -> list[str]:
    return [sys.executable, "-m", "gins.cli.main", *args]


def measure(cmd: list[str]) -> tuple[float, float, str]:
    """(peak RSS [MB], wall time [s], stdout) of a command run in a child process (``wait4``)."""
    t0 = time.perf_counter()
    with tempfile.TemporaryFile("w+") as so, tempfile.TemporaryFile("w+") as se:
        p = subprocess.Popen(cmd, stdout=so, stderr=se, text=True)
        _, status, usage = os.wait4(p.pid, 0)
        p.returncode = os.waitstatus_to_exitcode(status)
        wall = time.perf_counter() - t0
        so.seek(0)
        se.seek(0)
        out, err = so.read(), se.read()
    if p.returncode:
        raise SystemExit(f"{' '.join(cmd)} failed:\n{err}")
    return usage.ru_maxrss / 1024.0, wall, out


def make_log(cache: Path, hours: float) -> Path:
    """The aligned Parquet folder of a glider log of ``hours`` hours (simulated once)."""
    name = f"glider-{hours:g}h"
    folder = cache / name
    if (folder / "imu.parquet").is_file():
        return folder
    cache.mkdir(parents=True, exist_ok=True)
    raw = cache / f"{name}.mcap"
    print(f"simulating {name} ...", flush=True)
    subprocess.run(_gins("-q", "simulate", "glider-sawtooth", "-o", str(raw), "--duration", str(hours * 3600),
                         "--imu-rate", "100", "--aiding-rate", "10", "--no-clean", "--truth-rate", "1"), check=True)
    subprocess.run(_gins("-q", "align", str(raw), "-o", str(folder)), check=True)
    raw.unlink()
    return folder


def make_mcap(folder: Path) -> Path:
    """The aligned log of a Parquet folder as one MCAP file beside it (converted once)."""
    path = folder.with_name(folder.name + ".mcap")
    if not path.is_file():
        print(f"converting {folder.name} to MCAP ...", flush=True)
        subprocess.run(_gins("-q", "convert", str(folder), str(path)), check=True)
    return path


def convert_rows(inputs: dict[str, dict[float, Path]], out: Path) -> None:
    """Peak memory of ``gins convert``, each input to the other format, and the table."""
    rows = []
    for kind, paths in inputs.items():
        for h, path in paths.items():
            shutil.rmtree(out, ignore_errors=True)
            target = out / ("log.mcap" if kind == "parquet" else "log")
            out.mkdir(parents=True, exist_ok=True)
            peak, wall, _ = measure(_gins("-q", "convert", str(path), str(target)))
            rows.append((kind, h, peak, wall))
            print(f"  {kind:8s} {h * 60:5.0f} min peak {peak:6.0f} MB in {wall:6.1f} s", flush=True)
    shutil.rmtree(out, ignore_errors=True)
    print("\ngins convert, glider log, 100 Hz IMU, mag 10 Hz, speed/depth/GPS 1 Hz, aligned, to the other format")
    print(f"{'input':>8} {'output':>8} {'log':>8} {'IMU epochs':>11} {'peak RSS':>10} {'vs 1 h':>7} {'wall':>8}")
    for kind, h, peak, wall in rows:
        ref = next(p for k, hh, p, _ in rows if k == kind and hh == 1.0)
        label = f"{h:g} h" if h >= 1 else "1 min"
        print(f"{kind:>8} {'mcap' if kind == 'parquet' else 'parquet':>8} {label:>8} {int(h * 360000) + 1:>11,} "
              f"{peak:>7.0f} MB {peak / ref:>7.2f} {wall:>6.1f} s")
    print("(1 min: the peer, the interpreter and libraries before any data)")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--command", choices=["process", "convert"], default="process")
    ap.add_argument("--hours", type=float, nargs="+", default=[1.0, 6.0])
    ap.add_argument("--input", nargs="+", choices=["parquet", "mcap"], default=["parquet", "mcap"])
    ap.add_argument("--modes", nargs="+", choices=["no-smooth", "smooth"], default=["no-smooth", "smooth"])
    ap.add_argument("--cache", default="/tmp/gins-membench")
    args = ap.parse_args()
    cache = Path(args.cache)
    hours = sorted(set(args.hours) | {1.0})
    logs = {h: make_log(cache, h) for h in [1 / 60, *hours]}
    inputs = {kind: {h: (folder if kind == "parquet" else make_mcap(folder)) for h, folder in logs.items()}
              for kind in args.input}
    out = Path(tempfile.mkdtemp(dir=cache, prefix="out-"))   # one per run: runs may share the cache
    if args.command == "convert":
        convert_rows(inputs, out)
        return
    rows = []
    for kind, paths in inputs.items():
        for smooth in (f"--{m}" for m in args.modes):
            for h, path in paths.items():
                shutil.rmtree(out, ignore_errors=True)
                peak, wall, _ = measure(_gins("-q", "process", str(path), "-p", str(PROFILE), "-o", str(out),
                                              smooth))
                rows.append((kind, h, smooth, peak, wall))
                print(f"  {kind:8s} {h * 60:5.0f} min {smooth:12s} peak {peak:6.0f} MB in {wall:6.1f} s", flush=True)
    shutil.rmtree(out, ignore_errors=True)
    print("\ngins process, glider log, 100 Hz IMU, mag 10 Hz, speed/depth/GPS 1 Hz, aligned log in, Parquet out")
    print(f"{'input':>8} {'log':>8} {'IMU epochs':>11} {'mode':>12} {'peak RSS':>10} {'vs 1 h':>7} {'wall':>8}")
    for kind, h, smooth, peak, wall in rows:
        ref = next(p for k, hh, s, p, _ in rows if k == kind and hh == 1.0 and s == smooth)
        label = f"{h:g} h" if h >= 1 else "1 min"
        print(f"{kind:>8} {label:>8} {int(h * 360000) + 1:>11,} {smooth.strip('-'):>12} {peak:>7.0f} MB "
              f"{peak / ref:>7.2f} {wall:>6.1f} s")
    print("(1 min: the peer, the interpreter, libraries and compiled kernels before any data; target <= 500 MB)")


if __name__ == "__main__":
    main()
