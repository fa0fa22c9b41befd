"""Magnetic heading: the calibrated field in the body frame, tilt-compensated with the filter's own
pitch and roll, plus the declination, against the INS heading (docs/conventions.md#levelling-and-magnetic-heading,
docs/navigation.md#heading-magnetometer-heading).

z = m^b [T] (3). Innovation psi_ins + b - psi_mag, wrapped to +-pi, with b the HEADING_BIAS block
when the state carries it (measured = true + b: the calibration's, the mount's and the field
model's systematic error, a state rather than white noise at every sample); H carries the
heading row of the Euler Jacobian minus the tilt-compensation's dependence on pitch and roll,
and +1 on HEADING_BIAS. R: the field noise across the horizontal field (``aiding.heading_noise``).
"""

from __future__ import annotations

import numpy as np

from gins.kernels import inline, jit
from gins.nav.attitude import euler_jacobian, euler_of
from gins.nav.measurements.base import MP_DECLINATION, MeasurementModel, Measurements, diag_R
from gins.nav.mechanization import quat_to_dcm
from gins.nav.state import ATT, HEADING_BIAS

CODE = 0


@jit
def mag_heading(m_b, pitch, roll, decl):
    """atan2 of the levelled field + declination: docs/conventions.md#levelling-and-magnetic-heading."""
    cr, sr = np.cos(roll), np.sin(roll)
    cp, sp = np.cos(pitch), np.sin(pitch)
    y1 = cr * m_b[1] - sr * m_b[2]          # Rx(roll) m
    z1 = sr * m_b[1] + cr * m_b[2]
    xh = cp * m_b[0] - sp * z1               # Ry(-pitch)
    return np.arctan2(y1, xh) + decl


@inline
def innovation(x, dx, ln, le, n, z, Rz, mp):
    C = quat_to_dcm(x[ln[ATT]:ln[ATT] + 4])
    psi, th, ph = euler_of(C)
    J = euler_jacobian(C)
    decl = mp[MP_DECLINATION]
    m = z[0:3]
    e = 1e-6
    psi_m = mag_heading(m, th, ph, decl)
    dth = (mag_heading(m, th + e, ph, decl) - mag_heading(m, th - e, ph, decl)) / (2 * e)
    dph = (mag_heading(m, th, ph + e, decl) - mag_heading(m, th, ph - e, decl)) / (2 * e)
    H = np.zeros((3, n))
    a = le[ATT]
    for i in range(3):   # by element: a slice assignment compiles a shape check (``process.ins.core_into``)
        H[0, a + i] = J[0, i] - dth * J[1, i] - dph * J[2, i]
    y = np.zeros(3)
    bias = x[ln[HEADING_BIAS]] if ln[HEADING_BIAS] >= 0 else 0.0
    if le[HEADING_BIAS] >= 0:
        H[0, le[HEADING_BIAS]] = 1.0
    y[0] = (psi + bias - psi_m + np.pi) % (2 * np.pi) - np.pi
    return y, H, 1, Rz


class Heading(MeasurementModel):
    name, dof, blocks, code = "heading", 1, ("ATT", "HEADING_BIAS"), CODE
    systematic = ("HEADING_BIAS",)

    def prepare(self, aiding) -> Measurements | None:
        mh = aiding.mag_heading()
        if mh is None:
            return None
        k = len(mh.t)
        return Measurements.of(mh.t, mh.field_body, diag_R(np.full((k, 1), aiding.heading_std**2)))
