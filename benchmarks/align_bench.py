"""Clock-offset accuracy of `gins align --estimate-offsets` on simulated logs with known delays.

Prints, per case and stream, the error (estimate - truth) [ms] over seeds, its RMS, the mean
reported std, and the fraction of seeds with |error| < 2 std. Runs against whatever `gins` is on
the path, so the same script measures a branch before and after a change:

    python benchmarks/align_bench.py              # all cases, seeds 1-5
    python benchmarks/align_bench.py --seeds 10 --case clean-50

For the AHRS it also prints the Cramer-Rao bound of the lag from the heading alone, the other
unknowns known (``heading_crlb_ms``): the AHRS heading error is a first-order Gauss-Markov
process (the simulator's 10 s), so the information is the yaw rate whitened by its AR(1), summed.
No estimator does better on average; the paper's errors over the 480 s rectangle give 11.2 ms
(600 s: 9.7 ms), at which the least-squares fit's reported std sits.
"""

from __future__ import annotations

import argparse
import json
import time

import numpy as np

from gins.align import align
from gins.sim import simulate
from gins.sim.simulate import AHRS_CORRELATION_S
from gins.units import NS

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


def heading_crlb_ms(lg) -> float | None:
    """Cramer-Rao bound [ms] of the AHRS lag from its heading alone (level, mount, bias known):
    J = the true yaw rate at the AHRS stamps, whitened by the Gauss-Markov error's AR(1)."""
    if "ahrs" not in lg or "truth" not in lg:
        return None
    t = lg["ahrs"]["t"].to_numpy() / NS
    tr = lg["truth"]
    tt = tr["t"].to_numpy() / NS
    J = np.interp(t, tt, np.gradient(np.unwrap(np.radians(tr["heading"].to_numpy())), tt))
    sig = np.radians(json.loads(lg.meta["sim.ahrs_rms_deg"])[0])
    phi = np.exp(-np.diff(t) / AHRS_CORRELATION_S)
    Jw = (J[1:] - phi * J[:-1]) / np.sqrt(1 - phi**2) / sig
    return float(1e3 / np.sqrt((J[0] / sig) ** 2 + Jw @ Jw))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=5)
    ap.add_argument("--case", action="append", choices=sorted(CASES))
    args = ap.parse_args()
    for name in args.case or list(CASES):
        kw = CASES[name]
        errs: dict[str, list] = {}
        stds: dict[str, list] = {}
        crlb: list[float] = []
        t0 = time.perf_counter()
        for seed in range(1, args.seeds + 1):
            lg = simulate(seed=seed, **kw)
            truth = json.loads(lg.meta["sim.true_offsets_s"])
            s = align(lg, estimate=True).summary
            if (c := heading_crlb_ms(lg)) is not None:
                crlb.append(c)
            for k, v in s["offsets_s"].items():
                if k in truth:
                    errs.setdefault(k, []).append(1e3 * (v - truth[k]))
                    stds.setdefault(k, []).append(1e3 * s["offset_std_s"][k])
        dt = (time.perf_counter() - t0) / args.seeds
        for k in sorted(errs):
            e, sd = np.array(errs[k]), np.array(stds[k])
            cover = np.mean(np.abs(e) < 2 * sd)
            rms = np.sqrt(np.mean(e**2))
            print(f"{name:<14} {k:<5} errors [ms] {' '.join(f'{x:+7.1f}' for x in e)}   rms {rms:6.1f}"
                  f"   mean std {sd.mean():6.1f}   |err|<2std {cover:4.0%}   ({dt:.1f} s/log)"
                  + (f"   heading CRLB {np.mean(crlb):5.1f}" if k == "ahrs" and crlb else ""))


if __name__ == "__main__":
    main()
