"""The glider's current without fixes: does its std cover its error? (issue 13, the tilt's allowance)

    python benchmarks/no_fix_current.py [--seeds 5 6 7 8] [--allow 5e-4 0.03]

Simulates the bundled dive's command (``sample_logs/make.sh``: glider-sawtooth, 3600 s, IMU at
10 Hz, aiding at 1 Hz) for each seed (seed 5 is the bundled dive), aligns it with estimated clock
offsets, and runs ekf-rk4 with ``calibration/estimated.toml`` with the fixes as reference only
(``Options(gps="reference", current=True)``: nothing tells the current from the velocity through
the water but the INS) at each compensated tilt allowance (``tilt_model_std``). Prints, per seed
and allowance, the current's error (estimate minus ``gins.sim.scenarios.GLIDER_CURRENT``) and
its std at the hour's end, east and north, and their ratio; then per allowance the RMS of
error/std over the seeds (1 for an honest std; the std of the prior is 0.30 m/s).
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from gins import profile
from gins.align import align
from gins.nav.filters import Options, run_filter
from gins.sim import simulate
from gins.sim.scenarios import GLIDER_CURRENT

ROOT = Path(__file__).resolve().parents[1]


def dive(seed: int):
    """The bundled dive's simulation for ``seed``, aligned with estimated clock offsets."""
    lg = simulate("glider-sawtooth", duration=3600, imu_rate=10, aiding_rate=1, seed=seed)
    return align(lg, estimate=True).log


def current_at_end(lg, prof: dict, allow: float | None) -> tuple[np.ndarray, np.ndarray]:
    """(error, std) [m/s] (2,) of the current, east and north, at the run's last epoch."""
    nav = run_filter(lg, prof, "ekf-rk4", Options(gps="reference", current=True, tilt_model_std=allow)).nav
    last = nav.iloc[-1]
    err = np.array([last["current_e"], last["current_n"]]) - np.array(GLIDER_CURRENT)
    return err, np.array([last["current_e_std"], last["current_n_std"]])


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, nargs="+", default=[5, 6, 7, 8])
    ap.add_argument("--allow", type=float, nargs="+", default=[5e-4, 0.03])
    ap.add_argument("--profile", default=str(ROOT / "calibration" / "estimated.toml"))
    a = ap.parse_args()
    prof = profile.load(a.profile)
    ratios: dict[float, list] = {x: [] for x in a.allow}
    for seed in a.seeds:
        lg = dive(seed)
        for allow in a.allow:
            err, sd = current_at_end(lg, prof, allow)
            ratios[allow].append(err / sd)
            print(f"seed {seed} allowance {allow:g}: error e/n {err[0]:+.3f} {err[1]:+.3f} m/s, "
                  f"std {sd[0]:.3f} {sd[1]:.3f}, error/std {err[0] / sd[0]:+.2f} {err[1] / sd[1]:+.2f}", flush=True)
    for allow, r in ratios.items():
        r = np.array(r)
        print(f"allowance {allow:g}: RMS error/std east {np.sqrt(np.mean(r[:, 0] ** 2)):.2f}, "
              f"north {np.sqrt(np.mean(r[:, 1] ** 2)):.2f} over {len(r)} seeds")


if __name__ == "__main__":
    main()
