"""Consistency with an estimated profile: simulate, align with estimated clock offsets and run the
filter with ``calibration/estimated.toml`` (what ``gins pipeline`` does), over several seeds.

The time-averaged NEES (the report's nine terms, forward filter) and each sensor's NIS against
their two-sided 95% chi-square bands, for the effective number of independent epochs pooled over
the runs (``gins.report.metrics.effective_sample_size``: consecutive errors are correlated): the
NEES's, the heading's and the tilt's inside; the DR velocity's bounded, with what keeps it from its
band (measured: NEES 8.598 [8.532, 9.480], heading 1.051 [0.945, 1.056], tilt 2.906 [2.892, 3.110],
DR velocity 0.841; the DR velocity inside its band is a known failure, marked so). Each run's [mag]
is calibrated on a tumble of its own seed, the accelerometer's bias taken out of its dip constraint.

The tilt compensates the vehicle's own acceleration (the speed log's rate along x, the turn's
w x v across, its gyro bias in H, the Coriolis acceleration of the filter's own velocity over the
ground with its H in VEL, the window's turn to its stamp with the body's rate against the
navigation frame: ``tilt.body_acceleration``, ``tilt.innovation``), with the profile's allowance
for ekf-rk4 per body axis, ``[aiding.tilt_model_std_by_filter] ekf-rk4`` = (2.25e-3 +- 1.0e-3,
8.2e-4 +- 1.8e-4, the floor 1e-4) m/s^2, estimated from the two bundled trolley runs
(sample_logs/trolley-rect.mcap seed 4, trolley-line.mcap seed 3, pooled) by ``gins calibrate
aiding`` (innovation covariance matching: calibration/make.sh). Before it the profile had none and
the filter kind's 0.03 (``filters.TILT_MODEL_STD``) gave NEES 7.770 [8.495, 9.520], heading 1.037,
tilt 0.082, DR velocity 1.006; one value for the three axes estimated from trolley-rect alone
(6.04e-4 +- 1.2e-4) gave tilt 2.825, just below its band, the along-path axis (the speed rate's
compensation) under-allowed and the vertical over-allowed. At ``TIGHT`` (5e-4 on every axis) the
tilt is inside too (2.938 [2.893, 3.109], NEES 8.655 [8.539, 9.473], heading 1.052; DR velocity
0.845). Since the curvature noise went on its own body axis (``engine.interpolation_noise``) a
tight allowance no longer costs the accelerometer's x bias (ten rectangles: RMS 0.75e-3 m/s^2 at
6e-4, 0.71e-3 at 0.03; it was 2.19e-3 and 1.51e-3). The estimate is ekf-rk4's only: ekf and
kf-rk4 keep their 0.03 (docs/navigation.md, tilt).

The DR velocity's shortfall is across the path (``benchmarks/consistency_terms.py``, the legs at
0.5 m/s): along it y^2/S is 0.86 (the estimated speed noise), across it 0.08 horizontally and
0.05 vertically, the 1 deg direction noise (R 7.6e-5 (m/s)^2 across) against a simulator whose
vehicles move along their body x exactly. With the simulator's 0.05 deg and the tight allowance
the two across components are still 0.54 and 0.39 (DR NIS 1.63, NEES 9.74 above its band): the
filter's INS velocity covariance between the 1 Hz updates exceeds what the velocity does, and
``gins calibrate aiding`` finds no direction noise that matches (its across-path excess y^2 -
H P- H^T is negative: nothing written).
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


TIGHT = 5e-4   # m/s^2: the compensated tilt's allowance that puts its NIS in its band (ekf-rk4)


def _pooled(nees_runs: list, nis_runs: dict) -> dict:
    out = {"nees": (float(np.mean(np.concatenate(nees_runs))),
                    *_band(9, sum(effective_sample_size(x) for x in nees_runs)))}
    for name, rs in nis_runs.items():
        out[name] = (float(np.mean(np.concatenate(rs))), *_band(DOF[name], sum(effective_sample_size(x) for x in rs)))
    out["text"] = "; ".join(f"{k} {m:.3f} [{lo:.3f}, {hi:.3f}]" for k, (m, lo, hi) in out.items())
    return out


@pytest.fixture(scope="module")
def all_runs() -> dict:
    """The runs' NEES and NIS, pooled: {allowance: {name: (mean, lo, hi)}} with the bands for the
    effective number of independent epochs, and the text of all; the allowance None (the profile's
    estimate for ekf-rk4) and ``TIGHT``, on the same aligned logs."""
    est = profile.load(ROOT / "calibration" / "estimated.toml")
    acc = {None: ([], {}), TIGHT: ([], {})}
    for seed in SEEDS:
        lg = simulate("trolley-rect", seed=seed, profile=_truth_for(seed))
        al = align(lg, estimate=True).log
        prof = _calibrated(est, seed)
        for allow, (nees_runs, nis_runs) in acc.items():
            nav = run_filter(al, prof, "ekf-rk4", Options(smooth=False, tilt_model_std=allow)).nav
            err = truth_errors(nav, al["truth"], local_origin(al["gps"], nav))
            nees = sum((err[e].to_numpy() / nav[s].to_numpy()) ** 2 for e, s in COLS)
            nees_runs.append(nees[np.isfinite(nees)])
            for c in nav.columns:
                v = nav[c].to_numpy()
                if c.startswith("nis_") and np.isfinite(v).any():
                    nis_runs.setdefault(c[4:], []).append(v[np.isfinite(v)])
    out = {allow: _pooled(*r) for allow, r in acc.items()}
    for allow, o in out.items():
        print(f"tilt allowance {allow}: {o['text']}")
    return out


@pytest.fixture(scope="module")
def runs(all_runs) -> dict:
    return all_runs[None]


def test_heading_nis_inside_its_band(runs):
    m, lo, hi = runs["heading"]
    assert lo <= m <= hi, runs["text"]     # measured 1.052 [0.945, 1.056]


def test_nees_inside_its_band(runs):
    # measured 8.598 for the band [8.532, 9.480] with the estimated allowance; 7.770 for [8.495,
    # 9.520] at the filter kind's 0.03 before it (the level attitude and velocity terms low: pitch
    # 0.84, roll 0.46, v_e 0.53, v_u 0.33)
    m, lo, hi = runs["nees"]
    assert lo <= m <= hi, runs["text"]


def test_tilt_nis_inside_its_band(runs):
    # measured 2.906 for [2.892, 3.110] with the profile's allowance per body axis; 0.082 at the
    # filter kind's 0.03, 2.825 with one value for the three axes
    m, lo, hi = runs["tilt"]
    assert lo <= m <= hi, runs["text"]


def test_dr_velocity_nis_where_measured(runs):
    """What keeps it from its band (a regression bound, two-sided, about the measured): the path's
    dof is the measured speed noise's, the two across it nearly noise-free in the simulator (its
    vehicles move along their body x exactly) while the default direction noise is a real vehicle's
    1 deg of sideslip (``benchmarks/consistency_terms.py``: across the path y^2/S 0.08
    horizontally, 0.05 vertically; along it 0.86), and the INS velocity's covariance between the 1 Hz
    updates alone exceeds the across-path innovations (``gins calibrate aiding`` finds no direction
    noise that matches them)."""
    assert 0.7 < runs["dr_velocity"][0] < 1.0, runs["text"]      # measured 0.841 (band ~[2.9, 3.1])


def test_the_tight_allowance_puts_the_tilt_and_the_nees_in_their_bands(all_runs):
    """With the compensated tilt's allowance at ``TIGHT`` its NIS and the NEES are inside their
    bands (the curvature noise kept on its own body axis: spread over the three, 6e-4 did it at
    the cost of the accelerometer's x bias, docs/navigation.md#covariance-prediction); the DR
    velocity is not (0.845: its across-path components, as with the profile's allowance)."""
    r = all_runs[TIGHT]
    for name in ("tilt", "nees"):
        m, lo, hi = r[name]
        assert lo <= m <= hi, r["text"]    # measured tilt 2.938 [2.893, 3.109], NEES 8.655 [8.539, 9.473]


@pytest.mark.xfail(strict=True, reason="known (issue 13): the DR velocity's across-path components (the 1 deg "
                   "direction noise; the INS velocity's covariance between the 1 Hz updates exceeds what the "
                   "across-path innovations do)")
def test_dr_velocity_nis_inside_its_band(runs):
    m, lo, hi = runs["dr_velocity"]
    assert lo <= m <= hi, runs["text"]
