"""The accelerometer's bias from the static samples of a tumble: |f - b| = g.

At rest the accelerometer reads gravity's reaction, |f| = g, whatever the attitude; a constant
bias b moves the centre of the sphere the samples lie on. Turned through many attitudes (a
magnetometer calibration's tumble) the centre is determined to the noise over the square root of
the samples; turned through few (a glider's pitch and roll) it is not, and a Gaussian prior on b
(``BIAS_PRIOR_STD``, a MEMS part's turn-on bias) and on g (normal gravity varies by 0.05 m/s^2 from the equator
to the poles) keeps the fit where the data say nothing. The dip constraint of the magnetometer
fit (``gins.calib.mag``) takes the gravity direction from f - b: with f alone, a 4 mg bias tilts
that direction by 0.4 mrad on every sample, and on a 300 s tumble at 5e-8 T noise it was the
largest error of the hard iron (6-8 nT on z, the same sign over seeds).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from gins.units import G0

BIAS_PRIOR_STD = 0.05     # m/s^2 per axis: a MEMS accelerometer's turn-on bias, when no profile says
GRAVITY_PRIOR_STD = 0.05  # m/s^2: |g| at the log's place, unknown, around standard gravity
ITERATIONS = 20


@dataclass
class AccelBias:
    """Result of ``fit``: bias (3,) [m/s^2], its covariance (3, 3) [(m/s^2)^2], the fitted |g|
    [m/s^2], the residual std [m/s^2] and the number of samples used."""

    bias: np.ndarray
    covariance: np.ndarray
    gravity: float
    residual_std: float
    n: int


def fit(f: np.ndarray, bias_std: float = BIAS_PRIOR_STD, gravity: float = G0,
        gravity_std: float = GRAVITY_PRIOR_STD) -> AccelBias | None:
    """Fit b and |g| to static specific-force samples ``f`` (n, 3) [m/s^2] (NaN rows skipped).

    Gauss-Newton on r_i = |f_i - b| - g, the rows weighted by the residuals' robust std (MAD)
    and the priors b ~ N(0, bias_std^2 I), g ~ N(``gravity``, gravity_std^2) added as three and
    one pseudo-measurements. None with fewer than 10 finite rows.
    """
    f = np.asarray(f, dtype=float)
    f = f[np.isfinite(f).all(axis=1)]
    if len(f) < 10:
        return None
    b = np.zeros(3)
    g = float(gravity)
    prior_w = np.array([1 / bias_std**2] * 3 + [1 / gravity_std**2])
    for _ in range(ITERATIONS):
        d = f - b
        nd = np.linalg.norm(d, axis=1)
        r = nd - g
        sig = max(1.4826 * float(np.median(np.abs(r - np.median(r)))), 1e-6)
        J = np.column_stack([-d / nd[:, None], -np.ones(len(f))])   # d r / d (b, g)
        A = J.T @ J / sig**2 + np.diag(prior_w)
        p = np.concatenate([b, [g]])
        grad = J.T @ r / sig**2 + prior_w * (p - np.concatenate([np.zeros(3), [gravity]]))
        step = np.linalg.solve(A, -grad)
        b, g = b + step[:3], g + float(step[3])
        if np.max(np.abs(step)) < 1e-9:
            break
    cov = np.linalg.inv(A)
    return AccelBias(bias=b, covariance=cov[:3, :3], gravity=g, residual_std=sig, n=len(f))
