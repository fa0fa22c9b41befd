"""Ellipsoid fits of magnetometer data: algebraic start, robust refinement.

Model: m_meas = A m_true + b + noise, calibrated h = W (m - b) with W = A^-1
symmetric positive definite, so that |h| equals the local field norm F.
"""

from __future__ import annotations

import numpy as np
from scipy.linalg import eig
from scipy.optimize import least_squares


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


def refine(m: np.ndarray, F: float, b0: np.ndarray, W0: np.ndarray, model: str,
           g: np.ndarray | None = None, f_scale: float | None = None, W_prior: np.ndarray | None = None,
           dip_weight: float = 1.0):
    """Robust nonlinear least squares on F - |W (m - b)| (and the dip angle when g is given).

    Parameters
    ----------
    m : (n, 3) measurements; F : field norm (in the unit h should have)
    b0, W0 : start; model : "symmetric" | "diagonal" | "hard-iron" (W = s * W_prior, s fitted)
    g : (n, 3) unit vectors of the specific force (up) in the sensor frame, or None
    f_scale : Huber scale of the (dimensionless) residuals

    Returns (b, W, sin_dip or None, least_squares result)
    """
    n_w = {"symmetric": 6, "diagonal": 3, "hard-iron": 1}[model]
    p0 = np.concatenate([b0, params_from_w(W0, model)])
    use_dip = g is not None
    if use_dip:
        h0 = (m - b0) @ W0.T
        s0 = float(np.median(np.einsum("ij,ij->i", h0, g) / np.linalg.norm(h0, axis=1)))
        p0 = np.concatenate([p0, [s0]])
    bscale = max(F, 1e-300)

    def unpack(p):
        b = p[:3] * bscale
        W = w_from_params(p[3 : 3 + n_w], model, W_prior)
        return b, W

    def res(p):
        b, W = unpack(p)
        h = (m - b) @ W.T
        nh = np.linalg.norm(h, axis=1)
        r = nh / F - 1.0
        if not use_dip:
            return r
        r_dip = (np.einsum("ij,ij->i", h, g) / nh - p[-1]) * dip_weight
        return np.concatenate([r, r_dip])

    p0[:3] = p0[:3] / bscale
    sol = least_squares(res, p0, loss="huber" if f_scale else "linear", f_scale=f_scale or 1.0,
                        method="trf", x_scale="jac", max_nfev=200)
    b, W = unpack(sol.x)
    return b, W, (float(sol.x[-1]) if use_dip else None), sol
