"""The Allan-variance model of the sensor error model (docs/sensor-models.md#imu-error-model,
docs/sensor-models.md#allan-variance-calibration): numpy only.

    AVAR(tau) = K3^2/tau + K2^2 tau/3 + K1^2 g(tau; T),
    g(tau; T) = (1/tau) [1 - (T/(2 tau)) (3 - 4 e^(-tau/T) + e^(-2 tau/T))]

One home for the formula: the fit (``gins.calib.allan``) and the simulator
(``gins.sim.sensors``) both use it.
"""

from __future__ import annotations

import math

import numpy as np

# below x = tau/T of this the bracket of g cancels to x^2/3 and loses ~3e-16/x^2 of
# relative precision: use the Taylor series there (its error at the switch is < 1e-16)
_SERIES_BELOW = 0.05
# g tau = sum_{k>=3} c_k x^(k-1),  c_k = -(-1)^k (2^k - 4) / (2 k!)
_COEF = np.array([-((-1) ** k) * (2.0**k - 4.0) / (2.0 * math.factorial(k)) for k in range(3, 17)])


def gm_shape(tau, T):
    """g(tau; T): AVAR of a first-order Gauss-Markov process per unit K1^2 [1/s].

    Parameters
    ----------
    tau : cluster times [s] (array or scalar)
    T : correlation time [s] (scalar or broadcastable to tau)

    Full relative precision for any tau/T (a series for tau/T < 0.05, where the
    closed form cancels: T = 2e4 s, tau = 0.01 s gives 8.33e-12, not -2.5e-8).
    """
    tau = np.asarray(tau, dtype=float)
    x = tau / np.asarray(T, dtype=float)
    x, tau = np.broadcast_arrays(x, tau)
    small = x < _SERIES_BELOW
    out = np.empty(x.shape)
    xl = x[~small]
    out[~small] = 1.0 - (np.expm1(-2.0 * xl) - 4.0 * np.expm1(-xl)) / (2.0 * xl)
    xs = x[small]
    out[small] = np.polynomial.polynomial.polyval(xs, np.concatenate([[0.0, 0.0], _COEF]))
    out = out / tau
    return out if out.ndim else float(out)


def model_avar(tau, K1: float, K2: float, K3: float, T: float):
    """The model AVAR [unit^2] at cluster times tau [s] (docs/sensor-models.md#the-model).

    K3 white noise density [unit/sqrt(Hz)], K2 random walk [unit/sqrt(s)],
    K1 Gauss-Markov [unit*sqrt(s)] (steady-state sigma K1/sqrt(2T)), T [s].
    """
    tau = np.asarray(tau, dtype=float)
    av = K3**2 / tau + K2**2 * tau / 3
    if K1 > 0 and T > 0 and np.isfinite(T):
        av = av + K1**2 * gm_shape(tau, T)
    return av


def gm_shape_dlnT(tau, T):
    """d g(tau; T) / d ln T [1/s], full precision (a series for tau/T < 0.05)."""
    tau = np.asarray(tau, dtype=float)
    x = tau / np.asarray(T, dtype=float)
    x, tau = np.broadcast_arrays(x, tau)
    small = x < _SERIES_BELOW
    xg = np.empty(x.shape)  # x G'(x), G = g tau
    xl = x[~small]
    f = np.expm1(-2.0 * xl) - 4.0 * np.expm1(-xl)
    xg[~small] = f / (2.0 * xl) - (2.0 * np.exp(-xl) - np.exp(-2.0 * xl))
    ks = np.arange(3, 3 + len(_COEF))
    xg[small] = np.polynomial.polynomial.polyval(x[small], np.concatenate([[0.0, 0.0], (ks - 1) * _COEF]))
    out = -xg / tau
    return out if out.ndim else float(out)
