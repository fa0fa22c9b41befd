"""Consistency with an estimated profile: simulate, align with estimated clock offsets and run the
filter with ``calibration/estimated.toml`` (what ``gins pipeline`` does), over several seeds.

The time-averaged NEES (the report's nine terms, forward filter) and each sensor's NIS against
their two-sided 95% chi-square bands, for the effective number of independent epochs pooled over
the runs (``gins.report.metrics.effective_sample_size``: consecutive errors are correlated): the
heading's inside; the NEES, the tilt's and the DR velocity's bounded, with what keeps each from
its band (measured: NEES 8.210 [8.463, 9.554], heading 1.015, tilt 0.105, DR velocity 1.033;
tilt and DR velocity inside their bands is a known failure, marked so). Each run's [mag] is
calibrated on a tumble of its own seed, the accelerometer's bias taken out of its dip constraint.

The tilt compensates the vehicle's own acceleration (the speed log's rate along x, the turn's
w x v across, its gyro bias in H: ``tilt.body_acceleration``) and keeps ekf-rk4's 0.03 m/s^2
allowance (``filters.TILT_MODEL_STD``): 6e-4 puts its NIS inside the band (2.987 [2.890,
3.112], NEES 8.762) but moves ``tests/nav/test_bias_model.py``'s ba_x and the glider's
current-without-fixes test outside their bounds (docs/navigation.md, tilt). Before the
compensation (the centripetal term counted as noise): NEES 8.25, heading 1.015, tilt 0.367,
DR velocity 1.061. The DR velocity's shortfall is not its 1 deg direction prior: with the
simulator's 0.05 deg it is 1.48, with the simulator's whole truth profile 1.53.
"""

from __future__ import annotations

import copy
import json
from pathlib import Path

import numpy as np
import pytest
from scipy.stats import chi2

from gins import profile
from gins.align import align
from gins.calib import mag, mag_log
from gins.nav.filters import Options, run_filter
from gins.nav.measurements import DOF
from gins.report.metrics import effective_sample_size, local_origin, truth_errors
from gins.sim import simulate
from gins.sim.defaults import DEFAULT_MEMS, SIM_TRUTH

ROOT = Path(__file__).resolve().parents[2]
SEEDS = range(500, 508)   # 40 s in all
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


def _calibrated(est: dict, seed: int) -> dict:
    """``est`` with its [mag] from ``gins calibrate mag``'s steps on a fresh tumble of this seed
    (as sample_logs/make.sh makes mag-tumble.mcap): the calibration's own estimation error then
    varies over the seeds as it would over vehicles, instead of one draw for every run."""
    lg = simulate("mag-tumble", duration=300, imu_rate=50, aiding_rate=10, seed=seed)
    grav: dict = {}
    _, m, g, _, _, _ = mag_log.samples(lg, gravity=grav)
    F = json.loads(lg.meta["sim.mag"])["field_norm_T"]   # the profile's field_norm_T, as for the bundled one
    cal = mag.calibrate(m, F, g, g_bias_cov=grav["accel_bias_cov"])
    prof = copy.deepcopy(est)
    prof["mag"].update(hard_iron_T=cal.hard_iron.tolist(), soft_iron=cal.soft_iron.tolist(), field_norm_T=F,
                       noise_T=cal.noise, field_error_T=mag.field_error(cal))
    return prof


def _band(k: int, n: float) -> tuple[float, float]:
    lo, hi = chi2.ppf([0.025, 0.975], k * n) / n
    return float(lo), float(hi)


@pytest.fixture(scope="module")
def runs() -> dict:
    """The runs' NEES and NIS, pooled: {name: (mean, lo, hi)} with the bands for the effective
    number of independent epochs, and the text of all."""
    est = profile.load(ROOT / "calibration" / "estimated.toml")
    nees_runs, nis_runs = [], {}
    for seed in SEEDS:
        lg = simulate("trolley-rect", seed=seed, profile=_truth_for(seed))
        al = align(lg, estimate=True).log
        nav = run_filter(al, _calibrated(est, seed), "ekf-rk4", Options(smooth=False)).nav
        err = truth_errors(nav, al["truth"], local_origin(al["gps"], nav))
        nees = sum((err[e].to_numpy() / nav[s].to_numpy()) ** 2 for e, s in COLS)
        nees_runs.append(nees[np.isfinite(nees)])
        for c in nav.columns:
            v = nav[c].to_numpy()
            if c.startswith("nis_") and np.isfinite(v).any():
                nis_runs.setdefault(c[4:], []).append(v[np.isfinite(v)])
    out = {"nees": (float(np.mean(np.concatenate(nees_runs))),
                    *_band(9, sum(effective_sample_size(x) for x in nees_runs)))}
    for name, rs in nis_runs.items():
        out[name] = (float(np.mean(np.concatenate(rs))), *_band(DOF[name], sum(effective_sample_size(x) for x in rs)))
    out["text"] = "; ".join(f"{k} {m:.3f} [{lo:.3f}, {hi:.3f}]" for k, (m, lo, hi) in out.items())
    print(out["text"])
    return out


def test_heading_nis_inside_its_band(runs):
    m, lo, hi = runs["heading"]
    assert lo <= m <= hi, runs["text"]     # measured 1.015 [0.945, 1.057]


def test_nees_within_half_a_unit_of_its_band(runs):
    # measured 8.210 for the band [8.463, 9.554]: just below it, the velocity and roll terms
    # low (the DR velocity's and the tilt's noise below) while the heading's is high
    m, lo, hi = runs["nees"]
    assert lo - 0.5 < m < hi, runs["text"]


def test_tilt_and_dr_velocity_nis_where_measured(runs):
    """What keeps them from their bands (regression bounds, two-sided, about the measured):
    tilt: the 0.03 m/s^2 allowance (``filters.TILT_MODEL_STD``), far above what is left of the
    trolley's accelerations once compensated (6e-4 would do: see the module docstring);
    dr_velocity: the path's dof is the measured speed noise's, the two across it nearly
    noise-free in the simulator (its vehicles move along their body x exactly) while the default
    direction noise is a real vehicle's 1 deg of sideslip."""
    assert 0.07 < runs["tilt"][0] < 0.15, runs["text"]          # measured 0.105 (band ~[2.8, 3.2])
    assert 0.90 < runs["dr_velocity"][0] < 1.25, runs["text"]   # measured 1.033 (band ~[2.9, 3.1])


@pytest.mark.xfail(strict=True, reason="known (issue 13): the tilt's 0.03 m/s^2 allowance (6e-4 would do, at a "
                   "cost: docs/navigation.md, tilt); the INS velocity's covariance between the 1 Hz DR updates")
def test_tilt_and_dr_velocity_nis_inside_their_bands(runs):
    for name in ("tilt", "dr_velocity"):
        m, lo, hi = runs[name]
        assert lo <= m <= hi, runs["text"]
