"""Sensor error models (docs/sensor-models.md#imu-error-model and
docs/sensor-models.md#magnetometer-model-and-calibration), exactly discretized.

Per axis: measured = true + x_GM + x_RW + eta, with
``x_GM[k+1] = e^(-dt/T) x_GM[k] + sqrt(K1^2/(2T) (1 - e^(-2dt/T))) n``,
``x_RW[k+1] = x_RW[k] + K2 sqrt(dt) n``, ``eta[k] = K3 / sqrt(dt) n``.
"""

from __future__ import annotations

import numpy as np
from scipy.signal import lfilter

from gins.calib.allan_model import model_avar


def gauss_markov(n: int, dt: float, T: float, sigma: float, rng: np.random.Generator,
                 x0: float | None = None) -> np.ndarray:
    """First-order Gauss-Markov sequence of steady-state std ``sigma`` [unit], time constant T [s].

    Starts from its stationary distribution unless ``x0`` is given.
    """
    if n == 0:
        return np.zeros(0)
    if sigma == 0 or not np.isfinite(T):
        return np.zeros(n)
    a = np.exp(-dt / T)
    q = sigma * np.sqrt(1 - a * a)
    u = q * rng.standard_normal(n)
    u[0] = sigma * rng.standard_normal() if x0 is None else x0
    return lfilter([1.0], [1.0, -a], u)


def imu_axis_errors(n: int, dt: float, T: float, K1: float, K2: float, K3: float,
                    bias_init: float, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """Bias (x_GM + x_RW) and white noise eta for one axis, n samples at interval dt.

    K1 [u*sqrt(s)], K2 [u/sqrt(s)], K3 [u*sqrt(s)], with u the sensor's unit;
    the random-walk part starts at ``bias_init`` (the turn-on bias).
    """
    gm = gauss_markov(n, dt, T, K1 / np.sqrt(2 * T) if T > 0 else 0.0, rng)
    rw_steps = K2 * np.sqrt(dt) * rng.standard_normal(n)
    rw_steps[0] = 0.0
    rw = bias_init + np.cumsum(rw_steps)
    eta = K3 / np.sqrt(dt) * rng.standard_normal(n)
    return gm + rw, eta


def quantize(x: np.ndarray, lsb: float) -> np.ndarray:
    """Round to a multiple of the sensor's least significant bit (0: no quantization)."""
    if not lsb:
        return x
    return np.round(x / lsb) * lsb


def allan_variance_model(tau, T: float, K1: float, K2: float, K3: float):
    """Analytic AVAR of the error model at cluster times tau [s]: ``gins.calib.allan_model.model_avar``."""
    return model_avar(tau, K1, K2, K3, T)
