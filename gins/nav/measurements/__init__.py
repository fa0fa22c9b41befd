"""Measurement models, one module each, and the registry the engine and the reports read.

A model (``base.MeasurementModel``) has a name, degrees of freedom, the state blocks it observes,
a ``prepare`` that turns a log into measurement arrays, and a compiled ``innovation``. The
registry below is the one list of them: the filter's counts, the solution's ``nis_<name>`` /
``accepted_<name>`` columns and the report's NIS bands all come from it. A new measurement is a
new module, one entry in ``REGISTRY`` and one line in ``innovation``.

The INS loop (``gins.nav.engine``) calls the models through function values
(``innovation_values``: ``gins.nav.compiled``), one per kind, compiled only for the kinds a log
has; ``innovation`` is the same dispatch compiled into its caller (the dead-reckoning loop).
"""

from __future__ import annotations

import numba
import numpy as np

from gins.kernels import inline, jit
from gins.nav import compiled
from gins.nav.compiled import IVEC, MAT, VEC
from gins.nav.measurements import ahrs_heading, depth, dr_velocity, gps, heading, tilt
from gins.nav.measurements.base import MeasurementModel, Measurements

REGISTRY: tuple[MeasurementModel, ...] = (heading.Heading(), tilt.Tilt(), dr_velocity.DrVelocity(),
                                          depth.Depth(), gps.GpsPosition(), ahrs_heading.AhrsHeading())
BY_NAME = {m.name: m for m in REGISTRY}
BY_CODE = {m.code: m for m in REGISTRY}
assert sorted(BY_CODE) == list(range(len(REGISTRY))), "measurement codes must be 0..n-1"
N_KINDS = len(REGISTRY)
DOF = {m.name: m.dof for m in REGISTRY}


@inline
def innovation(code, x, dx, ln, le, n, z, Rz, mp):
    """Innovation (y = H dx to first order: see ``base``), H (3, n), dimension and R for a measurement
    of ``code``."""
    if code == heading.CODE:
        return heading.innovation(x, dx, ln, le, n, z, Rz, mp)
    if code == tilt.CODE:
        return tilt.innovation(x, dx, ln, le, n, z, Rz, mp)
    if code == dr_velocity.CODE:
        return dr_velocity.innovation(x, dx, ln, le, n, z, Rz, mp)
    if code == gps.CODE:
        return gps.innovation(x, dx, ln, le, n, z, Rz, mp)
    if code == ahrs_heading.CODE:
        return ahrs_heading.innovation(x, dx, ln, le, n, z, Rz, mp)
    return depth.innovation(x, dx, ln, le, n, z, Rz, mp)


@inline
def innovation_of_estimate(code, x, dx, ln, le, n, z, Rz, mp):
    """The innovation of the estimate x (-) dx (``of_estimate``)."""
    y, H, dim, R = innovation(code, x, dx, ln, le, n, z, Rz, mp)
    of_estimate(code, y, H, dim, dx)
    return y, H, dim, R


@inline
def of_estimate(code, y, H, dim, dx):
    """The innovation y (of the nominal state) made that of the estimate x (-) dx in place: to first
    order y - H dx, with an angle wrapped to +-pi *after* H dx is taken off: in the open loop
    (kf-rk4) the free INS's heading can be far from the estimate's, and wrapping before would leave
    an innovation 2 pi off."""
    for a in range(dim):   # H dx by element: no slice assignment's shape check, no BLAS call to compile
        s = 0.0
        for j in range(len(dx)):
            s += H[a, j] * dx[j]
        y[a] -= s
    if code == heading.CODE or code == ahrs_heading.CODE:
        y[0] = (y[0] + np.pi) % (2 * np.pi) - np.pi


@jit
def absent(x, dx, ln, le, n, z, Rz, mp):
    """The innovation of a kind a chunk has no measurement of, in ``innovation_values``' tuple so
    that its model need not compile: never called (were it, a NaN innovation, which the gate rejects)."""
    return np.full(3, np.nan), np.zeros((3, n)), 1, Rz


# innovation(x, dx, ln, le, n, z, Rz, mp) -> (y, H, dim, R)
INNOVATION_SIG = numba.types.Tuple((VEC, MAT, compiled.I8, MAT))(VEC, VEC, IVEC, IVEC, compiled.I8, VEC, MAT, VEC)
_MODELS = {heading.CODE: heading.innovation, tilt.CODE: tilt.innovation, dr_velocity.CODE: dr_velocity.innovation,
           depth.CODE: depth.innovation, gps.CODE: gps.innovation, ahrs_heading.CODE: ahrs_heading.innovation}
assert sorted(_MODELS) == sorted(BY_CODE), "an innovation per registered model"


def innovation_values(codes) -> tuple:
    """The models' innovations as function values (``INNOVATION_SIG``), indexed by code: compiled
    (or loaded from the cache) for the codes in ``codes`` only, ``absent`` for the others."""
    present = {int(c) for c in codes}
    return tuple(compiled.value(_MODELS[c] if c in present else absent, INNOVATION_SIG) for c in range(N_KINDS))


__all__ = ["BY_CODE", "BY_NAME", "DOF", "INNOVATION_SIG", "N_KINDS", "REGISTRY", "MeasurementModel", "Measurements",
           "innovation", "innovation_of_estimate", "innovation_values", "of_estimate"]
