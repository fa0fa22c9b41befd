"""Overlapping Allan variance, its confidence intervals, and the noise-model fit.

Vocabulary as in allantools and NIST SP 1065: ``y`` are rate samples (gyro
rad/s, accelerometer m/s^2) at interval ``tau0``; the cluster time is
``tau = m tau0``; the overlapping Allan variance is

    AVAR(tau) = < (x[k+2m] - 2 x[k+m] + x[k])^2 > / (2 tau^2),   x = tau0 * cumsum(y)

The model of docs/sensor-models.md#the-model,

    AVAR(tau) = K3^2/tau + K2^2 tau/3 + K1^2 g(tau; T),
    g = (1/tau) [1 - (T/(2 tau)) (3 - 4 e^(-tau/T) + e^(-2 tau/T))],

is linear in (K3^2, K2^2, K1^2) once T is fixed: for each T of a scan we solve a
weighted non-negative least squares in log space, the weights being the
equivalent degrees of freedom (EDF) of each estimate for the noise the model
says dominates there; T is the minimum of that profile objective.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from scipy.special import chdtri, digamma, polygamma

from gins.calib.allan_model import gm_shape
from gins.calib.allan_solver import FastProfile

try:  # a compiled kernel when numba is there; numpy otherwise
    import numba

    @numba.njit(cache=True, parallel=True, fastmath=True)
    def _avar_kernel(x: np.ndarray, ms: np.ndarray, out: np.ndarray) -> None:  # pragma: no cover
        # x: (axes, n) phase, one contiguous row per axis
        naxes, n = x.shape
        for j in numba.prange(ms.shape[0] * naxes):
            i, a = j // naxes, j % naxes
            m = ms[i]
            row = x[a]
            s = 0.0
            for k in range(n - 2 * m):
                d = row[k + 2 * m] - 2.0 * row[k + m] + row[k]
                s += d * d
            out[i, a] = s / (n - 2 * m)

    HAVE_NUMBA = True
except ImportError:  # pragma: no cover
    HAVE_NUMBA = False


INDEPENDENT_PER_DECADE = 1.5


def cluster_sizes(n: int, taus_per_decade: int = 10, max_fraction: float = 0.1) -> np.ndarray:
    """Log-spaced cluster sizes m (unique integers) with m <= max_fraction * n."""
    m_max = max(1, int(n * max_fraction))
    k = np.arange(0, int(np.floor(np.log10(m_max) * taus_per_decade)) + 1)
    return np.unique(np.round(10 ** (k / taus_per_decade)).astype(np.int64))


def oavar(y: np.ndarray, tau0: float, ms: np.ndarray) -> np.ndarray:
    """Overlapping Allan variance of rate samples.

    Parameters
    ----------
    y : (n,) or (n, k) rate samples (each column an axis)
    tau0 : sample interval [s]
    ms : cluster sizes

    Returns
    -------
    (len(ms),) or (len(ms), k) AVAR [unit^2]
    """
    y = np.asarray(y, dtype=np.float64)
    one = y.ndim == 1
    y2 = y[:, None] if one else y
    ms = np.asarray(ms, dtype=np.int64)
    if np.any(2 * ms >= y2.shape[0] + 1):
        raise ValueError("cluster size too large for the data")
    out = np.empty((len(ms), y2.shape[1]))
    # remove the mean first: the phase then stays small and the second difference exact;
    # x holds each axis' phase as one contiguous row (one copy, whatever y's layout)
    x = np.empty((y2.shape[1], y2.shape[0] + 1))
    x[:, 0] = 0.0
    for a in range(y2.shape[1]):
        np.cumsum(y2[:, a] - y2[:, a].mean(), out=x[a, 1:])
    if HAVE_NUMBA:
        _avar_kernel(x, ms, out)
    else:
        for i, m in enumerate(ms):
            d = x[:, 2 * m:] - 2 * x[:, m:-m] + x[:, : -2 * m]
            out[i] = np.einsum("ij,ij->i", d, d) / d.shape[1]
    out /= 2.0 * ms[:, None] ** 2
    return out[:, 0] if one else out


def edf_simple(n: int, m, alpha) -> np.ndarray:
    """EDF of the overlapping AVAR (Howe, Allan and Barnes, 1981; allantools' edf_simple).

    n : number of phase points (samples + 1); m : cluster sizes; alpha : FM noise
    exponent per point (0 white FM, -1 flicker FM, -2 random-walk FM). A documented
    simpler approximation of Greenhall's EDF, good to about 10% for these noises.
    """
    m = np.asarray(m, dtype=float)
    alpha = np.broadcast_to(np.asarray(alpha), m.shape)
    white = (3 * (n - 1) / (2 * m) - 2 * (n - 2) / n) * 4 * m**2 / (4 * m**2 + 5)
    flicker = np.where(m == 1, 2 * (n - 2) / (2.3 * n - 4.9), 5 * n**2 / (4 * m * (n + 3 * m)))
    rw = (n - 2) / m * ((n - 1) ** 2 - 3 * m * (n - 1) + 4 * m**2) / ((n - 3) ** 2)
    edf = np.where(alpha >= -0.5, white, np.where(alpha >= -1.5, flicker, rw))
    return np.maximum(edf, 1.0)


def avar_ci(avar: np.ndarray, edf: np.ndarray, level: float = 0.683) -> tuple[np.ndarray, np.ndarray]:
    """Chi-square confidence interval [lo, hi] of AVAR estimates."""
    a = (1 - level) / 2
    # chdtri(df, p) is the chi-square quantile of upper tail p (scipy.stats' chi2.ppf(1 - p, df))
    return avar * edf / chdtri(edf, a), avar * edf / chdtri(edf, 1 - a)


@dataclass
class AxisFit:
    """Fitted constants of one axis (SI) with confidence intervals."""

    K1: float
    K2: float
    K3: float
    T: float
    ci: dict[str, list[float]]
    ieee952: dict[str, float | None]
    ieee952_ci: dict[str, list[float] | None]
    cost: float
    n_taus: int
    components: dict[str, np.ndarray] = field(default_factory=dict, repr=False)

    @property
    def sigma_gm(self) -> float:
        return self.K1 / np.sqrt(2 * self.T) if self.T > 0 else 0.0

    def as_dict(self) -> dict:
        return {"K1": self.K1, "K2": self.K2, "K3": self.K3, "T": self.T, "sigma_gm": self.sigma_gm,
                "ci": self.ci, "ieee952": self.ieee952, "ieee952_ci": self.ieee952_ci,
                "fit_cost": self.cost, "n_taus": self.n_taus}


def _dominant_alpha(tau, K1, K2, K3, T):
    """FM noise exponent of the model term dominating AVAR at each tau."""
    w = K3**2 / tau
    r = K2**2 * tau / 3
    g = K1**2 * gm_shape(tau, T) if K1 > 0 else np.zeros_like(tau)
    alpha = np.zeros_like(tau)
    alpha = np.where(r > np.maximum(w, g), -2.0, alpha)
    # near and past its peak the Gauss-Markov AVAR behaves as flicker (flat) then white
    alpha = np.where((g > np.maximum(w, r)) & (tau < 3 * T), -1.0, alpha)
    return alpha


def _conditional_ci(tau, w, T, c, z) -> dict[str, tuple[float, float]]:
    """Intervals of K3, K2, K1 at fixed T from the Jacobian of the log residuals."""
    A = np.stack([1 / tau, tau / 3, gm_shape(tau, T)], -1)
    model = A @ c
    J = np.sqrt(w)[:, None] * A / model[:, None]
    cov = np.linalg.pinv(J.T @ J)
    out = {}
    for name, k in (("K3", 0), ("K2", 1), ("K1", 2)):
        s = float(np.sqrt(max(cov[k, k], 0)))
        out[name] = (float(np.sqrt(max(c[k] - z * s, 0))), float(np.sqrt(c[k] + z * s)))
    return out


def log_bias(edf) -> np.ndarray:
    """E[ln(chi2_nu / nu)] = digamma(nu/2) - ln(nu/2): the mean of ln(AVAR estimate / AVAR).

    -0.37 at nu = 3, -0.10 at nu = 10: a log-space fit that ignores it comes out low
    where the EDF is small (the long taus that carry K2 and long-T K1).
    """
    h = np.asarray(edf, dtype=float) / 2
    return digamma(h) - np.log(h)


def log_var(edf) -> np.ndarray:
    """Var[ln(chi2_nu / nu)] = trigamma(nu/2) (about 2/nu for large nu)."""
    return polygamma(1, np.asarray(edf, dtype=float) / 2)


def fit_axis(tau: np.ndarray, avar: np.ndarray, n_samples: int, tau0: float,
             level: float = 0.95, T_grid: np.ndarray | None = None, solver=FastProfile) -> AxisFit:
    """Fit (K1, K2, K3, T) of one axis to its AVAR curve, with confidence intervals.

    Each ln AVAR estimate is ln AVAR + ln(chi2_nu/nu): the fit matches ln(model) +
    E[ln(chi2_nu/nu)] to it with weights 1/Var[ln(chi2_nu/nu)] (``log_bias``,
    ``log_var``), nu the equivalent degrees of freedom (EDF) for the noise the model
    says dominates at each tau, so the fit is iterated twice. T is chosen by a scan of
    the profile objective; the interval of T is where the objective rises by less than
    the chi-square quantile. The estimates at neighbouring taus are correlated; the
    objective is therefore divided by the number of taus per independent estimate
    (``INDEPENDENT_PER_DECADE``).

    ``solver(tau, target, w)`` gives the profile objective (``allan_solver.FastProfile``:
    closed-form bounded Newton steps vectorized over the T grid, then T refined with the
    analytic dP/dlnT).
    """
    tau = np.asarray(tau, dtype=float)
    avar = np.asarray(avar, dtype=float)
    ok = np.isfinite(avar) & (avar > 0)
    tau, avar = tau[ok], avar[ok]
    n_phase = n_samples + 1
    m = np.round(tau / tau0)
    if T_grid is None:
        T_grid = default_T_grid(tau, n_samples * tau0)
    # taus per statistically independent estimate: overlapping AVARs at nearby taus share
    # most of their data (their correlation decays about as sqrt(tau1/tau2))
    per_oct = max(1.0, len(tau) / max(np.log10(tau[-1] / tau[0]), 1.0) / INDEPENDENT_PER_DECADE)

    def weights(alpha):
        edf = edf_simple(n_phase, m, alpha)
        return 1.0 / (log_var(edf) * per_oct), avar * np.exp(-log_bias(edf))

    # weights: white-noise EDF first, then the EDF of the noise the fit says dominates
    w, target = weights(0.0)
    cs = None
    for _ in range(2):
        costs, cs = solver(tau, target, w).profile(T_grid, cs)
        i = int(np.argmin(costs))
        K3, K2, K1 = np.sqrt(np.maximum(cs[i], 0))
        w, target = weights(_dominant_alpha(tau, K1, K2, K3, T_grid[i]))
    pr = solver(tau, target, w)
    costs, cs = pr.profile(T_grid, cs)  # the scan with the final weights, then T refined between its neighbours
    i = int(np.argmin(costs))
    G = len(T_grid)
    T_hat, cost_min, c_hat = pr.minimize(T_grid[max(i - 1, 0)], T_grid[min(i + 1, G - 1)], T_grid[i])
    # profile interval of T: where P rises by less than the chi-square quantile, ends solved for
    q = float(chdtri(1.0, 1 - level))
    level_cost = cost_min + q
    j = i
    while j > 0 and costs[j - 1] <= level_cost:
        j -= 1
    k = i
    while k < G - 1 and costs[k + 1] <= level_cost:
        k += 1
    # below the shortest tau a Gauss-Markov term is white noise (no lower bound); above the
    # grid's end, ten times the log, the data do not bound T
    T_lo = 0.0 if j == 0 else pr.crossing(T_grid[j], T_grid[j - 1], level_cost)
    T_hi = float("inf") if k == G - 1 else pr.crossing(T_grid[k], T_grid[k + 1], level_cost)
    # intervals of the K's: the conditional interval at each T inside the T interval, united,
    # so that the trade-off of the Gauss-Markov and random-walk terms against T is counted
    z = float(np.sqrt(q))
    Ts = np.unique(np.concatenate([[T_hat], [T for T in (T_lo, T_hi) if 0 < T < np.inf], T_grid[j : k + 1]]))
    _, c_in = pr.profile(Ts)
    bounds = {name: [np.inf, -np.inf] for name in ("K3", "K2", "K1")}
    for T, c in zip(Ts, c_in, strict=True):
        for name, (klo, khi) in _conditional_ci(tau, w, T, c, z).items():
            bounds[name][0] = min(bounds[name][0], klo)
            bounds[name][1] = max(bounds[name][1], khi)
    ci = {kk: [float(v[0]), float(v[1])] for kk, v in bounds.items()}
    ci["T"] = [float(T_lo), float(T_hi)]
    K = np.sqrt(np.maximum(c_hat, 0))
    ieee, ieee_ci = ieee952(tau, avar, edf_simple(n_phase, m, _dominant_alpha(tau, K[2], K[1], K[0], T_hat)))
    comps = {"white": K[0] ** 2 / tau, "random_walk": K[1] ** 2 * tau / 3,
             "gauss_markov": K[2] ** 2 * gm_shape(tau, T_hat)}
    return AxisFit(K1=float(K[2]), K2=float(K[1]), K3=float(K[0]), T=float(T_hat), ci=ci, ieee952=ieee,
                   ieee952_ci=ieee_ci, cost=float(cost_min), n_taus=len(tau), components=comps)


def default_T_grid(tau: np.ndarray, duration: float, per_decade: float = 13.0) -> np.ndarray:
    """Correlation times scanned [s]: from the shortest tau to ten times the log's duration."""
    lo, hi = max(tau[0], 1e-300), 10.0 * duration
    return np.logspace(np.log10(lo), np.log10(hi), int(np.ceil(np.log10(hi / lo) * per_decade)) + 1)


def ieee952(tau: np.ndarray, avar: np.ndarray, edf: np.ndarray, level: float = 0.683):
    """IEEE Std 952 slope read-offs from an ADEV curve.

    N: the -1/2 line through the white-noise region, read at tau = 1 s;
    B: the minimum of ADEV divided by 0.664; K: the +1/2 line through the
    random-walk region, read at tau = 3 s (None where the curve has no such region).
    Intervals from the chi-square band of the estimates used.
    """
    adev = np.sqrt(avar)
    lt = np.log(tau)
    slope = np.gradient(np.log(adev), lt) if len(tau) > 2 else np.zeros_like(tau)
    lo, hi = avar_ci(avar, edf, level)
    out: dict[str, float | None] = {}
    cis: dict[str, list[float] | None] = {}
    sel = slope < -0.4
    if np.any(sel):
        idx = np.flatnonzero(sel)
        idx = idx[idx <= max(idx[0], 0) + max(3, len(idx) // 2)]
        v = adev[idx] * np.sqrt(tau[idx])
        out["N"] = float(np.exp(np.mean(np.log(v))))
        cis["N"] = [float(np.exp(np.mean(np.log(np.sqrt(lo[idx] * tau[idx]))))),
                    float(np.exp(np.mean(np.log(np.sqrt(hi[idx] * tau[idx])))))]
    else:
        out["N"], cis["N"] = None, None
    i = int(np.argmin(adev))
    out["B"] = float(adev[i] / 0.664)
    out["B_tau"] = float(tau[i])
    cis["B"] = [float(np.sqrt(lo[i]) / 0.664), float(np.sqrt(hi[i]) / 0.664)]
    sel = (slope > 0.4) & (np.arange(len(tau)) > i)
    if np.any(sel):
        idx = np.flatnonzero(sel)
        v = adev[idx] / np.sqrt(tau[idx] / 3)
        out["K"] = float(np.exp(np.mean(np.log(v))))
        cis["K"] = [float(np.exp(np.mean(np.log(np.sqrt(lo[idx] / (tau[idx] / 3)))))),
                    float(np.exp(np.mean(np.log(np.sqrt(hi[idx] / (tau[idx] / 3))))))]
    else:
        out["K"], cis["K"] = None, None
    return out, cis
