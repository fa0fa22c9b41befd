"""DR velocity (eqs. 15-19): the speed through water along the measured attitude, against the INS
velocity: ``V_dr = v [cos(theta) sin(psi), cos(theta) cos(psi), sin(theta)]``, y = V_ins - V_dr.

The measured heading is the magnetometer's (interpolated to the speed stamps), the pitch the
accelerometer's; R maps the speed, heading and pitch noises through the Jacobian of V_dr.
"""

from __future__ import annotations

import numba
import numpy as np

from gins import frames
from gins.nav.measurements.base import MeasurementModel, Measurements
from gins.nav.state import VEL
from gins.units import DEG

jit = numba.njit(cache=True, fastmath=False, nogil=True)
CODE = 2


@jit
def innovation(x, dx, ln, le, n, z, mp):
    y = x[ln[VEL]:ln[VEL] + 3] - z[0:3]
    H = np.zeros((3, n))
    for i in range(3):
        H[i, le[VEL] + i] = 1.0
    return y, H, 3


class DrVelocity(MeasurementModel):
    name, dof, blocks, code = "dr_velocity", 3, ("VEL",), CODE

    def prepare(self, aiding) -> Measurements | None:
        lg = aiding.log
        mh = aiding.mag_heading()
        if "speed" not in lg or mh is None or np.isfinite(mh.psi).sum() <= 1:
            return None
        sp = lg["speed"]
        ts = sp["t"].to_numpy()
        sv = sp["speed"].to_numpy(dtype=float)
        okp = np.isfinite(mh.psi)
        ps = np.interp(ts, mh.t[okp], np.unwrap(mh.psi[okp]), left=np.nan, right=np.nan)
        th, _ = frames.level_from_specific_force(aiding.imu_window_mean(ts, "accel"))
        ok = np.isfinite(sv) & np.isfinite(ps) & np.isfinite(th) & (sv >= 0) & (sv <= 10)
        sv, ps, th, ts = sv[ok], ps[ok], th[ok], ts[ok]
        if not len(ts):
            return None
        ct, st, cp, spp = np.cos(th), np.sin(th), np.cos(ps), np.sin(ps)
        v = sv[:, None] * np.stack([ct * spp, ct * cp, st], -1)
        J = np.zeros((len(sv), 3, 3))  # d(V_dr)/d(speed, heading, pitch)
        J[:, 0] = np.stack([ct * spp, sv * ct * cp, -sv * st * spp], -1)
        J[:, 1] = np.stack([ct * cp, -sv * ct * spp, -sv * st * cp], -1)
        J[:, 2] = np.stack([st, np.zeros_like(sv), sv * ct], -1)
        S = np.diag([aiding.speed_std**2, aiding.heading_std**2, (0.5 * DEG) ** 2])
        R = J @ S @ np.transpose(J, (0, 2, 1)) + np.eye(3) * 1e-6
        return Measurements.of(ts, v, R)
