"""The position part of an error injection, shared by the process models: one home for the metric
(east, north, up) correction of a geodetic position."""

from __future__ import annotations

import numpy as np

from gins.kernels import inline
from gins.nav.mechanization import radii


@inline
def correct_position(x, p, dx, e):
    """x[p:p+3] = (lat, lon [rad], h [m]) corrected by the error estimate dx[e:e+3] = (east, north,
    up) [m], estimated minus true: the true position is the estimate minus the error."""
    lat, h = x[p], x[p + 2]
    rn, re = radii(lat)
    x[p] -= dx[e + 1] / (rn + h)
    x[p + 1] -= dx[e] / ((re + h) * np.cos(x[p]))
    x[p + 2] -= dx[e + 2]
    return x
