"""Clock-offset accuracy of `gins align --estimate-offsets` on simulated logs with known delays.

Prints, per case and stream, the error (estimate - truth) [ms] over seeds, its RMS, the mean
reported std, and the fraction of seeds with |error| < 2 std. Runs against whatever `gins` is on
the path, so the same script measures a branch before and after a change:

    python benchmarks/align_bench.py              # all cases, seeds 1-5
    python benchmarks/align_bench.py --seeds 10 --case clean-50
    python benchmarks/align_bench.py --readme     # the README's table (the cases of ``ROWS``)

``--readme`` writes the table between ``<!-- begin:align -->`` and ``<!-- end:align -->`` in
README.md: per case and stream the RMS error [ms] over the seeds and how many seeds' error is
within 2 reported std (whether the std is honest).

For the AHRS it also prints the Cramer-Rao bound of its lag (``gins.sim.bounds.ahrs_lag_crb_s``): the
simulator's AHRS errors are a first-order Gauss-Markov process per Euler angle (10 s), so the
information is each angle's rate whitened by that AR(1), summed over the samples and the three
angles, the fit's other unknowns (level, mount, frame rotation, gyro bias) estimated with it and the
gyro taken as perfect. No unbiased estimator does better on average. It is nearly all the heading's,
in the turns: on the trolley rectangle about 27 ms / sqrt(number of 90 deg turns) for the paper's
errors, whatever the AHRS rate: 11.05 ms over 480 s (6 turns), 10.24 ms over 560 s (7), 9.58 ms
over 600 s (8 turns: the shortest such record within 10 ms); the pitch and roll undulations alone
would give 94 and 78 ms over 480 s. The least-squares fit's error follows the exact GLS of the lag
(on the truth, with this noise model) within ~1 ms RMS (paper-50 and paper-10, 12 seeds).
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np

from gins.align import align
from gins.sim import simulate
from gins.sim.bounds import ahrs_lag_crb_s, ahrs_lag_gls_error_s

CASES = {
    # a 480 s rectangle, IMU 100 Hz, nearly noiseless AHRS (0.01 deg) at 50 and 10 Hz
    "clean-50": dict(scenario="trolley-rect", duration=480, imu_rate=100, aiding_rate=50, ahrs_rms_deg=(0.01, 0.01)),
    "clean-10": dict(scenario="trolley-rect", duration=480, imu_rate=100, aiding_rate=10, ahrs_rms_deg=(0.01, 0.01)),
    # the paper's AHRS errors (0.7 deg heading, 0.4 deg pitch/roll, correlated over 10 s)
    "paper-50": dict(scenario="trolley-rect", duration=480, imu_rate=100, aiding_rate=50),
    "paper-10": dict(scenario="trolley-rect", duration=600, imu_rate=100, aiding_rate=10),
    "heading0.3-10": dict(scenario="trolley-rect", duration=600, imu_rate=100, aiding_rate=10,
                          ahrs_rms_deg=(0.3, 0.3)),
    # the bundled defaults: every sensor at 1 Hz (the paper's trolley); the glider coverage
    "trolley-1hz": dict(scenario="trolley-rect"),
    "mag-glider": dict(scenario="mag-glider", duration=600),
}

ROOT = Path(__file__).resolve().parents[1]
#: the README table's rows: (case, what it is); the trolley's truth AHRS -0.35 s, mag +0.12 s, GPS -0.2 s
ROWS = [
    ("clean-50", "480 s, IMU 100 Hz, AHRS/mag 50 Hz, AHRS noise 0.01°"),
    ("clean-10", "480 s, IMU 100 Hz, 10 Hz, AHRS noise 0.01°"),
    ("paper-10", "600 s, IMU 100 Hz, 10 Hz, the paper's AHRS errors (0.7°/0.4°)"),
    ("heading0.3-10", "600 s, IMU 100 Hz, 10 Hz, AHRS 0.3°"),
    ("paper-50", "480 s, IMU 100 Hz, 50 Hz, the paper's AHRS errors"),
    ("trolley-1hz", "330 s, every sensor 1 Hz (the bundled trolley)"),
    ("mag-glider", "mag-glider 600 s, IMU/mag/AHRS 10 Hz"),
]
STREAMS = (("ahrs", "AHRS"), ("mag", "mag"), ("gps", "GPS"))


def measure(name: str, seeds: int) -> tuple[dict[str, np.ndarray], dict[str, np.ndarray], list, float]:
    """One case over seeds 1..``seeds``: per stream the errors and reported stds [ms], per seed the
    AHRS lag's Cramer-Rao bound and the efficient estimate's error [ms] (AHRS cases, ``gins.sim.bounds``)
    and the time per log [s]."""
    errs: dict[str, list] = {}
    stds: dict[str, list] = {}
    crlb: list[float] = []
    t0 = time.perf_counter()
    for seed in range(1, seeds + 1):
        lg = simulate(seed=seed, **CASES[name])
        truth = json.loads(lg.meta["sim.true_offsets_s"])
        s = align(lg, estimate=True).summary
        if (c := ahrs_lag_crb_s(lg)) is not None:
            crlb.append((1e3 * c, 1e3 * ahrs_lag_gls_error_s(lg)))
        for k, v in s["offsets_s"].items():
            if k in truth:
                errs.setdefault(k, []).append(1e3 * (v - truth[k]))
                stds.setdefault(k, []).append(1e3 * s["offset_std_s"][k])
    dt = (time.perf_counter() - t0) / seeds
    return ({k: np.array(v) for k, v in errs.items()}, {k: np.array(v) for k, v in stds.items()}, crlb, dt)


def report(name: str, errs: dict[str, np.ndarray], stds: dict[str, np.ndarray], crlb: list,
           dt: float) -> None:
    """Print one case's line per stream: errors, RMS and mean std [ms], |error| < 2 std, the RMS of
    error/std (1 for an honest std), s per log; for the AHRS the lag's Cramer-Rao bound [ms], the RMS
    of the efficient estimate's errors [ms] on the same seeds, and the RMS of the fit's error less
    that one [ms] (what the fit loses)."""
    for k in sorted(errs):
        e, sd = errs[k], stds[k]
        cover = np.mean(np.abs(e) < 2 * sd)
        rms, z = np.sqrt(np.mean(e**2)), np.sqrt(np.mean((e / sd) ** 2))
        print(f"{name:<14} {k:<5} errors [ms] {' '.join(f'{x:+7.1f}' for x in e)}   rms {rms:6.1f}"
              f"   mean std {sd.mean():6.1f}   |err|<2std {cover:4.0%}   rms err/std {z:4.2f}"
              f"   ({dt:.1f} s/log)"
              + (bound(e, crlb) if k == "ahrs" and crlb else ""), flush=True)


def bound(e: np.ndarray, crlb: list) -> str:
    """The AHRS lag's bound, the efficient estimate's RMS and the fit's RMS from it [ms], as text."""
    c, g = np.array(crlb).T
    return (f"   lag CRB {c.mean():5.2f}   efficient GLS rms {np.sqrt(np.mean(g**2)):5.2f}"
            f"   fit - GLS rms {np.sqrt(np.mean((e - g) ** 2)):5.2f}")


def cell(e: np.ndarray | None, sd: np.ndarray | None) -> str:
    """A table cell: the RMS error [ms] over the seeds, then the seeds with |error| < 2 std."""
    if e is None or sd is None or not len(e):
        return "–"
    rms = float(np.sqrt(np.mean(e**2)))
    inside = int(np.sum(np.abs(e) < 2 * sd))
    return f"{rms:.1f} ({inside}/{len(e)})" if rms < 10 else f"{rms:.0f} ({inside}/{len(e)})"


def readme_block(seeds: int) -> str:
    """Run the README's cases and return its marked block: the sentence and the table."""
    rows = ["| case | " + " | ".join(title for _, title in STREAMS) + " |",
           "| --- " * (1 + len(STREAMS)) + "|"]
    for name, what in ROWS:
        errs, stds, crlb, dt = measure(name, seeds)
        report(name, errs, stds, crlb, dt)
        rows.append(f"| {what} | " + " | ".join(cell(errs.get(k), stds.get(k)) for k, _ in STREAMS) + " |")
    cmd = "python benchmarks/align_bench.py --readme" + (f" --seeds {seeds}" if seeds != 5 else "")
    return "\n".join([
        "<!-- written by benchmarks/align_bench.py --readme: do not edit by hand -->",
        f"Written by `{cmd}` (simulated trolley rectangle unless noted,",
        f"truth AHRS −0.35 s, mag +0.12 s, GPS −0.2 s; error = estimate − truth over seeds 1-{seeds}): per",
        "stream the RMS error [ms], then in brackets how many seeds' error is within 2 reported std",
        "(whether the std is honest); – no such stream.",
        "",
        *rows,
    ])


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=5)
    ap.add_argument("--case", action="append", choices=sorted(CASES))
    ap.add_argument("--readme", action="store_true", help="run the README's cases and write its table")
    args = ap.parse_args()
    if args.seeds < 1:
        ap.error("--seeds must be at least 1")
    if args.readme:
        if args.case:
            ap.error("--readme runs the README's cases; --case does not go with it")
        from readme_tables import replace  # the README's marked blocks: one writer

        t0 = time.perf_counter()
        block = readme_block(args.seeds)
        print(block)
        path = ROOT / "README.md"
        path.write_text(replace(path.read_text(), "align", block))
        print(f"written: {path} (ran {time.perf_counter() - t0:.0f} s)")
        return
    for name in args.case or list(CASES):
        report(name, *measure(name, args.seeds))


if __name__ == "__main__":
    main()
