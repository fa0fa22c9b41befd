"""What a measurement model is: a name, its degrees of freedom, the blocks it observes, and how its
measurements are prepared from a log (times, values z, noise covariance R) for the compiled update.

The compiled part of each model is ``innovation(x, dx, ln, le, n, z, Rz, mp) -> (y, H, dim, R)``:
the innovation, signed so that y = H dx to first order (predicted minus measured, except tilt's
measured minus predicted: see ``gins.nav.engine``), its Jacobian in the error state (rows ``:dim`` used)
and its noise covariance (``dim`` x ``dim``), for the nominal state x (layout ``ln``), the current
error estimate dx (layout ``le``, zero in a closed loop), the measurement's values z (``Z_WIDTH``),
its prepared covariance Rz (3, 3) and the run's parameters ``mp``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

Z_WIDTH = 5          # values per measurement (the widest model's: the tilt's)
# the run's measurement parameters (indices into mp)
MP_DECLINATION = 0   # magnetic declination [rad], east positive
MP_AOA = 1           # angle of attack [rad]: the water-relative velocity is the body x axis turned by it
MP_AOA_FULL_PITCH = 2  # |pitch| [rad] above which the full angle of attack applies
MP_DIRECTION_STD = 3   # std [rad] of the water-relative direction (sideslip, angle-of-attack error)
MP_SIZE = 4


@dataclass
class Measurements:
    """One model's measurements: stamps [ns], values z (k, Z_WIDTH) and noise covariances R (k, 3, 3)."""

    t: np.ndarray
    z: np.ndarray
    R: np.ndarray

    @staticmethod
    def of(t, z, R) -> Measurements:
        t = np.asarray(t, dtype=np.int64)
        z = np.asarray(z, dtype=float)
        zz = np.zeros((len(t), Z_WIDTH))
        zz[:, :z.shape[1]] = z
        return Measurements(t, zz, np.asarray(R, dtype=float))


def diag_R(var: np.ndarray) -> np.ndarray:
    """(k, 3, 3) diagonal covariances from (k, d) variances (d <= 3; unused rows 1)."""
    var = np.atleast_2d(var)
    R = np.zeros((len(var), 3, 3))
    for i in range(3):
        R[:, i, i] = var[:, i] if i < var.shape[1] else 1.0
    return R


class MeasurementModel:
    """A kind of measurement. Subclasses set ``name``, ``dof``, ``blocks``, ``code`` and ``prepare``."""

    name: str = ""
    dof: int = 1
    blocks: tuple[str, ...] = ()
    systematic: tuple[str, ...] = ()   # blocks of the sensor's own systematic error: never inflated
    code: int = -1

    def prepare(self, aiding) -> Measurements | None:  # pragma: no cover - interface
        raise NotImplementedError
