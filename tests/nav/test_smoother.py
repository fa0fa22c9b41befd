"""The RTS smoother against a batch least-squares solution of a linear-Gaussian toy.

The toy is a constant-velocity model (position, velocity) with white acceleration noise and
position measurements at irregular epochs. The batch solution minimizes the prior, dynamics and
measurement residuals over all states at once (the normal equations, solved directly): an
independent computation of the smoothed states and covariances.
"""

from __future__ import annotations

import numpy as np
import pytest

from gins.nav.smoother import rts_backward

Q_PSD = 0.02
R_VAR = 0.5


def _toy(seed: int, n: int = 25):
    rng = np.random.default_rng(seed)
    t = np.concatenate([[0.0], np.cumsum(rng.uniform(0.3, 2.0, n))])
    x0, P0 = np.array([1.0, -0.3]), np.diag([4.0, 1.0])
    Phis, Qs = [np.eye(2)], [np.zeros((2, 2))]
    for dt in np.diff(t):
        Phis.append(np.array([[1.0, dt], [0.0, 1.0]]))
        Qs.append(Q_PSD * np.array([[dt**3 / 3, dt**2 / 2], [dt**2 / 2, dt]]))
    x = rng.multivariate_normal(x0, P0)
    z = [np.nan]
    for k in range(1, n + 1):
        x = Phis[k] @ x + rng.multivariate_normal([0, 0], Qs[k])
        z.append(x[0] + rng.normal(0, np.sqrt(R_VAR)) if k % 3 else np.nan)  # some epochs unobserved
    return x0, P0, Phis, Qs, np.array(z)


def _forward(x0, P0, Phis, Qs, z, closed: bool):
    """A plain Kalman filter recording what the engine records (epoch 0: the prior)."""
    n = len(z)
    H = np.array([[1.0, 0.0]])
    Pm, Pp, Ph = np.zeros((n, 2, 2)), np.zeros((n, 2, 2)), np.zeros((n, 2, 2))
    dxm, dxp, jump, nominal = np.zeros((n, 2)), np.zeros((n, 2)), np.zeros((n, 2)), np.zeros((n, 2))
    # open loop: the nominal is the prior mean propagated, the estimate an "error" about it
    xn, d, P = x0.copy(), np.zeros(2), P0.copy()
    Pm[0] = Pp[0] = P0
    Ph[0] = np.eye(2)
    nominal[0] = xn
    for k in range(1, n):
        xn, d, P = Phis[k] @ xn, Phis[k] @ d, Phis[k] @ P @ Phis[k].T + Qs[k]
        Pm[k], Ph[k], dxm[k] = P, Phis[k], d
        if np.isfinite(z[k]):
            y = H @ (xn - d) - z[k]          # predicted - measured, for the estimate xn - d
            S = H @ P @ H.T + R_VAR
            K = P @ H.T / S
            d = d + K @ y                   # estimate' = estimate - K y = xn - d'
            P = (np.eye(2) - K @ H) @ P
        if closed:  # feed the estimate back into the nominal: x+ = x- (-) d
            jump[k], xn, d = d, xn - d, np.zeros(2)
            dxm[k] = 0.0
        Pp[k], dxp[k], nominal[k] = P, d, xn
    return Pm, Pp, Ph, dxm, dxp, jump, nominal


def _batch(x0, P0, Phis, Qs, z):
    """argmin over all states of the prior, process and measurement residuals (normal equations)."""
    n = len(z)
    rows, rhs = [], []

    def add(A, b, cov):
        L = np.linalg.cholesky(np.linalg.inv(np.atleast_2d(cov)))
        rows.append(L.T @ A)
        rhs.append(L.T @ np.atleast_1d(b))

    A = np.zeros((2, 2 * n))
    A[:, 0:2] = np.eye(2)
    add(A, x0, P0)
    for k in range(1, n):
        A = np.zeros((2, 2 * n))
        A[:, 2 * k:2 * k + 2] = np.eye(2)
        A[:, 2 * k - 2:2 * k] = -Phis[k]
        add(A, np.zeros(2), Qs[k])
        if np.isfinite(z[k]):
            A = np.zeros((1, 2 * n))
            A[0, 2 * k] = 1.0
            add(A, z[k], R_VAR)
    A, b = np.vstack(rows), np.concatenate(rhs)
    info = A.T @ A
    x = np.linalg.solve(info, A.T @ b)
    cov = np.linalg.inv(info)
    return x.reshape(n, 2), np.stack([cov[2 * k:2 * k + 2, 2 * k:2 * k + 2] for k in range(n)])


@pytest.mark.parametrize("closed", [False, True])
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_rts_equals_batch_least_squares(seed, closed):
    x0, P0, Phis, Qs, z = _toy(seed)
    Pm, Pp, Ph, dxm, dxp, jump, nominal = _forward(x0, P0, Phis, Qs, z, closed)
    group = np.full(len(z), -1, dtype=np.int64)
    s, _, _ = rts_backward(Pm, Pp, Ph, dxm, dxp, jump, group, np.zeros(0, np.int64))
    smoothed = nominal - s      # x_true = x_nominal (-) error
    xb, Pb = _batch(x0, P0, Phis, Qs, z)
    assert np.abs(smoothed - xb).max() < 1e-9
    assert np.abs(Pp - Pb).max() < 1e-9   # Pp is overwritten with the smoothed covariances


def test_group_sum_covariance_equals_batch():
    """The covariance of a group's sum from the backward recursion equals the batch joint covariance's."""
    x0, P0, Phis, Qs, z = _toy(7, 12)
    Pm, Pp, Ph, dxm, dxp, jump, _ = _forward(x0, P0, Phis, Qs, z, closed=True)
    group = np.full(len(z), -1, dtype=np.int64)
    group[3:9] = 0
    _, gsum, gcount = rts_backward(Pm, Pp, Ph, dxm, dxp, jump, group, np.array([1], dtype=np.int64))
    # batch: the joint covariance of all states, then the variance of the sum of velocities 3..8
    n = len(z)
    rows = []
    A = np.zeros((2, 2 * n))
    A[:, :2] = np.eye(2)
    rows.append((A, P0))
    for k in range(1, n):
        A = np.zeros((2, 2 * n))
        A[:, 2 * k:2 * k + 2] = np.eye(2)
        A[:, 2 * k - 2:2 * k] = -Phis[k]
        rows.append((A, Qs[k]))
        if np.isfinite(z[k]):
            A = np.zeros((1, 2 * n))
            A[0, 2 * k] = 1.0
            rows.append((A, np.array([[R_VAR]])))
    info = sum(A.T @ np.linalg.inv(C) @ A for A, C in rows)
    cov = np.linalg.inv(info)
    sel = np.zeros(2 * n)
    sel[[2 * k + 1 for k in range(3, 9)]] = 1.0
    assert gcount[0] == 6
    assert abs(gsum[0, 0, 0] - sel @ cov @ sel) < 1e-9
