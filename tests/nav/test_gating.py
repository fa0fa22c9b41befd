"""The gate and the gating recovery (``gins.nav.gating``): after a run of rejections the covariance
the measurement sees is inflated, and the measurement is used only if it passes the gate against
the inflated covariance; an outlier its own noise cannot explain is still refused. The smoother's
record of P- takes the inflation as process noise of the epoch."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.stats import chi2

from gins.nav.gating import MAX_INFLATION, measure_update, record_recovery, recovery_prior

GATE = float(chi2.ppf(0.999, 1))
RECOVER_AFTER = 3
TOUCH = np.array([True, True, False])       # the measurement's blocks: states 0 and 1


def _run(P, y, R, n=RECOVER_AFTER, Pm_rec=None):
    """The same scalar measurement of state 0 ``n`` times in a row: the flags and the last result
    (a recovery's inflation added to ``Pm_rec``, when given)."""
    H = np.zeros((3, 3))
    H[0, 0] = 1.0
    run = np.zeros(1, dtype=np.int64)
    dx = np.zeros(3)
    flags = []
    for _ in range(n):
        P1, dx1, _, _, nis, flag, rec = measure_update(P, dx, np.array([y, 0.0, 0.0]), H, 1, np.array([[R]]), GATE,
                                                      TOUCH, run, 0, RECOVER_AFTER,
                                                      np.zeros((3, 3)) if Pm_rec is None else Pm_rec)
        flags.append(int(flag))
    return flags, P1, dx1, nis, rec


def _P(var):
    P = np.diag([var, var, 4.0])
    P[0, 1] = P[1, 0] = 0.5 * var
    return P


def test_an_over_confident_filter_is_recovered():
    """P says 1 cm, the state is 1 m off, the sensor's noise 1 cm: rejected twice, then the
    covariance is inflated until the innovation's NIS is 1 (f P + R = y^2: f = 9999) and the
    measurement is used. (Before: f = 2 NIS = 10,000 whatever R, then used ungated.)"""
    P = _P(1e-4)
    Pm_rec = P.copy()   # the epoch's recorded P-: the smoother's, with the inflation added
    flags, P1, dx1, nis, rec = _run(P, 1.0, 1e-4, Pm_rec=Pm_rec)
    assert flags == [0, 0, 2] and rec
    Pi = recovery_prior(P, TOUCH, np.array([[1.0, 0.0, 0.0]]), np.array([[1e-4]]), np.array([1.0]))
    assert np.allclose(Pm_rec, Pi, rtol=1e-15, atol=0) and Pm_rec[0, 0] > 1e3 * P[0, 0]
    assert nis == pytest.approx(1.0, rel=1e-9)            # the used NIS is the inflated one's
    f = (1.0 - 1e-4) / 1e-4
    assert dx1[0] == pytest.approx(f * 1e-4 / (f * 1e-4 + 1e-4), rel=1e-9)   # the inflated P's gain
    assert P1[2, 2] == P[2, 2]                           # a state it does not see is not inflated


def test_an_outlier_its_noise_cannot_explain_is_refused_after_the_run():
    """The covariance says 1 mm, the sensor 1 m, the innovation is 1 km: even the largest inflation
    (1e6: P 1 m^2) leaves a NIS of 5e5. Before the re-gate it was applied (flag 2) and moved the
    state by 500 m; now it is rejected and P and the estimate are left as they were."""
    P = _P(1e-6)
    flags, P1, dx1, nis, rec = _run(P, 1000.0, 1.0, n=RECOVER_AFTER + 2)
    assert flags == [0] * (RECOVER_AFTER + 2) and not rec
    assert np.array_equal(P1, P) and np.array_equal(dx1, np.zeros(3))
    assert nis > GATE


def test_inflation_along_a_two_dimensional_measurement():
    """h P_i h^T = f h P h^T; untouched states and their cross terms unchanged; P_i - P positive
    semi-definite; directions the measurement does not see keep their variance (numpy checks)."""
    from gins.nav.gating import inflate

    rng = np.random.default_rng(5)
    A = rng.normal(size=(6, 6))
    P = A @ A.T + 0.1 * np.eye(6)
    touch = np.array([True, True, True, True, False, False])
    H = np.zeros((2, 6))
    H[:, :3] = rng.normal(size=(2, 3))
    Pi = inflate(P, touch, H, 7.0)
    assert np.allclose(H @ Pi @ H.T, 7.0 * H @ P @ H.T, rtol=1e-10)
    assert np.array_equal(Pi[4:, :], P[4:, :]) and np.array_equal(Pi[:, 4:], P[:, 4:])
    assert np.linalg.eigvalsh(Pi - P).min() > -1e-10
    # a direction of the touched block that the measurement does not see and P does not tie to it
    Pd = np.diag([1.0, 2.0, 3.0, 4.0, 5.0, 6.0])
    Hd = np.zeros((1, 6))
    Hd[0, 0] = 1.0
    Pdi = inflate(Pd, touch, Hd, 9.0)
    assert Pdi[0, 0] == pytest.approx(9.0) and np.array_equal(np.diag(Pdi)[1:], np.diag(Pd)[1:])


def test_recovery_prior_inflates_only_what_the_measurement_sees():
    P = _P(1e-4)
    Hd = np.array([[1.0, 0.0, 0.0]])
    v, R = np.array([0.5]), np.array([[1e-4]])
    Pi = recovery_prior(P, TOUCH, Hd, R, v)
    f = (0.25 - 1e-4) / 1e-4                             # f P + R = v^2: the NIS is 1
    assert Pi[0, 0] == pytest.approx(f * P[0, 0], rel=1e-9)
    # along what it sees: P + (f - 1) P h^T h P / (h P h^T) on the touched block (numpy, by hand)
    t = TOUCH.astype(float)
    u = P[:, 0] * t
    assert np.allclose(Pi, P + (f - 1) * np.outer(u, u) / P[0, 0], rtol=1e-12, atol=1e-18)
    assert Pi[2, 2] == P[2, 2] or not TOUCH[2]
    rec = P.copy()
    record_recovery(rec, P, Pi)
    assert np.allclose(rec, Pi, rtol=0, atol=1e-15)
    assert recovery_prior(P, TOUCH, Hd, R, np.array([1e-3]))[0, 0] == pytest.approx(2.0 * P[0, 0])  # at least 2
    assert recovery_prior(P, TOUCH, Hd, R, np.array([1e5]))[0, 0] == pytest.approx(MAX_INFLATION * P[0, 0])


def test_smoothed_covariance_never_exceeds_the_forward_one_across_a_recovery():
    """The trolley's fixes 30 m north from t = 150 s: rejected, then a recovery inflates the
    position covariance. The smoother's P- of that epoch must carry the inflation (as process
    noise of the epoch): without it P+ is larger than the recorded P-, and the smoothed std came out
    up to 10% larger than the forward one before the recovery (measured lon_std 1.10x), which a
    smoother can never be."""
    from pathlib import Path

    from gins import profile
    from gins.align import align
    from gins.io import read_log
    from gins.nav.filters import Options, run_filter
    from gins.units import NS

    root = Path(__file__).resolve().parents[2]
    lg = align(read_log(root / "sample_logs" / "trolley-line.mcap")).log
    g = lg["gps"].copy()
    g.loc[g["t"] > g["t"].iloc[0] + 150 * NS, "lat"] += 30.0 / 111e3
    lg.streams["gps"] = g
    r = run_filter(lg, profile.load(root / "calibration" / "sim-truth.toml"), "ekf-rk4",
                   Options(smooth=True, gps="aid"))
    assert r.counts["gps"]["recoveries"] >= 1
    for c in ("lat_std", "lon_std", "alt_std", "v_e_std", "v_n_std", "heading_std", "pitch_std", "roll_std"):
        ratio = (r.nav[c] / r.forward[c]).to_numpy()
        assert np.nanmax(ratio) <= 1.0 + 1e-9, (c, np.nanmax(ratio))


def test_one_rule_for_an_unusable_innovation_covariance():
    """The update and the recovery's NIS search refuse the same S: not finite, not positive definite
    (numpy: the smallest eigenvalue of the correlation matrix not positive), or nearly singular
    (its determinant below 1e-12)."""
    from gins.nav.gating import _inflated_nis, update, usable_innovation_covariance

    rng = np.random.default_rng(3)
    n_indef_pos_det = 0
    for k in range(2000):
        d = int(rng.integers(1, 4))
        if k % 2:   # random eigenvalues of either sign in a random basis
            Q = np.linalg.qr(rng.normal(size=(d, d)))[0]
            S = Q @ np.diag(rng.choice([-1.0, 1.0], d, p=[0.3, 0.7]) * 10 ** rng.uniform(-3, 3, d)) @ Q.T
        else:
            A = rng.normal(size=(d, d))
            S = A @ A.T * 10 ** rng.uniform(-6, 6) + np.diag(rng.normal(scale=0.3, size=d))
        dS = np.diag(S)
        if not np.all(dS > 0):
            assert not usable_innovation_covariance(S), S
            continue
        ev = np.linalg.eigvalsh(S / np.sqrt(np.outer(dS, dS)))
        ok = ev.min() > 0 and np.prod(ev) >= 1e-12
        n_indef_pos_det += ev.min() <= 0 and np.prod(ev) > 0
        assert usable_innovation_covariance(S) == ok, S
    assert n_indef_pos_det > 0     # the case a determinant rule alone lets through was drawn
    # two negative eigenvalues, a positive diagonal and determinant (review of issue 13: accepted
    # with NIS -2.0 before)
    S3 = np.full((3, 3), 11 / 3) - np.eye(3)       # 11 u u^T - I, u = (1, 1, 1)/sqrt(3): eigenvalues 10, -1, -1
    assert np.all(np.diag(S3) > 0) and np.linalg.det(S3) > 0
    assert not usable_innovation_covariance(S3)
    _, _, nis3, acc3 = update(np.zeros((3, 3)), np.zeros(3), np.full(3, 0.1), np.eye(3), 3, S3, 100.0)
    assert not acc3 and np.isinf(nis3)
    # an indefinite 2x2 (negative determinant): the update used to take |det| and accept it
    S = np.array([[1.0, 2.0], [2.0, 1.0]])
    P = np.zeros((2, 2))
    _, _, nis, accepted = update(P, np.zeros(2), np.array([0.1, 0.1]), np.eye(2), 2, S, 100.0)
    assert not accepted and np.isinf(nis)
    assert np.isinf(_inflated_nis(P, np.ones(2, dtype=np.bool_), np.eye(2), S, np.array([0.1, 0.1]), 2.0))


def test_inflation_falls_back_to_scaling_when_the_projection_is_singular():
    """Two rows of H that see the same state make h P h^T singular: the projection cannot be formed,
    and the touched states with a non-zero column of H have their rows and columns scaled by the
    root of the factor instead (numpy: D P D)."""
    from gins.nav.gating import inflate

    P = np.array([[2.0, 0.3, 0.1], [0.3, 1.0, 0.2], [0.1, 0.2, 3.0]])
    H = np.array([[1.0, 0.0, 0.0], [1.0, 0.0, 0.0]])
    touch = np.array([True, True, False])
    D = np.diag([np.sqrt(5.0), 1.0, 1.0])
    assert np.allclose(inflate(P, touch, H, 5.0), D @ P @ D, rtol=1e-14, atol=0)
