"""Filter benchmark: ekf-rk4 over one hour of 100 Hz IMU, magnetometer 10 Hz, speed 1 Hz, against
the filter kernel before its rebuild (issue 14), measured in the same run.

    python benchmarks/filter_bench.py [--duration 3600] [--filter ekf-rk4] [--peer REF | --no-peer]

The simulated log is aligned and written to a Parquet folder; then, for this checkout and for the
peer (the ``gins`` package of git commit ``REF``, default ``PEER_REF``: the last commit before the
kernel's rebuild, extracted with ``git archive`` into a cache folder with its own numba cache), in
subprocesses one after the other:

- *core*: ``read_log`` -> ``run_filter`` -> ``write_log`` in one process, after a warm-up call
  that loads (or, the first time, compiles) the kernels;
- *end to end*: ``gins -q process IN -p calibration/sim-truth.toml -o OUT`` (start-up, kernel cache
  load, read, filter, write), the kernels already cached.

Each prints wall and CPU seconds; the ratio peer / this checkout is what to compare (the machine has
two shared cores: absolute times follow the load). Target: end to end >= 150k epochs/s.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PEER_REF = "0bea834"   # the kernel before the allocation-free rebuild (issue 14)
PROFILE = ROOT / "calibration" / "sim-truth.toml"


def _child(src: str, dst: str, filt: str) -> None:
    """Run in a subprocess whose PYTHONPATH selects the ``gins`` measured: the core's times as JSON."""
    from gins.io import read_log, write_log
    from gins.nav.filters import run_filter
    from gins.sim.defaults import SIM_TRUTH

    t_warm = time.perf_counter()
    run_filter(read_log(src), SIM_TRUTH, filt)   # loads (or compiles) the kernels
    t_warm = time.perf_counter() - t_warm
    t0, c0 = time.perf_counter(), time.process_time()
    lg = read_log(src)
    res = run_filter(lg, SIM_TRUTH, filt)
    out = type(lg)()
    out.add("nav", res.nav)
    write_log(out, dst)
    import gins

    print(json.dumps({"wall": time.perf_counter() - t0, "cpu": time.process_time() - c0, "rows": len(res.nav),
                      "warm": t_warm, "gins": str(Path(gins.__file__).resolve())}))


def _peer_tree(ref: str) -> Path:
    """The peer's ``gins`` package (git archive of ``ref``) in a cache folder kept between runs, so
    that its kernels compile once."""
    sha = subprocess.run(["git", "rev-parse", ref], cwd=ROOT, capture_output=True, text=True, check=True).stdout.strip()
    base = Path(os.environ.get("XDG_CACHE_HOME", Path.home() / ".cache")) / "gins-bench" / f"peer-{sha[:12]}"
    if not (base / "gins").is_dir():
        base.mkdir(parents=True, exist_ok=True)
        arch = subprocess.run(["git", "archive", sha, "gins"], cwd=ROOT, capture_output=True, check=True).stdout
        subprocess.run(["tar", "-x", "-C", str(base)], input=arch, check=True)
    return base


def _env(tree: Path, cache: Path) -> dict:
    env = dict(os.environ)
    env["PYTHONPATH"] = str(tree)
    env["NUMBA_CACHE_DIR"] = str(cache)
    return env


def _measure(tree: Path, cache: Path, src: str, out: Path, filt: str) -> dict:
    """Core (in one process) and end-to-end (``gins process``) times of the ``gins`` in ``tree``."""
    env = _env(tree, cache)
    # run from a folder of no package: ``python -m`` puts the working folder first on sys.path
    out.mkdir(parents=True, exist_ok=True)
    r = subprocess.run([sys.executable, str(Path(__file__).resolve()), "--child", src, str(out / "core"), "--filter",
                        filt], env=env, capture_output=True, text=True, cwd=out)
    if r.returncode:
        raise SystemExit(f"{tree}: {r.stderr.strip().splitlines()[-1] if r.stderr.strip() else 'failed'}")
    core = json.loads(r.stdout.strip().splitlines()[-1])
    if not core["gins"].startswith(str(tree)):
        raise SystemExit(f"measured the gins in {core['gins']}, not the one in {tree}")
    cmd = [sys.executable, "-m", "gins.cli.main", "-q", "process", src, "-p", str(PROFILE), "-o", str(out / "e2e"),
           "--filter", filt]
    t0 = time.perf_counter()
    ru0 = os.times()
    r = subprocess.run(cmd, env=env, capture_output=True, text=True, cwd=out)
    wall = time.perf_counter() - t0
    ru1 = os.times()
    if r.returncode:
        raise SystemExit(f"{tree}: gins process: {r.stderr.strip()}")
    cpu = (ru1.children_user - ru0.children_user) + (ru1.children_system - ru0.children_system)
    return {"core": core, "e2e_wall": wall, "e2e_cpu": cpu}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--duration", type=float, default=3600.0)
    ap.add_argument("--filter", default="ekf-rk4")
    ap.add_argument("--peer", default=PEER_REF, help=f"git commit of the peer kernel (default {PEER_REF})")
    ap.add_argument("--no-peer", action="store_true")
    ap.add_argument("--child", nargs=2, metavar=("SRC", "DST"), help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.child:
        _child(*args.child, args.filter)
        return
    from gins.align import align
    from gins.io import write_log
    from gins.sim import simulate

    lg = simulate("trolley-rect", duration=args.duration, imu_rate=100.0, aiding_rate=10.0, seed=0, clean=False,
                  truth_rate=1.0)
    lg.streams.pop("truth")
    al = align(lg, offsets={"ahrs": -0.35, "mag": 0.12, "gps": -0.2}).log
    ours_cache = Path(os.environ.get("NUMBA_CACHE_DIR", "")) if os.environ.get("NUMBA_CACHE_DIR") else None
    with tempfile.TemporaryDirectory() as d:
        src = os.path.join(d, "in")
        write_log(al, src)
        del lg, al
        ours = _measure(ROOT, ours_cache or ROOT / ".numba-cache", src, Path(d) / "ours", args.filter)
        peer = None
        if not args.no_peer:
            tree = _peer_tree(args.peer)
            peer = _measure(tree, tree / ".numba-cache", src, Path(d) / "peer", args.filter)
    c = ours["core"]
    n = c["rows"]
    print(f"{args.filter}: {args.duration:.0f} s at 100 Hz ({n} IMU epochs, mag 10 Hz, speed 1 Hz); first call "
          f"(kernel load or compile) {c['warm']:.2f} s")
    print(f"this checkout: core (Parquet to Parquet in one process) {c['wall']:.2f} s wall, {c['cpu']:.2f} s CPU "
          f"({c['wall'] / n * 1e6:.1f} us/epoch); gins process end to end {ours['e2e_wall']:.2f} s wall, "
          f"{ours['e2e_cpu']:.2f} s CPU ({n / ours['e2e_wall'] / 1e3:.0f}k epochs/s wall, "
          f"{n / ours['e2e_cpu'] / 1e3:.0f}k/s CPU; target >= 150k/s)")
    if peer is not None:
        p = peer["core"]
        print(f"peer (the kernel before the rebuild, {args.peer}, same run): core {p['wall']:.2f} s wall, "
              f"{p['cpu']:.2f} s CPU; end to end {peer['e2e_wall']:.2f} s wall, {peer['e2e_cpu']:.2f} s CPU; "
              f"ratio peer/ours core {p['wall'] / c['wall']:.1f}x wall, {p['cpu'] / c['cpu']:.1f}x CPU, "
              f"end to end {peer['e2e_wall'] / ours['e2e_wall']:.1f}x wall, "
              f"{peer['e2e_cpu'] / ours['e2e_cpu']:.1f}x CPU")


if __name__ == "__main__":
    main()
