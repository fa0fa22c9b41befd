"""Consistency with an estimated profile: simulate, align with estimated clock offsets and run the
filter with ``calibration/estimated.toml`` (what ``gins pipeline`` does), over several seeds.

The time-averaged NEES (the report's nine terms) and each sensor's NIS must lie in their two-sided
95% chi-square bands, for the effective number of independent epochs pooled over the runs
(``gins.report.metrics.effective_sample_size``: consecutive errors are correlated). Before the
noise levels were measured (mag noise from the calibration's residual, no 0.1 deg white floor,
speed and depth noise and the tilt's acceleration allowance from the log) the run-averaged NIS
were heading 0.27, tilt 0.34, DR velocity 0.45, NEES 4.2.
"""

from __future__ import annotations

import copy
from pathlib import Path

import numpy as np
from scipy.stats import chi2

from gins import profile
from gins.align import align
from gins.nav.filters import Options, run_filter
from gins.nav.measurements import DOF
from gins.report.metrics import effective_sample_size, local_origin, truth_errors
from gins.sim import simulate
from gins.sim.defaults import DEFAULT_MEMS, SIM_TRUTH

ROOT = Path(__file__).resolve().parents[2]
SEEDS = range(500, 508)
COLS = [("east", "lon_std"), ("north", "lat_std"), ("up", "alt_std"), ("v_e", "v_e_std"), ("v_n", "v_n_std"),
        ("v_u", "v_u_std"), ("heading", "heading_std"), ("pitch", "pitch_std"), ("roll", "roll_std")]


def _truth_for(seed: int) -> dict:
    """SIM_TRUTH with the turn-on biases drawn from the prior the filter uses with the estimated
    profile (it has no ``bias_init_std``: the default MEMS prior)."""
    prof = copy.deepcopy(SIM_TRUTH)
    rng = np.random.default_rng(seed + 2000)
    for k in ("gyro", "accel"):
        prof["imu"][k]["bias_init"] = list(rng.standard_normal(3) * np.array(DEFAULT_MEMS["imu"][k]["bias_init_std"]))
    return prof


def _band(k: int, n: float) -> tuple[float, float]:
    lo, hi = chi2.ppf([0.025, 0.975], k * n) / n
    return float(lo), float(hi)


def test_nees_and_nis_inside_their_bands_with_the_estimated_profile():
    est = profile.load(ROOT / "calibration" / "estimated.toml")
    nees_runs, nis_runs = [], {}
    for seed in SEEDS:
        lg = simulate("trolley-rect", seed=seed, profile=_truth_for(seed))
        al = align(lg, estimate=True).log
        nav = run_filter(al, est, "ekf-rk4", Options(smooth=False)).nav
        err = truth_errors(nav, al["truth"], local_origin(al["gps"], nav))
        nees = sum((err[e].to_numpy() / nav[s].to_numpy()) ** 2 for e, s in COLS)
        nees_runs.append(nees[np.isfinite(nees)])
        for c in nav.columns:
            if c.startswith("nis_"):
                v = nav[c].to_numpy()
                nis_runs.setdefault(c[4:], []).append(v[np.isfinite(v)])
    report = []
    n_eff = sum(effective_sample_size(x) for x in nees_runs)
    avg = float(np.mean(np.concatenate(nees_runs)))
    lo, hi = _band(9, n_eff)
    report.append(f"NEES {avg:.2f} [{lo:.2f}, {hi:.2f}] (n_eff {n_eff:.0f})")
    inside = {"nees": lo <= avg <= hi}
    for name, runs in nis_runs.items():
        n = sum(effective_sample_size(x) for x in runs)
        m = float(np.mean(np.concatenate(runs)))
        lo, hi = _band(DOF[name], n)
        report.append(f"NIS {name} {m:.3f} [{lo:.3f}, {hi:.3f}] (n_eff {n:.0f})")
        inside[name] = lo <= m <= hi
    print("; ".join(report))
    assert {"heading", "tilt", "dr_velocity"} <= set(nis_runs)
    assert all(inside.values()), "; ".join(report)
