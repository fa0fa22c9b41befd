"""``gins calibrate aiding``: the tilt allowance (and the DR direction noise) by innovation covariance matching.

- the estimator against an independent filter: a linear-Gaussian random walk measured with a known
  noise plus an unknown one, its own Kalman filter re-run at each estimate (the iteration the
  calibration does), over seeds: the unknown variance recovered, the reported std covering the scatter;
  the DR velocity's across-path direction noise alike;
- simulated trolley runs (seeds the consistency test does not use): the estimated allowance puts the
  tilt NIS in its band; the terms it rests on (``gins.nav.update_terms``) give back the kernel's NIS;
- the CLI end to end on a small log, and bad inputs: exit 2, one line.
"""

from __future__ import annotations

import copy
import tomllib
from pathlib import Path

import numpy as np
import pytest
from scipy.stats import chi2

from gins import profile
from gins.align import align
from gins.calib import aiding
from gins.io import write_log
from gins.nav.filters import Options, run_filter
from gins.nav.state import ATT, N_BLOCKS, VEL
from gins.nav.update_terms import UpdateTerms
from gins.report.metrics import effective_sample_size
from gins.sim import simulate
from tests.conftest import make_log, one_line_error

ROOT = Path(__file__).resolve().parents[2]
PROFILE = ROOT / "calibration" / "estimated.toml"


# --- the estimator against an independent linear-Gaussian filter

def _random_walk_kf(rng, n: int, q: float, r_known: np.ndarray, extra, assumed, rho: float = 0.0,
                    p0: float = 1.0) -> UpdateTerms:
    """A 3-axis random walk x_k = x_{k-1} + w (var q per axis) measured as z = x + v, v ~ N(0,
    r_known_k + extra) (r_known (n, 3) known per update, ``extra`` the unknown part, one or per
    axis), filtered by its Kalman filter assuming R = r_known + assumed (one or per axis): the
    terms of its updates. ``rho`` > 0: the unknown part an AR(1) sequence of that lag-one
    correlation instead (its variance ``extra``); ``p0`` the prior variance."""
    x = np.zeros(3)
    xh = np.zeros(3)
    P = np.full(3, p0)
    e = np.zeros(3)
    y, hph, R = np.empty((n, 3)), np.empty((n, 3)), np.empty((n, 3))
    for k in range(n):
        x = x + rng.standard_normal(3) * np.sqrt(q)
        P = P + q
        if rho:
            e = rho * e + np.sqrt((1 - rho**2) * extra) * rng.standard_normal(3)
            z = x + rng.standard_normal(3) * np.sqrt(r_known[k]) + e
        else:
            z = x + rng.standard_normal(3) * np.sqrt(r_known[k] + extra)
        Rk = r_known[k] + assumed
        y[k], hph[k], R[k] = z - xh, P, Rk
        K = P / (P + Rk)
        xh = xh + K * (z - xh)
        P = (1 - K) * P
    eye = np.eye(3)
    z4 = np.zeros((n, 5))
    z4[:, 3] = 0.5    # compensated (``aiding.compensated``)
    le = np.full(N_BLOCKS, -1)
    return UpdateTerms(np.arange(n, dtype=float), y, hph[:, :, None] * eye, R[:, :, None] * eye,
                       np.zeros((n, 3, 3)), z4, np.full(n, np.nan), le)


def _iterate(rng_seed: int, n: int, q: float, extra: np.ndarray) -> aiding.Estimate:
    """The calibration's iteration on the random walk: re-run at each estimate until every axis's
    moves < 5%."""
    a = np.full(3, 0.03)
    for _ in range(aiding.MAX_ITERATIONS):
        rng = np.random.default_rng(rng_seed)     # the same measurements each run, as a log
        r_known = np.random.default_rng(rng_seed + 1).uniform(0.5, 2.0, (n, 3)) * 1e-6
        est = aiding.tilt_match(_random_walk_kf(rng, n, q, r_known, extra, a * a), a)
        if np.all(np.abs(est.value - a) / a < aiding.TOLERANCE):
            return est
        a = est.value
    raise AssertionError("did not settle")


TRUE_AXES = np.array([1e-3, 5e-4, 2.5e-4])   # m/s^2: an unknown noise of its own on each axis


def test_covariance_matching_recovers_an_unknown_noise_of_a_linear_gaussian_filter():
    """20 seeds of 2,000 updates, an unknown noise of its own per axis ((1e-3, 5e-4, 2.5e-4)^2)
    beside a known 1e-6 and a process noise of 1e-7: each axis's estimate of a_k^2 within 3.5 of its
    reported stds of the truth, the 60 z-scores' spread that of a standard normal (the std neither
    too small nor too large), their mean near 0. Measured: mean z -0.24, std of z 0.94, |z| at most
    2.5."""
    truth = TRUE_AXES**2
    z = []
    for seed in range(20):
        est = _iterate(1000 + seed, 2000, 1e-7, truth)
        z.extend((est.var - truth) / est.var_std)
    z = np.array(z)
    assert np.abs(z).max() < 3.5, z
    assert 0.7 < z.std(ddof=1) < 1.3, z          # the reported std covers the scatter, two-sided
    assert abs(z.mean()) < 3 * 1.0 / np.sqrt(len(z)), z



def test_each_axis_has_its_own_std():
    """The known noise different per axis (x1, x4, x0.25 of the test above's): each axis's 20
    z-scores spread as a standard normal's on their own (measured: std 0.88, 0.86, 0.71, |z| at
    most 1.7); with one axis's std for all three (x's) they spread 1.76 on y and 0.17 on z, which
    the spread over the 60 together did not show (the axes' stds alike above)."""
    scale = np.array([1.0, 4.0, 0.25])
    truth = TRUE_AXES**2
    z = []
    for seed in range(20):
        a = np.full(3, 0.03)
        for _ in range(aiding.MAX_ITERATIONS):
            r_known = np.random.default_rng(seed + 2001).uniform(0.5, 2.0, (2000, 3)) * 1e-6 * scale
            est = aiding.tilt_match(_random_walk_kf(np.random.default_rng(seed + 2000), 2000, 1e-7, r_known, truth,
                                                    a * a), a)
            if np.all(np.abs(est.value - a) / a < aiding.TOLERANCE):
                break
            a = est.value
        else:
            raise AssertionError(f"seed {seed} did not settle")
        z.append((est.var - truth) / est.var_std)
    sd = np.array(z).std(axis=0, ddof=1)
    assert np.all((0.45 < sd) & (sd < 1.5)), sd

def test_runs_are_pooled_as_one_sample():
    """Two runs' updates matched together give what their updates matched as one record give (the
    estimating equation's sums over both), and the pooled estimate lies between the two alone. The
    runs differ in length and in their known noise (so in S): two runs alike would let a mean of
    the runs' own estimates, or weights normalized per run, pass as pooling."""
    u1 = _random_walk_kf(np.random.default_rng(11), 800, 1e-7, np.full((800, 3), 1e-6), TRUE_AXES**2, 1e-6)
    u2 = _random_walk_kf(np.random.default_rng(12), 500, 1e-7, np.full((500, 3), 3e-6), (2 * TRUE_AXES) ** 2, 1e-6)
    both = aiding.tilt_match([u1, u2], 1e-3)
    one = UpdateTerms(*(np.concatenate([getattr(u1, f), getattr(u2, f)]) for f in ("t", "y", "HPH", "R", "H", "z",
                                                                                   "nis")), u1.le)
    np.testing.assert_allclose(both.var, aiding.tilt_match(one, 1e-3).var, rtol=1e-12)
    a1, a2 = aiding.tilt_match(u1, 1e-3).var, aiding.tilt_match(u2, 1e-3).var
    assert np.all((np.minimum(a1, a2) < both.var) & (both.var < np.maximum(a1, a2))), (a1, a2, both.var)
    assert both.n == 1300



def test_the_weights_are_one_over_s_so_the_fixed_point_has_nis_one_per_axis():
    """The weights 1/S_kk (the module's): the estimate's excess over the run's allowance is the
    updates' mean y_k^2 / S_kk - 1 over their mean 1 / S_kk, on each axis and over pooled runs, so
    the fixed point (estimate = allowance) is where each axis's mean y_k^2 / S_kk is 1 (weights
    1/S^2, the Gaussian maximum likelihood, leave it off 1; to rounding here: 1e-12)."""
    r_known = np.random.default_rng(5).uniform(0.5, 2.0, (600, 3)) * 1e-6
    a0 = np.array([2e-3, 1e-3, 5e-4])
    runs = [_random_walk_kf(np.random.default_rng(s), 600, 1e-7, r_known, TRUE_AXES**2, a0**2) for s in (21, 22)]
    est = aiding.tilt_match(runs, a0)
    S = np.concatenate([np.diagonal(u.HPH + u.R, axis1=1, axis2=2) for u in runs])
    y = np.concatenate([u.y for u in runs])
    np.testing.assert_allclose((y**2 / S).mean(axis=0) - 1, (est.var - a0**2) * (1 / S).mean(axis=0), rtol=1e-9,
                               atol=1e-12)

def test_the_reported_std_counts_correlated_updates_by_their_effective_number():
    """The unknown noise an AR(1) sequence (lag-one correlation 0.9: each update worth about a tenth
    of one), the state known (no process noise, P0 1e-12: nothing absorbs the correlated part) and
    the known noise small beside it: over 20 seeds the 60 z-scores of the estimated a_k^2 spread as a
    standard normal's only because the std counts the effective number of updates (measured: z
    std 1.22, |z| at most 3.4, 249 of 2,000 updates effective; without the effective number the
    std is 2.8 times too small)."""
    truth = 5e-4**2
    z, n_eff = [], []
    for seed in range(20):
        a = np.full(3, 0.03)
        for _ in range(aiding.MAX_ITERATIONS):
            r_known = np.random.default_rng(seed + 1).uniform(0.5, 2.0, (2000, 3)) * 1e-8
            est = aiding.tilt_match(_random_walk_kf(np.random.default_rng(seed), 2000, 0.0, r_known, truth, a * a,
                                                    rho=0.9, p0=1e-12), a)
            if np.all(np.abs(est.value - a) / a < aiding.TOLERANCE):
                break
            a = est.value
        z.extend((est.var - truth) / est.var_std)
        n_eff.extend(est.n_effective)
    z = np.array(z)
    assert np.abs(z).max() < 5.0, z
    assert 0.7 < z.std(ddof=1) < 1.8, z
    assert 120 < np.mean(n_eff) < 500, n_eff


def test_covariance_matching_clips_at_the_floor_when_the_model_covers_the_innovations():
    """No unknown noise and a filter assuming a large one: the excess is negative, the estimate the
    floor (never negative, never NaN), and the next run's estimate stays there."""
    rng = np.random.default_rng(7)
    r_known = np.full((1000, 3), 1e-6)
    est = aiding.tilt_match(_random_walk_kf(rng, 1000, 1e-7, r_known, 0.0, 0.03**2), 0.03)
    assert np.all(est.value == aiding.TILT_FLOOR)
    assert np.all(est.var < 0)
    assert np.all(np.isinf(est.value_std))        # no std at the floor


def _dr_kf(rng, n: int, s: float, sig_dir: float, assumed_dir: float, q: float = 1e-6) -> UpdateTerms:
    """A velocity random walk (VEL, 3) measured along a path turning in the horizontal plane at speed
    s: speed noise 0.01 m/s along, direction noise sig_dir [rad] times s across; its Kalman filter
    assuming ``assumed_dir``. H = [I, -[v x]] (the ATT columns carry the path, their states fixed)."""
    le = np.full(N_BLOCKS, -1)
    le[VEL], le[ATT] = 0, 3
    x, xh, P = np.zeros(3), np.zeros(3), np.eye(3) * 1e-2
    y, hph, R, H = np.empty((n, 3)), np.empty((n, 3, 3)), np.empty((n, 3, 3)), np.zeros((n, 3, 6))
    for k in range(n):
        psi = 0.01 * k
        u = np.array([np.sin(psi), np.cos(psi), 0.0])
        v = u * s
        along = np.outer(u, u)

        x = x + rng.standard_normal(3) * np.sqrt(q)
        P = P + np.eye(3) * q
        z = x + rng.multivariate_normal(np.zeros(3), along * 0.01**2 + (np.eye(3) - along) * (sig_dir * s) ** 2)
        Rk = along * 0.01**2 + (np.eye(3) - along) * (assumed_dir * s) ** 2 + np.eye(3) * 1e-8
        S = P + Rk
        y[k], hph[k], R[k] = z - xh, P, Rk
        H[k, :, :3] = np.eye(3)
        H[k, :, 3:] = -np.array([[0, -v[2], v[1]], [v[2], 0, -v[0]], [-v[1], v[0], 0]])
        K = P @ np.linalg.inv(S)
        xh = xh + K @ (z - xh)
        P = (np.eye(3) - K) @ P
    return UpdateTerms(np.arange(n, dtype=float), y, hph, R, H, np.zeros((n, 5)), np.full(n, np.nan), le)


def test_the_direction_noise_is_recovered_across_the_path_and_refused_when_not_there():
    """Direction noise 1 deg at 0.5 m/s, the filter assuming 0.2 deg: recovered within 3 of its
    stds (10 seeds, 1,500 updates; measured z-scores within +-2, spread 0.7-1.3); with none in the
    data the estimate is not well defined (NaN: the profile's value is kept)."""
    deg = np.pi / 180
    z = []
    for seed in range(10):
        d = 1.0
        for _ in range(aiding.MAX_ITERATIONS):
            est = aiding.dr_match(_dr_kf(np.random.default_rng(seed), 1500, 0.5, 1.0 * deg, d * deg), d)
            if abs(est.value - d) / d < aiding.TOLERANCE:
                break
            d = est.value
        z.append((est.var - deg**2) / est.var_std)
    z = np.array(z)
    assert np.abs(z).max() < 3.5, z
    assert 0.5 < z.std(ddof=1) < 1.6, z
    none = aiding.dr_match(_dr_kf(np.random.default_rng(3), 1500, 0.5, 0.0, 1.0 * deg), 1.0)
    assert np.isnan(none.value), none


# --- simulated trolley runs

SEEDS = (600, 601, 602, 603)   # the consistency test uses 500-507, the bundled log seed 4


@pytest.fixture(scope="module")
def trolley_runs():
    est = profile.load(PROFILE)
    prof = copy.deepcopy(est)
    prof.get("aiding", {}).pop("tilt_model_std_by_filter", None)   # start from the filter kind's default
    out = []
    for seed in SEEDS:
        al = align(simulate("trolley-rect", seed=seed), estimate=True).log
        res = aiding.calibrate(al, prof)
        nav = run_filter(al, prof, "ekf-rk4", Options(tilt_model_std=res.tilt_model_std,
                                                      keep_updates=("tilt",))).nav
        out.append((res, nav))
    return out


def test_the_estimated_allowance_puts_the_tilt_nis_in_its_band(trolley_runs):
    """Each run calibrated on itself, then filtered with its estimate: the tilt NIS pooled over the
    four runs inside its two-sided 95% band for the effective number of epochs (measured 2.958 for
    [2.851, 3.152]; at the default 0.03 m/s^2 it is 0.08), each axis's estimate at least the floor
    and below 4.5e-3 m/s^2, and settled (measured, x / y / z: 2.1e-3 / 6.4e-4 / floor, 1.2e-3 /
    5.5e-4 / floor, floor / 6.0e-4 / 1.04e-4, 1.3e-3 / floor / floor). One 330 s
    log pins the along-path axis only to about 2e-3 m/s^2 (its excess rests on the start, the stop
    and four corners), the across one to 3e-4."""
    nis = [nav["nis_tilt"].to_numpy() for _, nav in trolley_runs]
    nis = [x[np.isfinite(x)] for x in nis]
    n_eff = sum(effective_sample_size(x) for x in nis)
    lo, hi = chi2.ppf([0.025, 0.975], 3 * n_eff) / n_eff
    m = float(np.mean(np.concatenate(nis)))
    vals = [r.tilt_model_std for r, _ in trolley_runs]
    print(f"tilt NIS {m:.3f} [{lo:.3f}, {hi:.3f}]; allowances {vals}; "
          f"stds {[r.tilt.value_std for r, _ in trolley_runs]}; a^2 {[r.tilt.var for r, _ in trolley_runs]}"
          f" +- {[r.tilt.var_std for r, _ in trolley_runs]}; runs {[len(r.history) for r, _ in trolley_runs]}")
    assert lo <= m <= hi, (m, lo, hi, vals)
    assert all(aiding.TILT_FLOOR <= v < 4.5e-3 for a in vals for v in a), vals
    assert all(r.converged for r, _ in trolley_runs)


def test_the_dr_direction_noise_is_not_defined_on_the_trolley(trolley_runs):
    """The simulated trolley moves exactly along its body x, and the INS velocity's covariance
    between the 1 Hz updates exceeds what its across-path innovations do (tests/nav/
    test_consistency_estimated.py): no direction noise can match them; nothing written."""
    for res, _ in trolley_runs:
        assert res.direction_std_deg is None, res.direction_reason
        assert res.dr is not None and res.dr.var < 0, res.dr
        assert "not" in res.direction_reason


def test_the_recomputed_innovation_covariance_gives_back_the_kernels_nis():
    """``update_terms``: S = H P- H^T + R from the smoother's records, the epoch's earlier updates
    applied, against the NIS the kernel computed with its own S: the DR velocity (alone in its epoch)
    to 1e-3 (measured 6.0e-4 at most, 7.8e-6 in the median), the tilt (after the magnetometer heading
    of its stamp; H at the epoch's updated state) to 0.6% after the first update and 3e-4 in the
    median (measured 0.28%, 1.2e-4); the first, 5.6% (measured), where the initial attitude's large
    correction moves H's linearization point, to 12%."""
    al = align(simulate("trolley-rect", seed=604, duration=120), estimate=True).log
    res = run_filter(al, profile.load(PROFILE), "ekf-rk4", Options(keep_updates=("tilt", "dr_velocity")))
    dr, ti = res.updates["dr_velocity"], res.updates["tilt"]
    assert len(dr.t) > 80 and len(ti.t) > 100
    assert np.max(np.abs(dr.recomputed_nis() / dr.nis - 1)) < 1e-3
    rel = np.abs(ti.recomputed_nis() / ti.nis - 1)
    assert rel[1:].max() < 6e-3 and np.median(rel) < 3e-4 and rel[0] < 0.12, (rel[:3], rel.max(), np.median(rel))


# --- the CLI

@pytest.fixture(scope="module")
def small_trolley(tmp_path_factory) -> Path:
    path = tmp_path_factory.mktemp("aiding") / "trolley.mcap"
    write_log(simulate("trolley-rect", seed=605, duration=150), path)
    return path


def test_cli_writes_the_allowance_with_its_provenance_and_keeps_the_input(tmp_path, run, small_trolley):
    prof = tmp_path / "p.toml"
    prof.write_bytes(PROFILE.read_bytes())
    before = prof.read_bytes()
    out = tmp_path / "out.toml"
    code, stdout, err = run("calibrate", "aiding", small_trolley, "-p", prof, "-o", out)
    assert code == 0, err
    assert prof.read_bytes() == before                      # -p is never written unless -o names it
    assert "tilt_model_std" in stdout and "profile written" in stdout
    p = profile.load(out)                                   # a valid profile
    a = np.array(p["aiding"]["tilt_model_std_by_filter"]["ekf-rk4"])
    pv = p["provenance"]["aiding"]
    assert a.shape == (3,) and np.all((1e-4 <= a) & (a < 5e-3)), a
    assert pv["input"] == str(small_trolley) and len(pv["input_sha256"]) == 64
    var = np.array(pv["tilt_excess_var"])
    np.testing.assert_allclose(a, np.sqrt(np.maximum(var, aiding.TILT_FLOOR**2)))
    assert pv["tilt_at_floor"] == list(var < aiding.TILT_FLOOR**2)
    assert np.all(np.array(pv["tilt_excess_var_std"]) > 0) and pv["tilt_updates"] > 100 and pv["converged"] is True
    # this run's record whole: no key of the profile's earlier [provenance.aiding] left over (an axis
    # at the floor has no std: the bundled profile's has one for x and y, not z)
    assert sorted(pv.get("tilt_model_std_std", {})) == [k for k, f in zip("xyz", pv["tilt_at_floor"],
                                                                              strict=True) if not f], pv
    assert p["imu"] == profile.load(prof)["imu"] and p["mag"] == profile.load(prof)["mag"]
    with open(out, "rb") as f:
        assert "tilt_model_std_by_filter" in tomllib.load(f)["aiding"]
    # -o naming the profile itself: written over, explicitly
    code, _, err = run("calibrate", "aiding", small_trolley, "-p", prof, "-o", prof, "--filter", "ekf-rk4")
    assert code == 0, err
    np.testing.assert_allclose(profile.load(prof)["aiding"]["tilt_model_std_by_filter"]["ekf-rk4"], a, rtol=0.1)
    # two logs pooled: both named in the provenance (two runs: the same log twice is refused)
    second = tmp_path / "trolley-2.mcap"
    write_log(simulate("trolley-rect", seed=609, duration=150), second)
    code, _, err = run("calibrate", "aiding", small_trolley, second, "-p", PROFILE, "-o", tmp_path / "two.toml")
    assert code == 0, err
    assert profile.load(tmp_path / "two.toml")["provenance"]["aiding"]["input"] == [str(small_trolley), str(second)]


def test_cli_bad_inputs_exit_2_with_one_line_and_write_nothing(tmp_path, run, small_trolley):
    out = tmp_path / "out.toml"
    # no speed stream
    lg = simulate("trolley-rect", seed=606, duration=60)
    del lg.streams["speed"]
    nospeed = tmp_path / "nospeed.mcap"
    write_log(lg, nospeed)
    err = one_line_error(run, "calibrate", "aiding", nospeed, "-p", PROFILE, "-o", out)
    assert err.startswith(f"gins: error: {nospeed}: ") and "speed" in err, err
    # too few tilt updates (20 s)
    short = tmp_path / "short.mcap"
    write_log(simulate("trolley-rect", seed=607, duration=20), short)
    err = one_line_error(run, "calibrate", "aiding", short, "-p", PROFILE, "-o", out)
    assert err.startswith(f"gins: error: {short}: ") and "tilt updates" in err, err
    # a profile without the IMU constants, a missing log, an output over the log
    bad = tmp_path / "bad.toml"
    bad.write_text("[meta]\nname = 'x'\n")
    err = one_line_error(run, "calibrate", "aiding", small_trolley, "-p", bad, "-o", out)
    assert str(bad) in err and "imu" in err, err
    err = one_line_error(run, "calibrate", "aiding", tmp_path / "none.mcap", "-p", PROFILE, "-o", out)
    assert "none.mcap" in err, err
    err = one_line_error(run, "calibrate", "aiding", small_trolley, "-p", PROFILE, "-o", small_trolley)
    assert "overwrite" in err, err
    # a log without an IMU
    lg = make_log(60)
    del lg.streams["imu"]
    noimu = tmp_path / "noimu.mcap"
    write_log(lg, noimu)
    err = one_line_error(run, "calibrate", "aiding", noimu, "-p", PROFILE, "-o", out)
    assert err.startswith(f"gins: error: {noimu}: "), err
    assert not out.exists()


def test_cli_refuses_an_output_it_cannot_write_before_running(tmp_path, run, small_trolley):
    """-o naming a folder, or an existing file that is not a profile: refused up front, the error
    naming the output (before: the filter ran, then "<folder>/../.name.<tag>.tmp: Is a directory"
    named a temporary, or the whole calibration ran before the output's TOML error)."""
    folder = tmp_path / "folder"
    folder.mkdir()
    code, _, err = run("calibrate", "aiding", small_trolley, "-p", PROFILE, "-o", folder)
    assert code == 2 and "run 1" not in err, err
    assert err.strip().splitlines()[-1] == f"gins: error: output {folder} is a folder; give a file path", err
    junk = tmp_path / "notes.toml"
    junk.write_text("this is not toml = = \n")
    before = junk.read_bytes()
    code, _, err = run("calibrate", "aiding", small_trolley, "-p", PROFILE, "-o", junk)
    assert code == 2 and "run 1" not in err, err
    assert err.strip().splitlines()[-1].startswith(f"gins: error: {junk}: not a valid TOML profile"), err
    assert junk.read_bytes() == before and list(folder.iterdir()) == []


def test_cli_refuses_a_log_given_twice(tmp_path, run, small_trolley):
    """The same LOG twice (by another path, or a byte-identical copy) would be pooled as twice the
    updates, its std too small by sqrt(2): refused, one line naming both (before: pooled, 660
    updates from the 330 of trolley-rect)."""
    out = tmp_path / "out.toml"
    copy_ = tmp_path / "copy.mcap"
    copy_.write_bytes(small_trolley.read_bytes())
    other = Path(str(small_trolley.parent) + "/../" + small_trolley.parent.name + "/" + small_trolley.name)
    for second in (other, copy_):
        err = one_line_error(run, "calibrate", "aiding", small_trolley, second, "-p", PROFILE, "-o", out)
        assert f"{second}" in err and f"{small_trolley}" in err and "twice" in err, err
    assert not out.exists()


def test_the_allowance_is_read_per_filter_kind():
    """``[aiding.tilt_model_std_by_filter]`` before ``[aiding] tilt_model_std`` before the kind's
    default; an option before either (``filters._with_tilt_model``): the estimate for ekf-rk4 leaves
    ekf and kf-rk4 at their 0.03."""
    from gins.nav.filters import TILT_MODEL_STD, _with_tilt_model

    def axes(opts, filt, aid):
        return _with_tilt_model(opts, filt, aid).tilt_model_std

    by = {"tilt_model_std_by_filter": {"ekf-rk4": [2e-3, 8e-4, 1e-4]}}
    assert axes(Options(), "ekf-rk4", by) == (2e-3, 8e-4, 1e-4)
    assert axes(Options(), "ekf", by) == (TILT_MODEL_STD["ekf"],) * 3 == (0.03,) * 3
    assert axes(Options(), "kf-rk4", by) == (0.03,) * 3
    both = {**by, "tilt_model_std": 1e-3, "tilt_dynamic_std": 0.05}
    assert axes(Options(), "ekf-rk4", both) == (2e-3, 8e-4, 1e-4)
    assert axes(Options(), "ekf", both) == (1e-3,) * 3
    assert axes(Options(tilt_model_std=2e-3), "ekf-rk4", both) == (2e-3,) * 3
    assert axes(Options(tilt_dynamic_std=0.04), "ekf-rk4", both) == (0.04,) * 3
    np.testing.assert_allclose(profile.load(PROFILE)["aiding"]["tilt_model_std_by_filter"]["ekf-rk4"],
                               [2.25e-3, 8.23e-4, 1e-4], rtol=0.01)


def test_the_update_terms_do_not_depend_on_where_the_log_is_cut():
    """The terms come a chunk at a time (an epoch never straddles two): cut into windows of 40 IMU
    intervals and chunks of 7 epochs, the same updates and the same numbers (to 1e-9 relative)."""
    from gins.io.spill import Scratch
    from gins.nav import filters, inputs
    from gins.nav.output import MemorySink

    al = align(simulate("trolley-rect", seed=608, duration=90), estimate=True).log
    prof = profile.load(PROFILE)
    opts = Options(keep_updates=("tilt", "dr_velocity", "heading"))
    out = []
    for window, max_epochs in ((None, None), (40, 7)):
        with Scratch() as scratch:
            out.append(filters.run(inputs.from_log(al), prof, "ekf-rk4", opts, MemorySink(), scratch,
                                   window=window, max_epochs=max_epochs).updates)
    for name in ("tilt", "dr_velocity", "heading"):
        a, b = out[0][name], out[1][name]
        assert len(a.t) > 50 and np.array_equal(a.t, b.t) and np.array_equal(a.used, b.used), name
        for x, y in ((a.y, b.y), (a.HPH, b.HPH), (a.R, b.R)):
            np.testing.assert_allclose(x, y, rtol=1e-9, atol=1e-15)


def test_update_terms_of_a_kind_without_updates_have_the_full_shapes():
    """A kind asked for that has no update in the run: empty terms shaped as a full one's (z of
    Z_WIDTH values, H over the whole error state), so that a caller's ``z[:, 4]`` or ``H[..., le[X]]``
    selects nothing rather than raising (before: z (0, 4), H over le.max() + 3)."""
    from gins.nav.measurements import BY_NAME
    from gins.nav.measurements.base import MP_SIZE, Z_WIDTH
    from gins.nav.state import ins_layout
    from gins.nav.update_terms import Collector

    lay = ins_layout(15, ("CURRENT", "SPEED_SCALE", "AOA", "HEADING_BIAS"))
    u = Collector(("tilt", "gps"), lay.nom, lay.err, np.zeros(MP_SIZE)).result()
    for name in ("tilt", "gps"):
        d = BY_NAME[name].dof
        assert u[name].z.shape == (0, Z_WIDTH) and u[name].H.shape == (0, d, lay.n_err), name
        assert not aiding.compensated(u[name]).any()


@pytest.mark.parametrize("slope", [-1.0, -2.0, -0.5, 0.5])
def test_the_damped_iteration_settles_where_plain_fixed_point_steps_would_not(slope):
    """``aiding._next`` on a run whose estimate moves against its value (est(a) = b + slope (a - b),
    b = 6e-4, from 0.03, as ``calibrate`` starts it: step [0, 1]): a plain fixed-point step cycles at
    slope -1 and diverges at -2; the damped one settles within ``MAX_ITERATIONS`` to ``TOLERANCE``
    (fails with the damping dropped)."""
    b = 6e-4

    def est(a: float) -> float:
        return max(b + slope * (a - b), aiding.TILT_FLOOR)

    a, step = 0.03, [0.0, 1.0]
    for _ in range(aiding.MAX_ITERATIONS):
        e = est(a)
        if abs(e - a) / a < aiding.TOLERANCE:
            break
        a = aiding._next(a, e, step)
    else:
        raise AssertionError(f"did not settle: a {a}, step {step}")
    assert abs(a - b) / b < 2 * aiding.TOLERANCE, (a, step)


def test_an_axis_below_the_floor_has_no_std_in_text_json_or_provenance(tmp_path, run, small_trolley, monkeypatch):
    """An axis whose excess is positive but below the floor's variance (written as the floor) is "at
    the floor" everywhere: the text says so, the JSON's std is null and the provenance has none, as
    for a negative excess (before: the text and JSON gave the delta method's std of sqrt(var) beside
    the floor's value while the provenance said at the floor)."""
    var = np.array([4e-6, -1e-8, 0.25 * aiding.TILT_FLOOR**2])    # x estimated, y negative, z below the floor
    est = aiding.Estimate(np.sqrt(np.maximum(var, aiding.TILT_FLOOR**2)), var, np.full(3, 1e-8), 300,
                          np.full(3, 300.0))
    res = aiding.Result(est, None, [float(x) for x in est.value], None, "none", [{"iteration": 1}], True, "ekf-rk4",
                        {"tilt": 3.0}, 3.0, [1.0, 1.0, 1.0])
    monkeypatch.setattr(aiding, "calibrate", lambda *a, **k: res)
    code, stdout, err = run("calibrate", "aiding", small_trolley, "-p", PROFILE, "-o", tmp_path / "t.toml")
    assert code == 0, err
    assert "y 0.0001 (the floor)" in stdout and "z 0.0001 (the floor)" in stdout, stdout
    assert "x 0.002 +- " in stdout, stdout
    pv = profile.load(tmp_path / "t.toml")["provenance"]["aiding"]
    assert pv["tilt_at_floor"] == [False, True, True]
    assert sorted(pv["tilt_model_std_std"]) == ["x"]
    code, stdout, err = run("calibrate", "aiding", small_trolley, "-p", PROFILE, "-o", tmp_path / "j.toml", "--json")
    assert code == 0, err
    import json

    std = json.loads(stdout)["tilt_model_std_std"]
    assert std[0] is not None and std[1] is None and std[2] is None, std
