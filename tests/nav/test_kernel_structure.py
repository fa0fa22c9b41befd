"""The filter kernel's structure-exploiting steps (issue 14) against the plain dense formulas they
replace, written here in numpy: the mechanization's scalar derivative, the covariance RK4 on F's
sparsity, the rank-d Joseph update and the closed-form small inverse."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from gins import earth, frames
from gins.nav import engine, gating
from gins.nav import mechanization as mech
from gins.nav.process import ins
from gins.nav.state import ins_layout


def _dense_derivative(x, gyro, accel):
    """The strapdown ODE of ``mechanization``'s docstring with numpy's dense products."""
    q, v, lat, h = x[0:4], x[4:7], x[7], x[9]
    C = frames.quat_to_dcm(q)
    rn, re = earth.radii(lat)
    wie = np.array([0.0, earth.OMEGA_IE * np.cos(lat), earth.OMEGA_IE * np.sin(lat)])
    wen = np.array([-v[1] / (rn + h), v[0] / (re + h), v[0] * np.tan(lat) / (re + h)])
    w_nb = gyro - x[13:16] - C.T @ (wie + wen)
    dv = C @ (accel - x[10:13]) + np.array([0, 0, -earth.gravity(lat, h)]) - np.cross(2 * wie + wen, v)
    out = np.zeros(16)
    out[4:7] = dv
    out[7:10] = v[1] / (rn + h), v[0] / ((re + h) * np.cos(lat)), v[2]
    return out, C @ _skew(w_nb)   # and dC/dt = C [w_nb x]


def _skew(w):
    return np.array([[0, -w[2], w[1]], [w[2], 0, -w[0]], [-w[1], w[0], 0]])


def _state(rng):
    x = np.zeros(16)
    x[0:4] = frames.euler_to_quat(rng.uniform(0, 2 * np.pi), rng.uniform(-1.2, 1.2), rng.uniform(-3, 3))
    x[4:7] = rng.normal(size=3) * 2
    x[7:10] = rng.uniform(-1.3, 1.3), rng.uniform(-3, 3), rng.uniform(-500, 500)
    x[10:16] = rng.normal(size=6) * 1e-2
    return x


def test_scalar_derivative_is_the_dense_one():
    rng = np.random.default_rng(3)
    for _ in range(50):
        x, g, a = _state(rng), rng.normal(size=3), rng.normal(size=3) * 5
        ref, dC = _dense_derivative(x, g, a)
        got = mech.derivative(x, g, a)
        # measured: 2.6e-16 of the largest term
        assert np.abs(got[4:] - ref[4:]).max() <= 6e-16 * max(1.0, np.abs(ref).max())
        # the quaternion's rate through the DCM it gives, by central differences (exact for the
        # quadratic DCM but for round-off / e; measured 3.4e-10)
        e = 1e-6
        dC_q = (frames.quat_to_dcm(x[0:4] + e * got[0:4]) - frames.quat_to_dcm(x[0:4] - e * got[0:4])) / (2 * e)
        assert np.abs(dC_q - dC).max() <= 7e-10 * max(1.0, np.abs(dC).max())
        assert abs(x[0:4] @ got[0:4]) <= 4e-16 * np.abs(got[0:4]).max()   # keeps |q| = 1 (measured 1.7e-16)


def _dense_predict(P, F0, F1, Q0, Q1, dt):
    """The re-linearized RK4 of dP/dt = F P + P F^T + Q and of Phi, densely (the kernel before issue 14)."""
    Fm, Qm = (F0 + F1) / 2, (Q0 + Q1) / 2

    def r(P_, F, Q):
        return F @ P_ + P_ @ F.T + Q

    k1 = r(P, F0, Q0)
    k2 = r(P + dt / 2 * k1, Fm, Qm)
    k3 = r(P + dt / 2 * k2, Fm, Qm)
    k4 = r(P + dt * k3, F1, Q1)
    Pn = P + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    eye = np.eye(len(P))
    c2 = Fm @ (eye + dt / 2 * F0)
    c3 = Fm @ (eye + dt / 2 * c2)
    c4 = F1 @ (eye + dt * c3)
    return (Pn + Pn.T) / 2, eye + dt / 6 * (F0 + 2 * c2 + 2 * c3 + c4)


@pytest.mark.parametrize("states", [15, 21])
def test_sparse_covariance_step_is_the_dense_one(states):
    """The INS's own F (block-sparse) at two states along a step, and its noise."""
    rng = np.random.default_rng(states)
    lay = ins_layout(states)
    n = lay.n_err
    T = np.full(3, 3600.0) if states == 21 else np.full(3, np.inf)
    x0 = np.zeros(lay.n_nom)
    x0[:16] = _state(rng)
    x1 = x0.copy()
    x1[4:7] += rng.normal(size=3) * 0.1
    f0, f1 = rng.normal(size=3) + [0, 0, 9.8], rng.normal(size=3) + [0, 0, 9.8]
    F0, F1 = (ins.system(x, lay.nom, lay.err, f, T, T, n) for x, f in ((x0, f0), (x1, f1)))
    q = rng.uniform(1e-8, 1e-4, n)
    Q0, Q1 = (ins.noise(x, lay.nom, lay.err, q, n) for x in (x0, x1))
    A = rng.normal(size=(n, n))
    P = A @ A.T + np.eye(n)
    P = (P + P.T) / 2
    assert (F0 == 0).mean() > 0.5   # the structure exploited
    dx = rng.normal(size=n)
    for dt in (0.01, 0.1, 1.0):
        P_ref, Phi_ref = _dense_predict(P, F0, F1, Q0, Q1, dt)
        P_got, dx_got, Phi_got = engine.predict(P, dx, F0, F1, Q0, Q1, dt, engine.MODE_EKF_RK4, True)
        # measured (relative to the largest element): P 2.6e-16, Phi 1.5e-16, dx 1.4e-15
        assert np.abs(P_got - P_ref).max() <= 6e-16 * np.abs(P_ref).max()
        assert np.abs(Phi_got - Phi_ref).max() <= 3e-16 * np.abs(Phi_ref).max()
        assert np.abs(dx_got - Phi_ref @ dx).max() <= 3e-15 * np.abs(dx).max()
        assert np.array_equal(P_got, P_got.T)
        # the first-order step: Phi = I + F0 dt, P = Phi P Phi^T + Q0 dt
        Phi1 = np.eye(n) + F0 * dt
        P1 = Phi1 @ P @ Phi1.T + Q0 * dt
        P_e, dx_e, Phi_e = engine.predict(P, dx, F0, F1, Q0, Q1, dt, engine.MODE_EKF, False)
        # measured: 3.1e-16, 4.7e-16
        assert np.abs(P_e - (P1 + P1.T) / 2).max() <= 7e-16 * np.abs(P1).max()
        assert np.abs(dx_e - Phi1 @ dx).max() <= 1e-15 * np.abs(dx).max()
        assert np.array_equal(Phi_e, Phi1)


@pytest.mark.parametrize("dim", [1, 2, 3])
def test_rank_d_joseph_update_is_the_dense_one(dim):
    rng = np.random.default_rng(dim)
    n = 17
    for _ in range(20):
        A = rng.normal(size=(n, n))
        P = A @ A.T / n + np.diag(rng.uniform(0.1, 1, n))
        P = (P + P.T) / 2
        H = np.zeros((3, n))
        H[:dim, rng.choice(n, 6, replace=False)] = rng.normal(size=(dim, 6))
        B = rng.normal(size=(dim, dim))
        R = B @ B.T + np.eye(dim) * 0.1
        y, dx = rng.normal(size=3) * 0.1, rng.normal(size=n) * 0.1
        Hd = H[:dim]
        S = Hd @ P @ Hd.T + R
        K = P @ Hd.T @ np.linalg.inv(S)
        IKH = np.eye(n) - K @ Hd
        P_ref = IKH @ P @ IKH.T + K @ R @ K.T
        P_ref = (P_ref + P_ref.T) / 2
        nis_ref = y[:dim] @ np.linalg.solve(S, y[:dim])
        P_got, dx_got, nis, ok = gating.update(P, dx, y, H, dim, np.ascontiguousarray(R), np.inf)
        assert ok
        # measured: P 5.1e-16 of the largest element, dx 5.6e-17, NIS 3.5e-18 relative
        assert np.abs(P_got - P_ref).max() <= 1e-15 * np.abs(P_ref).max()
        assert np.abs(dx_got - (dx + K @ y[:dim])).max() <= 1.2e-16
        assert abs(nis - nis_ref) <= 1e-17 * max(1.0, nis_ref)
        assert np.array_equal(P_got, P_got.T)


@settings(max_examples=200, deadline=None)
@given(st.integers(1, 3), st.integers(0, 2**32 - 1), st.floats(-3, 3))
def test_small_inverse_and_determinant(d, seed, log_scale):
    """Against LAPACK's, within the round-off the conditioning allows: measured over 20000 random
    matrices of condition < 1e6, at most 10.2 (det) and 1.6 (inverse) x eps x cond."""
    rng = np.random.default_rng(seed)
    A = rng.normal(size=(d, d)) * 10**log_scale
    cond = np.linalg.cond(A)
    if cond > 1e6:
        return
    eps = np.finfo(float).eps
    assert abs(gating.det_small(A) - np.linalg.det(A)) <= 20 * eps * cond * np.abs(A).max() ** d
    inv = np.linalg.inv(A)
    assert np.abs(gating.inv_small(A) - inv).max() <= 3.2 * eps * cond * np.abs(inv).max()
