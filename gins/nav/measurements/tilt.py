"""Tilt: the mean specific force over an aiding interval as the direction of gravity in the body frame.

The bias-corrected specific force at rest is ``C^T g_up + b_a``, so z = f - b_a_est - C_est^T g_up
= C^T [g_up x] phi - d b_a. Used only while |f| is close to g; the centripetal acceleration of a
turn (rate x speed) and the vehicle's own accelerations widen the noise.
"""

from __future__ import annotations

import numba
import numpy as np

from gins.nav.error_model import skew
from gins.nav.measurements.base import MeasurementModel, Measurements, diag_R
from gins.nav.mechanization import gravity, quat_to_dcm
from gins.nav.state import ATT, BA, BA_RW, POS

jit = numba.njit(cache=True, fastmath=False, nogil=True)
CODE = 1


@jit
def innovation(x, dx, ln, le, n, z, Rz, mp):
    C = quat_to_dcm(x[ln[ATT]:ln[ATT] + 4])
    p = ln[POS]
    g_up = np.array([0.0, 0.0, gravity(x[p], x[p + 2])])
    b = x[ln[BA]:ln[BA] + 3].copy()
    if ln[BA_RW] >= 0:
        b += x[ln[BA_RW]:ln[BA_RW] + 3]
    y = z[0:3] - b - C.T @ g_up
    H = np.zeros((3, n))
    a = le[ATT]
    H[:, a:a + 3] = C.T @ skew(g_up)
    for i in range(3):
        H[i, le[BA] + i] = -1.0
        if le[BA_RW] >= 0:
            H[i, le[BA_RW] + i] = -1.0
    return y, H, 3, Rz


class Tilt(MeasurementModel):
    name, dof, blocks, code = "tilt", 3, ("ATT", "BA", "BA_RW"), CODE

    def prepare(self, aiding) -> Measurements | None:
        t = aiding.tilt_epochs()
        f_mean = aiding.imu_window_mean(t, "accel")
        w_mean = aiding.imu_window_mean(t, "gyro")
        spd = aiding.speed_at(t)
        ok = np.abs(np.linalg.norm(f_mean, axis=1) / 9.80665 - 1) < aiding.opts.tilt_band_g
        var = (aiding.accel_white_var_per_window + aiding.tilt_dynamic_std**2
               + ((np.linalg.norm(w_mean, axis=1) * spd) ** 2)[:, None])
        if not ok.any():
            return None
        return Measurements.of(t[ok], f_mean[ok], diag_R(var[ok]))
