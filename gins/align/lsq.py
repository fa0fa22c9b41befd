"""Gauss-Newton steps for the clock-offset fits, with AR(1)-correlated residuals.

The reference sensors' errors are correlated in time (an AHRS's attitude error, a GPS's
position error: first-order Gauss-Markov). Fitting them as white noise gives a correct
estimate but a far too small uncertainty, and wastes information; whitening each residual
component with its own AR(1) coefficient (feasible GLS, Cochrane-Orcutt) fixes both. On
irregular sampling the coefficient is ``rho ** (dt_k / dt_0)``, the exact discretization of a
first-order Gauss-Markov process.

The covariance is the larger of the model one (``s^2 (A^T A)^+``) and a delete-a-block
jackknife (robust to what the AR(1) model misses); degenerate nuisance directions (e.g. a yaw mount
against a yaw level on a vehicle that only turns about the vertical) are handled by the
pseudo-inverse, which leaves the estimable parameters (the lag) exact.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


class Bins:
    """Consecutive samples averaged over bins of ``width`` [s] (at least one sample each).

    The fits compare bin means, not samples: the lag's derivative is then the mean rate over
    the bin, not one gyro sample's noisy rate (whose noise, after the whitening's near
    differencing, would dominate it and make the objective rough at the sample scale).
    """

    def __init__(self, t: np.ndarray, width: float):
        k = np.floor((t - t[0]) / width).astype(np.int64)
        self.starts = np.flatnonzero(np.r_[True, np.diff(k) > 0])
        self.count = np.diff(np.r_[self.starts, len(t)])
        self.width = float(width)
        self.t = self.mean(t)

    def mean(self, x: np.ndarray) -> np.ndarray:
        """Bin means of x (n, ...) along its first axis."""
        c = self.count.reshape(-1, *([1] * (x.ndim - 1)))
        return np.add.reduceat(x, self.starts, axis=0) / c


def ar1(e: np.ndarray, t: np.ndarray, dt0: float, max_rho: float = 0.999) -> np.ndarray:
    """Per-column AR(1) coefficient at the step ``dt0`` [s] of residuals e (n, m) at times t (n,) [s]."""
    dt = np.diff(t)
    regular = np.abs(dt - dt0) < 0.25 * dt0
    if regular.sum() < 10:
        return np.zeros(e.shape[1])
    a, b = e[1:][regular], e[:-1][regular]
    rho = np.einsum("ij,ij->j", a, b) / np.maximum(np.einsum("ij,ij->j", b, b), 1e-300)
    return np.clip(rho, 0.0, max_rho)


def whiten(x: np.ndarray, t: np.ndarray, rho: np.ndarray, dt0: float) -> np.ndarray:
    """x (n, m, ...) whitened along its first axis, column m with ``rho[m]`` at the step ``dt0``."""
    dt = np.diff(t)
    phi = rho[None, :] ** (dt[:, None] / dt0)                         # (n-1, m)
    scale = 1.0 / np.sqrt(np.maximum(1 - phi**2, 1e-6))
    extra = (None,) * (x.ndim - 2)
    out = np.empty_like(x)
    out[0] = x[0]
    out[1:] = (x[1:] - phi[(..., *extra)] * x[:-1]) * scale[(..., *extra)]
    return out


@dataclass
class Step:
    delta: np.ndarray       # parameter step
    cov_model: np.ndarray   # s^2 (A^T A)^+ of the whitened problem
    cov_sandwich: np.ndarray  # delete-a-block jackknife
    sigma: float            # whitened residual RMS
    dof: int

    def std(self, i: int) -> float:
        """Standard deviation of parameter i: the larger of the model and sandwich ones."""
        return float(np.sqrt(max(self.cov_model[i, i], self.cov_sandwich[i, i])))


def gauss_newton_step(e: np.ndarray, J: np.ndarray, t: np.ndarray, rho: np.ndarray, dt0: float,
                      blocks: int = 16, weights: np.ndarray | None = None,
                      prior_std: np.ndarray | None = None, current: np.ndarray | None = None,
                      damping: float = 1e-6) -> Step:
    """One step of ``min |W (e - J delta)|^2`` with W the AR(1) whitening.

    Parameters
    ----------
    e : (n, m) residuals (observation less model)
    J : (n, m, p) derivatives of the model with respect to the p parameters
    t : (n,) times [s]; rho : (m,) AR(1) coefficients at ``dt0`` [s]
    blocks : pieces of the record for the sandwich covariance
    weights : (n, m) optional robustness weights (0 drops a residual)
    prior_std, current : (p,) a zero-mean prior on the parameters (inf: none) and their current
        values; it picks, among near-degenerate combinations (a gyro bias about the vertical against
        a slow rotation of the frame about the vertical), the physically small one
    damping : Marquardt damping of the step (on the column-scaled normal matrix): no step along
        directions the data do not see (a field direction about the only axis a vehicle turns about);
        it leaves the fixed point, where the gradient vanishes, unchanged
    """
    n, m = e.shape
    p = J.shape[2]
    ew, Jw = whiten(e, t, rho, dt0), whiten(J, t, rho, dt0)
    if weights is not None:
        ew = ew * weights
        Jw = Jw * weights[..., None]
    A = Jw.reshape(n * m, p)
    y = ew.reshape(n * m)
    s = np.linalg.norm(A, axis=0)
    s = np.where(s > 0, s, 1.0)
    A = A / s
    N = A.T @ A
    g = A.T @ y
    if prior_std is not None:
        ps = np.asarray(prior_std, dtype=float) * s          # in the scaled parameters
        wp = np.where(np.isfinite(ps), 1 / ps, 0.0)
        N = N + np.diag(wp**2)
        g = g - wp**2 * (np.asarray(current, dtype=float) * s)
    lam, V = np.linalg.eigh(N)
    keep = lam > lam.max() * 1e-11
    Ninv = (V[:, keep] / lam[keep]) @ V[:, keep].T
    x = V @ ((V.T @ g) / (lam + damping * lam.max()))
    r = y - A @ x
    rank = int(keep.sum())
    dof = max(int(np.count_nonzero(A.any(axis=1))) - rank, 1)
    sigma2 = float(r @ r) / dof
    cov_model = sigma2 * Ninv
    # block sums of the scores, blocks equal in time
    edges = np.linspace(t[0], t[-1], blocks + 1)
    starts = np.unique(np.searchsorted(t, edges[:-1], side="left"))
    starts = starts[starts < n]
    sc = (A * r[:, None]).reshape(n, m, p).sum(axis=1)
    S = np.add.reduceat(sc, starts, axis=0)
    # delete-a-block jackknife of the linearized solution: theta_(-j) - theta = (N - N_j)^+ (-g_j); unlike
    # the plain block sandwich it weighs a block by its leverage (a few turns carry most of the lag
    # information, and the plain sandwich is then too small)
    Ar = A.reshape(n, m, p)
    Nfull = A.T @ A
    bounds = np.r_[starts, n]
    dev = []
    for j in range(len(starts)):
        Aj = Ar[bounds[j]:bounds[j + 1]].reshape(-1, p)
        if not Aj.any():
            continue
        lj, Vj = np.linalg.eigh(Nfull - Aj.T @ Aj)
        kj = lj > lj.max() * 1e-11
        dev.append(-((Vj[:, kj] / lj[kj]) @ (Vj[:, kj].T @ S[j])))
    dev = np.array(dev) if dev else np.zeros((1, p))
    nb = len(dev)
    dev = dev - dev.mean(axis=0)
    cov_sw = dev.T @ dev * ((nb - 1) / max(nb, 1))
    unscale = np.outer(1 / s, 1 / s)
    cov_model, cov_sw = cov_model * unscale, cov_sw * unscale
    return Step(x / s, cov_model, cov_sw, float(np.sqrt(sigma2)), dof)
