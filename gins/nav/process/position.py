"""The position part of an error injection, shared by the process models: one home for the metric
(east, north, up) correction of a geodetic position."""

from __future__ import annotations

import numba
import numpy as np

from gins.nav.mechanization import radii

jit = numba.njit(cache=True, fastmath=False, nogil=True, no_cfunc_wrapper=True)
# compiled into its one caller (numba IR inlining): not a library of its own that every
# caller up the chain re-optimizes and re-emits (first-run compile time)
inline = numba.njit(cache=True, fastmath=False, nogil=True, no_cfunc_wrapper=True, inline="always")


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
