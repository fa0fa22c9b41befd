"""gins batch throughput on a simulated fleet of small dives: dives per second on 1 and 2 workers,
and a 1,000-dive fleet end to end, against a loop of ``gins process`` (one command per log) in the
same run.

    python benchmarks/batch_bench.py [--dives 200] [--fleet 1000] [--gliders 50] [--peer 10] [--readme]

The fleet: ``--gliders`` gliders, ``--fleet`` dives in all, each dive its own ``gins simulate
glider-noimu`` log (``--duration 1000 --dive-depth 20``: 5 min at the surface, a 5.5-min dive
to 22 m, the surfacing; ahrs and depth every 4 s, a fix a minute at the surface), MCAP files named
``SRC/g<NNN>/dive<NNNN>.mcap``; each glider its own current, start and seeds, dive k on day k. It
is made once into a cache folder under /tmp (``--cache``; a ``complete.json`` written last marks a
finished one) and reused by later runs. The 1-vs-2-worker runs take the first gliders' dives
(``--dives``), the end-to-end run the whole fleet, each into a new output folder through a tree
of symbolic links to the cache.

Every figure is the wall clock of ``gins batch`` as a user runs it (``python -m gins.cli.main
batch ... --json``, a fresh process: start-up, imports and the compiled kernels' cache load
included); dives per second counts the dives processed. CPU seconds, which a machine shared
with other jobs does not inflate as it does the wall clock: the driver's own (finding, hashing,
publishing, the manifest; ``driver_cpu_s`` in the ``--json`` summary) and the tasks' on their
workers (the manifest's ``cpu_s``), per dive; the peer's, every process's. The peer: the first ``--peer`` dives
each through ``gins process LOG -p PROFILE -o OUT`` in its own process, one after another (what a
data centre does today without ``gins batch``), its dives per second extrapolated. ``--readme``
writes the table into README.md between ``<!-- begin:batch-bench -->`` and ``<!-- end:batch-bench -->``.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import os
import re
import resource
import subprocess
import sys
import tempfile
import time
from concurrent.futures import ProcessPoolExecutor
from datetime import date, timedelta
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PROFILE = ROOT / "calibration" / "default-mems.toml"
DIVE = {"duration": 1000.0, "dive_depth": 20.0}   # one dive to ~22 m, with the surface before and after
START = date(2026, 6, 1)


def _dive_spec(glider: int, k: int) -> dict:
    """The simulator's arguments for glider ``glider``'s dive ``k`` (deterministic)."""
    import numpy as np

    rng = np.random.default_rng([glider, 7])
    ce, cn = rng.uniform(-0.2, 0.2, 2)
    return {**DIVE, "seed": glider * 100_000 + k, "current": (float(ce), float(cn)),
            "start_lat": 10.0 + 0.5 * glider % 40 + 0.002 * k, "start_lon": 80.0 + 0.3 * glider % 60 + 0.002 * k,
            "date": (START + timedelta(days=k)).isoformat()}


def _simulate_one(args: tuple[str, int, int]) -> None:
    from gins.io import write_log
    from gins.sim.simulate import simulate

    path, glider, k = args
    write_log(simulate("glider-noimu", **_dive_spec(glider, k)), path)   # atomic: a kill leaves no half file


def fleet_cache(cache: Path, dives: int, gliders: int) -> tuple[Path, float | None]:
    """The cached fleet (made now when absent): (its folder of glider folders, seconds it took to make
    now, or None when it was there)."""
    import gins

    key = hashlib.sha256(json.dumps([dives, gliders, DIVE, gins.__version__]).encode()).hexdigest()[:12]
    root = cache / f"fleet-{dives}x{gliders}-{key}"
    src = root / "src"
    if (root / "complete.json").is_file():
        return src, None
    per = -(-dives // gliders)
    jobs = []
    for n in range(dives):
        g, k = n // per + 1, n % per + 1
        d = src / f"g{g:03d}"
        d.mkdir(parents=True, exist_ok=True)
        p = d / f"dive{k:04d}.mcap"
        if not p.is_file():
            jobs.append((str(p), g, k))
    t0 = time.perf_counter()
    with ProcessPoolExecutor(max_workers=2) as pool:
        list(pool.map(_simulate_one, jobs, chunksize=8))
    took = time.perf_counter() - t0
    (root / "complete.json").write_text(json.dumps({"dives": dives, "gliders": gliders, "dive": DIVE,
                                                    "made_in_s": took}))
    return src, took


def linked(src: Path, dst: Path, dives: int) -> tuple[Path, int, int]:
    """A tree of links to the first ``dives`` dives of the cached fleet: (SRC, dives, gliders)."""
    n = 0
    gl = 0
    for g in sorted(src.iterdir()):
        if n >= dives:
            break
        d = dst / g.name
        d.mkdir(parents=True)
        gl += 1
        for f in sorted(g.glob("*.mcap")):
            if n >= dives:
                break
            os.symlink(f, d / f.name)
            n += 1
    return dst, n, gl


def median_per_dive(out: Path) -> str:
    """The median wall-clock and CPU seconds one input took on its worker (read, filter, write), from
    the manifest: on a machine shared with other jobs the CPU time stays, the wall clock grows."""
    import pandas as pd

    m = pd.read_parquet(out / "manifest.parquet")
    m = m[m["status"] == "done"]
    return f"{m['total_s'].median():.3f} / {m['cpu_s'].median():.3f}" if len(m) else ""


def _cpu_children() -> float:
    """CPU seconds (user + system) of every finished child process and its own waited-for children."""
    r = resource.getrusage(resource.RUSAGE_CHILDREN)
    return r.ru_utime + r.ru_stime


def cpu_per_dive(out: Path, s: dict) -> str:
    """CPU seconds a dive cost: the driver's own (its summary's ``driver_cpu_s``) and the tasks' on
    their workers (the manifest's ``cpu_s``), over the dives processed (worker start-up not counted)."""
    import pandas as pd

    m = pd.read_parquet(out / "manifest.parquet")
    n = max(s["dives_processed"], 1)
    return f"{s['driver_cpu_s'] / n:.3f} + {m['cpu_s'].sum() / n:.3f}"


def run(src: Path, out: Path, *args: str) -> tuple[float, float, dict]:
    """(wall clock, CPU seconds of its process tree as far as it waited for them, the --json summary)
    of one gins batch."""
    cmd = [sys.executable, "-m", "gins.cli.main", "-q", "batch", str(src), "-p", str(PROFILE), "-o", str(out),
           "--json", "--no-report", *args]
    t0, c0 = time.perf_counter(), _cpu_children()
    p = subprocess.run(cmd, capture_output=True, text=True)
    wall, cpu = time.perf_counter() - t0, _cpu_children() - c0
    if p.returncode not in (0, 1):
        raise SystemExit(f"gins batch failed ({p.returncode}): {p.stderr.strip()}")
    return wall, cpu, json.loads(p.stdout)


def peer(src: Path, out: Path, n: int) -> tuple[float, float, int]:
    """The first ``n`` dives, one ``gins process`` each in its own process: (seconds, CPU seconds, dives)."""
    files = sorted(src.glob("*/*.mcap"))[:n]
    t0, c0 = time.perf_counter(), _cpu_children()
    for k, f in enumerate(files):
        cmd = [sys.executable, "-m", "gins.cli.main", "-q", "process", str(f), "-p", str(PROFILE),
               "-o", str(out / f"{k}")]
        p = subprocess.run(cmd, capture_output=True, text=True)
        if p.returncode:
            raise SystemExit(f"gins process {f} failed ({p.returncode}): {p.stderr.strip()}")
    return time.perf_counter() - t0, _cpu_children() - c0, len(files)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--dives", type=int, default=200, help="dives in the 1-vs-2-worker runs")
    ap.add_argument("--fleet", type=int, default=1000, help="dives in the whole fleet")
    ap.add_argument("--gliders", type=int, default=50, help="gliders in the whole fleet")
    ap.add_argument("--peer", type=int, default=10, help="dives the gins process loop runs")
    ap.add_argument("--cache", type=Path, default=Path(tempfile.gettempdir()) / "gins-batch-fleet",
                    help="where the simulated fleet is kept between runs")
    ap.add_argument("--readme", action="store_true", help="write the table into README.md")
    a = ap.parse_args()
    cached, made = fleet_cache(a.cache, a.fleet, a.gliders)
    print(f"fleet: {cached}" + (f" (simulated now in {made:.0f} s)" if made is not None else " (cached)"),
          flush=True)
    size = sum(f.stat().st_size for f in cached.glob("*/*.mcap"))
    rows = []
    with tempfile.TemporaryDirectory(prefix="gins-batch-bench-") as tmp:
        tmp = Path(tmp)
        small, n_small, g_small = linked(cached, tmp / "small", a.dives)
        pw, pc, pn = peer(small, tmp / "peer", a.peer)
        rows.append((f"{pn} of those dives", "peer: `gins process` per dive, one after another",
                     f"{pw:.1f} s", f"{pn / pw:.2f}", f"{pc / pn:.3f} in all", "", "0"))
        print(rows[-1], flush=True)
        rates = {}
        for label, args in (("1 worker (`-j 1`, in the driver's process)", ["-j", "1"]),
                            ("2 workers (`-j 2`, process pool)", ["-j", "2"]),
                            ("2 workers (`--dask local:2`)", ["--dask", "local:2"])):
            out = tmp / f"out-{len(rates)}"
            wall, cpu, s = run(small, out, *args)
            n = s["dives_processed"]
            rates[label] = n / wall
            rows.append((f"{n} dives, {g_small} gliders", label, f"{wall:.1f} s", f"{n / wall:.2f}",
                         cpu_per_dive(out, s), median_per_dive(out), f"{s['failed']}"))
            print(rows[-1], flush=True)
        big, n_big, g_big = linked(cached, tmp / "big", a.fleet)
        wall, cpu, s = run(big, tmp / "out-big", "-j", "2")
        n = s["dives_processed"]
        big_rate = n / wall
        rows.append((f"{n} dives, {g_big} gliders", "2 workers (`-j 2`), end to end", f"{wall:.1f} s",
                     f"{big_rate:.2f}", cpu_per_dive(tmp / "out-big", s), median_per_dive(tmp / "out-big"),
                     f"{s['failed']}"))
        print(rows[-1], flush=True)
        wall2, cpu2, s2 = run(big, tmp / "out-big", "-j", "2")
        rows.append(("the same, run again", f"all {s2['skipped']} skipped (hashing every input)",
                     f"{wall2:.1f} s", "", f"{s2['driver_cpu_s']:.1f} in all (driver)", "", f"{s2['failed']}"))
        print(rows[-1], flush=True)
    load = os.getloadavg()
    head = ("| fleet | run | wall clock | dives/s | CPU s per dive: driver + tasks | median s per dive on its "
            "worker (wall / CPU) | failed |\n| --- | --- | --- | --- | --- | --- | --- |\n")
    table = head + "\n".join("| " + " | ".join(r) + " |" for r in rows)
    one, two = rates["1 worker (`-j 1`, in the driver's process)"], rates["2 workers (`-j 2`, process pool)"]
    peer_rate = pn / pw
    table += (f"\n\n2 workers / 1: **{two / one:.2f}x** (pool), "
              f"{rates['2 workers (`--dask local:2`)'] / one:.2f}x (Dask); against the `gins process` loop: "
              f"{one / peer_rate:.1f}x on 1 worker, {big_rate / peer_rate:.1f}x for the {n_big}-dive fleet on 2. "
              f"The fleet: {n_big} simulated dives ({size / 1e6:.0f} MB of MCAP), {g_big} gliders. "
              f"{os.cpu_count()} cores, load average {load[0]:.1f} / {load[1]:.1f} / {load[2]:.1f} "
              "(1 / 5 / 15 min) at the end.")
    print(table)
    if a.readme:
        readme = ROOT / "README.md"
        text = readme.read_text()
        pat = re.compile(r"(<!-- begin:batch-bench -->\n)(?:.*?\n)?(<!-- end:batch-bench -->)", re.S)
        if not pat.search(text):
            raise SystemExit("README.md has no <!-- begin:batch-bench --> ... <!-- end:batch-bench --> block")
        readme.write_text(pat.sub(lambda m: m.group(1) + table + "\n" + m.group(2), text))
        print("README.md updated")


if __name__ == "__main__":
    main()
