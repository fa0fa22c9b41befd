"""Gauss-Newton steps for the clock-offset fits, with AR(1)-correlated residuals.

The reference sensors' errors are correlated in time (an AHRS's attitude error, a GPS's
position error: first-order Gauss-Markov). Fitting them as white noise gives a correct
estimate but a far too small uncertainty, and wastes information; whitening each residual
component with its own AR(1) coefficient (feasible GLS, Cochrane-Orcutt) fixes both. On
irregular sampling the coefficient is ``rho ** (dt_k / dt_0)``, the exact discretization of a
first-order Gauss-Markov process.

Residual components of different noise levels (an AHRS's heading error and its tilt errors) are
each divided by their own whitened residual RMS (``component_scale``): generalized least squares
across components, not one variance pooled over them (which weighs the tilt, where the lag is
seen least, as much as the heading, and puts the heading's variance too low).

The covariance is the largest of three: the model one (``s^2 (A^T A)^+``); one for the residuals'
own autocorrelation left after the whitening (``correlated_scores``: chiefly that of bin means, whose
AR(1)-whitened differences correlate at +1/4 with their neighbours, ``HAC_LAGS``); and a Newey-West
one on the whitened scores (``hac``: residuals whose size changes along the record). Degenerate
nuisance directions (e.g. a yaw mount against a yaw level on a vehicle that only turns about the
vertical) are handled by the pseudo-inverse, which leaves the estimable parameters (the lag) exact.
(A delete-a-block jackknife, the earlier third, scattered 0.9-3.3x the AHRS lag's Cramer-Rao bound
on a 250 s trolley record with two turns, the leverage of a block holding a turn, and put the mean
std ~15 % above the bound on the align_bench AHRS cases, where the three above give 2-6 % above it.)
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

# bins: the lags of the residuals' and the scores' autocovariances in the covariances (``correlated_scores``,
# ``hac``). Bin means of a correlated error are not AR(1): their first differences, like those of a
# random walk's block means, correlate at +1/4 with their neighbours (Working 1960), and the AR(1)-
# whitened residuals keep that lag-1 correlation (align_bench paper-50: +0.23 to +0.26; the model std
# was 9 ms where the lag's Cramer-Rao bound is 11 ms); longer lags allow for a misfit's slower correlation
HAC_LAGS = 10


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


def component_scale(e: np.ndarray, t: np.ndarray, rho: np.ndarray, dt0: float,
                    weights: np.ndarray | None = None) -> np.ndarray:
    """(m,) RMS of each column of residuals e (n, m) after the AR(1) whitening (``rho`` at ``dt0`` [s]),
    over the samples of nonzero ``weights``: the columns' noise levels, in e's unit."""
    ew = whiten(e, t, rho, dt0)
    w = np.ones_like(ew) if weights is None else (weights != 0).astype(float)
    rms = np.sqrt(np.sum(w * ew**2, axis=0) / np.maximum(w.sum(axis=0), 1.0))
    return np.where(rms > 0, rms, 1.0)


def correlated_scores(A: np.ndarray, r: np.ndarray, lags: int = HAC_LAGS) -> np.ndarray:
    """(p, p) covariance of the score ``sum_t A_t^T r_t`` (A (n, m, p), r (n, m): whitened columns and
    residuals) for residuals whose column j is stationary with the autocovariance it shows up to ``lags``
    (zero beyond): ``sum_|k|<=lags gamma_j(k) sum_t A_tj A_(t+k)j``. Residuals of 0 (weighted out) are
    left out of the autocovariances. The effective-sample-size correction of the model covariance, and
    nearly as steady as it: each gamma_j(k) is a mean over the whole record."""
    n, m, p = A.shape
    V = np.zeros((p, p))
    for j in range(m):
        a, e = A[:, j, :], r[:, j]
        live = e != 0
        V += float(e @ e) / max(int(live.sum()), 1) * (a.T @ a)
        for k in range(1, min(lags, n - 1) + 1):
            gk = float(e[k:] @ e[:-k]) / max(int(np.count_nonzero(live[k:] & live[:-k])), 1)
            G = a[k:].T @ a[:-k]
            V += gk * (G + G.T)
    return V


def hac(scores: np.ndarray, lags: int = HAC_LAGS) -> np.ndarray:
    """(p, p) Newey-West covariance of the sum of scores (n, p): their autocovariances up to ``lags``,
    Bartlett-weighted (1 - k / (lags + 1)). Unlike ``correlated_scores`` it allows for residuals whose
    size changes along the record (an AHRS whose error grows in the turns, where the lag is seen), at
    the price of more scatter (the scores that count are those of a few turns)."""
    V = scores.T @ scores
    for k in range(1, min(lags, len(scores) - 1) + 1):
        G = scores[k:].T @ scores[:-k]
        V += (1.0 - k / (lags + 1.0)) * (G + G.T)
    return V


@dataclass
class Step:
    delta: np.ndarray       # parameter step
    cov_model: np.ndarray   # s^2 (A^T A)^+ of the whitened problem
    cov_corr: np.ndarray    # (A^T A)^+ V (A^T A)^+, V for the residuals' own autocorrelation (``correlated_scores``)
    cov_hac: np.ndarray     # (A^T A)^+ V (A^T A)^+, V the scores' Newey-West sum (``hac``)
    sigma: float            # whitened residual RMS
    dof: int

    def std(self, i: int) -> float:
        """Standard deviation of parameter i: the largest of the model, correlated-residual and HAC ones."""
        return float(np.sqrt(max(self.cov_model[i, i], self.cov_corr[i, i], self.cov_hac[i, i])))


def gauss_newton_step(e: np.ndarray, J: np.ndarray, t: np.ndarray, rho: np.ndarray, dt0: float,
                      weights: np.ndarray | None = None,
                      prior_std: np.ndarray | None = None, current: np.ndarray | None = None,
                      damping: float = 1e-6, scale: np.ndarray | None = None) -> Step:
    """One step of ``min |W (e - J delta)|^2`` with W the AR(1) whitening (then, with ``scale``, each
    component divided by its noise level).

    Parameters
    ----------
    e : (n, m) residuals (observation less model)
    J : (n, m, p) derivatives of the model with respect to the p parameters
    t : (n,) times [s]; rho : (m,) AR(1) coefficients at ``dt0`` [s]
    weights : (n, m) optional robustness weights (0 drops a residual)
    prior_std, current : (p,) a zero-mean prior on the parameters (inf: none) and their current
        values; it picks, among near-degenerate combinations (a gyro bias about the vertical against
        a slow rotation of the frame about the vertical), the physically small one
    damping : Marquardt damping of the step (on the column-scaled normal matrix): no step along
        directions the data do not see (a field direction about the only axis a vehicle turns about);
        it leaves the fixed point, where the gradient vanishes, unchanged
    scale : (m,) the residual components' noise levels (``component_scale``), in e's unit; None: one
        level pooled over them
    """
    n, m = e.shape
    p = J.shape[2]
    ew, Jw = whiten(e, t, rho, dt0), whiten(J, t, rho, dt0)
    if scale is not None:
        ew = ew / scale
        Jw = Jw / scale[:, None]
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
    Ar, rr = A.reshape(n, m, p), r.reshape(n, m)
    unscale = np.outer(1 / s, 1 / s)
    cov_model = cov_model * unscale
    cov_corr = Ninv @ correlated_scores(Ar, rr) @ Ninv * unscale
    cov_hac = Ninv @ hac(np.einsum("nmp,nm->np", Ar, rr)) @ Ninv * unscale
    return Step(x / s, cov_model, cov_corr, cov_hac, float(np.sqrt(sigma2)), dof)
