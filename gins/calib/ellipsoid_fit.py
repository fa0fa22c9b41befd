"""Ellipsoid fits of magnetometer data: algebraic start, robust refinement.

Model: m_meas = A m_true + b + noise, calibrated h = W (m - b) with W = A^-1
symmetric positive definite, so that |h| equals the local field norm F.
"""

from __future__ import annotations

import numpy as np
from scipy.linalg import eig


def li_griffiths(m: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Algebraic ellipsoid-specific fit (Li and Griffiths 2004).

    Returns the centre b and the symmetric matrix M with (m - b)^T M (m - b) = 1
    on the fitted ellipsoid. Raises ValueError when no ellipsoid fits.
    """
    x, y, z = m.T
    D = np.stack([x * x, y * y, z * z, 2 * y * z, 2 * x * z, 2 * x * y, 2 * x, 2 * y, 2 * z, np.ones_like(x)])
    S = D @ D.T
    S11, S12, S22 = S[:6, :6], S[:6, 6:], S[6:, 6:]
    k = 4.0
    C = np.zeros((6, 6))
    C[:3, :3] = (k / 2 - 1)
    np.fill_diagonal(C[:3, :3], -1)
    C[3:, 3:] = np.diag([-k, -k, -k])
    try:
        S22i = np.linalg.inv(S22)
    except np.linalg.LinAlgError:
        raise ValueError("degenerate data (singular scatter matrix)") from None
    T = S11 - S12 @ S22i @ S12.T
    w, v = eig(T, C)
    w = np.real(w)
    v = np.real(v)
    ok = np.isfinite(w) & (w > 0)
    if not ok.any():
        raise ValueError("no ellipsoid fits the data")
    v1 = v[:, np.flatnonzero(ok)[np.argmax(w[ok])]]
    v2 = -S22i @ S12.T @ v1
    a, b_, c, f, g, h = v1
    p, q, r, d = v2
    Q = np.array([[a, h, g], [h, b_, f], [g, f, c]])
    u = np.array([p, q, r])
    center = -np.linalg.solve(Q, u)
    scale = center @ Q @ center - d
    M = Q / scale
    if np.any(np.linalg.eigvalsh(M) <= 0):
        raise ValueError("fitted quadric is not an ellipsoid")
    return center, M


def sym_sqrt(M: np.ndarray) -> np.ndarray:
    w, v = np.linalg.eigh(M)
    return (v * np.sqrt(np.maximum(w, 0))) @ v.T


def w_from_params(p: np.ndarray, model: str, W_prior: np.ndarray | None = None) -> np.ndarray:
    if model == "symmetric":
        a, b, c, d, e, f = p
        return np.array([[a, d, e], [d, b, f], [e, f, c]])
    if model == "diagonal":
        return np.diag(p[:3])
    return np.asarray(W_prior, dtype=float) * p[0]


def params_from_w(W: np.ndarray, model: str) -> np.ndarray:
    if model == "symmetric":
        return np.array([W[0, 0], W[1, 1], W[2, 2], W[0, 1], W[0, 2], W[1, 2]])
    if model == "diagonal":
        return np.diag(W).copy()
    return np.array([1.0])


def residuals(m: np.ndarray, F: float, b: np.ndarray, W: np.ndarray, g: np.ndarray | None = None,
              sin_dip: float | None = None) -> tuple[np.ndarray, np.ndarray | None]:
    """Raw residuals: the norm |W (m - b)| / F - 1 of every sample and, where the gravity
    direction g (unit, up, sensor frame; NaN rows: unknown) is finite, the dip residual
    h.g / |h| - sin_dip. Returns (norm residuals (n,), dip residuals (k,) or None)."""
    h = (m - b) @ W.T
    nh = np.linalg.norm(h, axis=1)
    r = nh / F - 1.0
    if g is None:
        return r, None
    ok = np.isfinite(g).all(axis=1)
    return r, np.einsum("ij,ij->i", h[ok], g[ok]) / nh[ok] - sin_dip


def refine(m: np.ndarray, F: float, b0: np.ndarray, W0: np.ndarray, model: str,
           g: np.ndarray | None = None, f_scale: float | None = None, W_prior: np.ndarray | None = None,
           dip_scale: float | None = None):
    """Robust nonlinear least squares on F - |W (m - b)| (and the dip angle when g is given).

    Parameters
    ----------
    m : (n, 3) measurements; F : field norm (in the unit h should have)
    b0, W0 : start; model : "symmetric" | "diagonal" | "hard-iron" (W = s * W_prior, s fitted)
    g : (n, 3) unit vectors of the specific force (up) in the sensor frame, NaN rows where
        gravity is unknown (no dip residual there), or None
    f_scale : Huber scale of the norm residuals (dimensionless); None: plain least squares
    dip_scale : Huber scale of the dip residuals (sine of the angle; default ``f_scale``).
        Each block is divided by its own scale, so the two are also weighted by their noise.

    Returns (b, W, sin_dip or None, least_squares result); the result's ``fun`` are the
    scaled residuals.
    """
    n_w = {"symmetric": 6, "diagonal": 3, "hard-iron": 1}[model]
    p0 = np.concatenate([b0, params_from_w(W0, model)])
    use_dip = g is not None and bool(np.isfinite(g).all(axis=1).any())
    if use_dip:
        okg = np.isfinite(g).all(axis=1)
        h0 = (m[okg] - b0) @ W0.T
        s0 = float(np.median(np.einsum("ij,ij->i", h0, g[okg]) / np.linalg.norm(h0, axis=1)))
        p0 = np.concatenate([p0, [s0]])
    bscale = max(F, 1e-300)
    s_norm = f_scale or 1.0
    s_dip = (dip_scale or f_scale or 1.0)

    def unpack(p):
        b = p[:3] * bscale
        W = w_from_params(p[3 : 3 + n_w], model, W_prior)
        return b, W

    def res(p):
        b, W = unpack(p)
        r, r_dip = residuals(m, F, b, W, g if use_dip else None, p[-1] if use_dip else None)
        if not use_dip:
            return r / s_norm
        return np.concatenate([r / s_norm, r_dip / s_dip])

    from scipy.optimize import least_squares  # here: 0.6 s of every gins process's start-up otherwise

    p0[:3] = p0[:3] / bscale
    sol = least_squares(res, p0, loss="huber" if f_scale else "linear", f_scale=1.0,
                        method="trf", x_scale="jac", max_nfev=200)
    b, W = unpack(sol.x)
    return b, W, (float(sol.x[-1]) if use_dip else None), sol


def parameter_covariance(m: np.ndarray, F: float, b: np.ndarray, W: np.ndarray, model: str,
                         g: np.ndarray | None, sin_dip: float | None, W_prior: np.ndarray | None,
                         sig_norm: float, sig_dip: float | None, huber: float | None = 1.0) -> np.ndarray:
    """Covariance of (b [T or counts], W parameters, sin_dip) at a final fit.

    The plain (not Huber-modified) Jacobian J of the raw residuals at (b, W) by central
    differences, each block divided by its own noise sigma so that Jacobian and residual
    sigma agree. With the Huber threshold ``huber`` (in sigmas; None: least squares) the
    M-estimator's sandwich (Huber 1981): cov = A^-1 B A^-1, A = J^T diag(psi') J,
    B = J^T diag(psi^2) J, psi(u) = clip(u, -c, c); for least squares (J^T J)^-1.
    """
    use_dip = g is not None and sin_dip is not None
    p = np.concatenate([b, params_from_w(W, model) if model != "hard-iron" else [1.0]])
    if use_dip:
        p = np.concatenate([p, [sin_dip]])
    n_w = {"symmetric": 6, "diagonal": 3, "hard-iron": 1}[model]
    Wp = W if model == "hard-iron" else W_prior

    def res(q):
        Wq = w_from_params(q[3 : 3 + n_w], model, Wp)
        r, rd = residuals(m, F, q[:3], Wq, g if use_dip else None, q[-1] if use_dip else None)
        return r / sig_norm if not use_dip else np.concatenate([r / sig_norm, rd / sig_dip])

    step = np.where(np.arange(len(p)) < 3, F * 1e-6, np.maximum(np.abs(p), 1e-3) * 1e-6)
    J = np.empty((len(res(p)), len(p)))
    for k in range(len(p)):
        dp = np.zeros(len(p))
        dp[k] = step[k]
        J[:, k] = (res(p + dp) - res(p - dp)) / (2 * step[k])
    if huber is None:
        return np.linalg.pinv(J.T @ J)
    u = res(p)
    u = u - np.median(u)
    inner = (np.abs(u) < huber).astype(float)
    Ai = np.linalg.pinv(J.T @ (inner[:, None] * J))
    B = J.T @ (np.clip(u, -huber, huber)[:, None] ** 2 * J)
    return Ai @ B @ Ai
