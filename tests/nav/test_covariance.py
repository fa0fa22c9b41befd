"""Covariance prediction: the re-linearized RK4 step against a fine integration, and the IMU
interpolation ("curvature") noise on uneven stamps and across a gap."""

from __future__ import annotations

import json

import numpy as np
import pytest
from scipy.linalg import expm

from gins import frames
from gins.align import align
from gins.nav import engine
from gins.nav.filters import Options, run_filter
from gins.nav.state import ins_layout
from gins.sim import simulate
from gins.sim.defaults import SIM_TRUTH
from gins.units import NS


def _fine(P, F0, F1, Q0, Q1, dt, m=2000):
    """dP/dt = F P + P F^T + Q and dPhi/dt = F Phi with F, Q linear in t over [0, dt], in m
    small steps (RK4 for P, the midpoint's matrix exponential for Phi)."""
    Phi = np.eye(len(P))
    h = dt / m

    def lin(A0, A1, s):
        return A0 + s * (A1 - A0)

    def r(P_, F, Q):
        return F @ P_ + P_ @ F.T + Q

    for i in range(m):
        s0, sm, s1 = i / m, (i + 0.5) / m, (i + 1) / m
        Fa, Fb, Fc = lin(F0, F1, s0), lin(F0, F1, sm), lin(F0, F1, s1)
        Qa, Qb, Qc = lin(Q0, Q1, s0), lin(Q0, Q1, sm), lin(Q0, Q1, s1)
        k1 = r(P, Fa, Qa)
        k2 = r(P + h / 2 * k1, Fb, Qb)
        k3 = r(P + h / 2 * k2, Fb, Qb)
        k4 = r(P + h * k3, Fc, Qc)
        P = P + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
        Phi = expm(Fb * h) @ Phi
    return P, Phi


def test_relinearized_step_follows_a_changing_F():
    """F and Q changing linearly over the step: the step re-linearized at its ends is third-order
    accurate (errors /8 per halving of dt), the frozen one (F0, Q0 throughout) first-order."""
    rng = np.random.default_rng(1)
    n = 6
    F0 = rng.normal(size=(n, n)) * 0.3
    F1 = F0 + rng.normal(size=(n, n)) * 0.3
    A, B = rng.normal(size=(n, n)), rng.normal(size=(n, n))
    Q0 = A @ A.T * 0.1
    Q1 = Q0 + B @ B.T * 0.05
    P0 = np.eye(n)
    errs = []
    for dt in (0.5, 0.25, 0.125):
        Pr, Phr = _fine(P0, F0, F1, Q0, Q1, dt)
        P, _, Phi = engine.predict(P0.copy(), np.zeros(n), F0, F1, Q0, Q1, dt, engine.MODE_EKF_RK4, True)
        Pf, _, Phf = engine.predict(P0.copy(), np.zeros(n), F0, F0, Q0, Q0, dt, engine.MODE_EKF_RK4, True)
        errs.append((np.abs(P - Pr).max(), np.abs(Phi - Phr).max(), np.abs(Pf - Pr).max()))
        print(f"dt {dt}: P {errs[-1][0]:.2e}, Phi {errs[-1][1]:.2e}, frozen P {errs[-1][2]:.2e}")
    e = np.array(errs)
    # measured: P 7.0e-4, 7.1e-5, 8.1e-6; Phi 5.1e-4, 5.2e-5, 5.9e-6; frozen 0.27, 0.14, 0.069
    assert (e[:-1, 0] / e[1:, 0] > 7).all() and (e[:-1, 1] / e[1:, 1] > 7).all()
    assert e[-1, 0] < 2e-5 and e[-1, 1] < 1.2e-5
    assert (e[:, 2] > 100 * e[:, 0]).all()
    # a constant F: the old closed form I + F dt + ... + (F dt)^4 / 24
    dt = 0.3
    _, _, Phi = engine.predict(P0.copy(), np.zeros(n), F0, F0, Q0, Q0, dt, engine.MODE_EKF_RK4, True)
    Fd = F0 * dt
    series = np.eye(n) + Fd + Fd @ Fd / 2 + Fd @ Fd @ Fd / 6 + Fd @ Fd @ Fd @ Fd / 24
    assert np.allclose(Phi, series, rtol=0, atol=1e-14)


LAY = ins_layout(15)


def _added(t, gyro, accel, k=1, C=None, blocks=False):
    """The traces of the ATT and VEL variances added (or, ``blocks``, the 3x3 blocks), for the
    body-to-navigation rotation C (default: the identity)."""
    P = np.zeros((LAY.n_err, LAY.n_err))
    C = np.eye(3) if C is None else np.ascontiguousarray(C, dtype=float)
    engine.interpolation_noise(P, LAY.err, gyro, accel, np.asarray(t, dtype=float), k, C)
    att, vel = P[LAY.e("ATT"), LAY.e("ATT")], P[LAY.e("VEL"), LAY.e("VEL")]
    return (att, vel) if blocks else (att.trace(), vel.trace())


def test_curvature_noise_on_even_stamps_is_the_second_difference():
    """Even stamps: |second difference|^2 (dt/12)^2 / 3 per axis, as it was."""
    rng = np.random.default_rng(4)
    g, a = rng.normal(size=(3, 3)), rng.normal(size=(3, 3))
    dt = 0.8
    att, vel = _added([0.0, dt, 2 * dt], g, a)
    d2g, d2a = g[2] - 2 * g[1] + g[0], a[2] - 2 * a[1] + a[0]
    assert att == pytest.approx(d2g @ d2g * (dt / 12) ** 2, rel=1e-12)
    assert vel == pytest.approx(d2a @ d2a * (dt / 12) ** 2, rel=1e-12)


def test_curvature_noise_of_a_straight_line_on_uneven_stamps_is_zero():
    """A rate changing linearly in time has no curvature, whatever the spacing of its samples
    (the second difference of samples at t = 0, 1, 2.2 s is not zero: it is 0.2 slopes)."""
    t = np.array([0.0, 1.0, 2.2])
    slope = np.array([0.01, -0.02, 0.03])
    g = np.outer(t, slope)
    a = 9.8 + np.outer(t, 10 * slope)
    att, vel = _added(t, g, a)
    assert att < 1e-30 and vel < 1e-28
    # a parabola: the divided difference is exact, the miss of the interval's integral f'' h^3/12
    c = np.array([0.003, 0.0, -0.004])
    g2 = np.outer(t**2, c)
    att, _ = _added(t, g2, a)
    h2 = t[2] - t[1]
    assert att == pytest.approx((2 * c) @ (2 * c) * (h2**3 / 12) ** 2, rel=1e-10)


def test_curvature_noise_stays_on_its_own_body_axis():
    """Each body axis's miss goes on that axis, turned to the navigation frame (C diag C^T): a
    turn's yaw-rate curvature adds heading variance only, not roll and pitch. Spread over the three
    axes as before (issue 13), a 1 Hz turn's yaw curvature went on the level axes too, against a
    tilt that measures them closely: the accelerometer's x bias, told from the pitch only by the
    turns, lost its observability (1200 s trolley rectangle, IMU without noise, tilt allowance
    6e-4 m/s^2: second-half error +1.47e-3 m/s^2 at a std of 2.36e-3; kept apart +0.27e-3 at
    1.20e-3)."""
    t = [0.0, 1.0, 2.0]
    g = np.zeros((3, 3))
    g[:, 2] = [0.0, 0.05, 0.20]          # yaw rate gathering: curvature on body z only
    a = np.tile([0.0, 0.0, 9.8], (3, 1))
    a[:, 0] = [0.0, 0.1, 0.1]            # along-track acceleration stopping: curvature on body x only
    att, vel = _added(t, g, a, blocks=True)
    w = (1.0 / 12) ** 2
    assert np.allclose(att, np.diag([0.0, 0.0, 0.1**2 * w]), rtol=0, atol=1e-18)
    assert np.allclose(vel, np.diag([0.1**2 * w, 0.0, 0.0]), rtol=0, atol=1e-18)
    # a vehicle headed east and pitched 30 deg: the body axes' misses turned into ENU
    C = frames.euler_to_dcm(np.radians(90.0), np.radians(30.0), 0.0)
    att_r, vel_r = _added(t, g, a, C=C, blocks=True)
    assert np.allclose(att_r, C @ att @ C.T, rtol=0, atol=1e-18)
    assert np.allclose(vel_r, C @ vel @ C.T, rtol=0, atol=1e-18)
    assert np.trace(att_r) == pytest.approx(np.trace(att), rel=1e-12)


def test_no_curvature_noise_across_a_gap():
    """An interval 100 times its neighbour's (a gap), or the interval after one: nothing added."""
    rng = np.random.default_rng(5)
    g, a = rng.normal(size=(3, 3)), rng.normal(size=(3, 3))
    assert _added([0.0, 0.01, 1.01], g, a) == (0.0, 0.0)
    assert _added([0.0, 1.0, 1.01], g, a) == (0.0, 0.0)


def _drop(lg, lo_s: float, hi_s: float):
    """The log without any sample stamped in (lo, hi] [s from the IMU's first] (not the truth)."""
    t0 = int(lg["imu"]["t"].iloc[0])
    out = {}
    for name, df in lg.streams.items():
        if name == "truth":
            out[name] = df
            continue
        s = (df["t"].to_numpy() - t0) / NS
        out[name] = df[~((s > lo_s) & (s <= hi_s))].reset_index(drop=True)
    lg2 = type(lg)(streams=out, meta=dict(lg.meta), stream_meta={k: dict(v) for k, v in lg.stream_meta.items()},
                   source=lg.source)
    return lg2, t0


def test_a_dropped_second_of_imu_adds_no_curvature_noise():
    """A 10 Hz rectangle with one second of every stream dropped as a turn gathers rate (about
    3 to 7 deg/s over the second): across the gap the attitude variance grows as it does without
    the curvature term (Q dt and the bias terms); the uniform second difference would have taken
    the rate's change across the gap for a curvature (a straight line on uneven stamps).
    What the straight line misses inside a gap is not modelled (three samples cannot tell it
    from the neighbours' noise); the run warns of the gap."""
    lg = simulate("trolley-rect", duration=200.0, seed=5, imu_rate=10.0)
    al = align(lg, offsets=json.loads(lg.meta["sim.true_offsets_s"])).log
    gap = (111.0, 112.0)   # the first right turn, 109-121 s (a smooth step of the heading)
    al2, t0 = _drop(al, *gap)
    runs = {c: run_filter(al2, SIM_TRUTH, "ekf-rk4", Options(keep_cov=True, curvature_noise=c)) for c in (True, False)}
    t = (runs[True].nav["t"].to_numpy() - t0) / NS
    i = int(np.searchsorted(t, gap[1], side="right"))   # the first sample after the gap
    assert t[i] - t[i - 1] > 0.9

    def growth(res):
        tr = np.trace(res.covariances[:, 6:9, 6:9], axis1=1, axis2=2)
        return tr[i] - tr[i - 1]

    on, off = growth(runs[True]), growth(runs[False])
    imu = al2["imu"]
    g = imu[["gyro_x", "gyro_y", "gyro_z"]].to_numpy()
    # what the uniform second difference gave this interval: |g[k+1] - 2 g[k] + g[k-1]|^2 (dt/12)^2
    d2g = g[i] - 2 * g[i - 1] + g[i - 2]
    uniform = d2g @ d2g * ((t[i] - t[i - 1]) / 12) ** 2
    print(f"attitude variance growth across the gap: {on:.3e} (without the term {off:.3e}); "
          f"the uniform formula would add {uniform:.3e} rad^2")
    assert off > 0 and uniform > 10 * off   # the test can tell
    assert abs(on - off) < 2e-3 * off   # measured 9e-4 of it (the two runs differ elsewhere)
