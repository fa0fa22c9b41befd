"""DR velocity: the speed through water along the filter's own attitude, plus the current, against
the INS velocity over the ground (eqs. 15-19 with the glider caveat of
docs/navigation.md#dr_velocity-the-dead-reckoning-velocity).

    v_ground = C_b^n u_b (1 + k) s + [c_E, c_N, 0],   u_b = [cos a, 0, -sin a]

with s the logged speed [m/s], k the speed-scale error block (when on), c the current block (when
on) and a the angle of attack: the water-relative direction is the body x axis turned down by a,
so the glide path is pitch minus a. A glider's angle of attack opposes its pitch (the path is
steeper than the nose on both the dive and the climb): a = -aoa sign(pitch), tapered linearly
below |pitch| = ``MP_AOA_FULL_PITCH`` where an inflection makes it (and the speed) ill-defined.
aoa is the ``AOA`` block when the state carries it (estimated: the depth rate against the speed
and pitch makes it observable), else the profile's fixed ``[flight] aoa_deg``.

The filter's own attitude is used, not the magnetometer and accelerometer angles, so that this
measurement is not correlated with the heading and tilt updates (they would count the same
compass error twice). The innovation is y = v_ins - v_ground(x) - z-independent terms;
H: VEL +I, ATT -[(C u (1+k) s) x] (and, inside the taper, -C (du/da)(da/dpitch) (1+k) s times the
pitch row of the Euler Jacobian), CURRENT -I (east, north), SPEED_SCALE -C u s,
AOA -C (du/da)(da/daoa) (1+k) s.
R: the speed noise along the path, the direction noise (sideslip, angle-of-attack error) across it.
"""

from __future__ import annotations

import numpy as np

from gins.kernels import inline
from gins.nav.attitude import euler_jacobian
from gins.nav.error_model import skew
from gins.nav.measurements.base import MP_AOA, MP_AOA_FULL_PITCH, MP_DIRECTION_STD, MeasurementModel, Measurements
from gins.nav.mechanization import quat_to_dcm
from gins.nav.small import matvec, outer
from gins.nav.state import AOA, ATT, CURRENT, SPEED_SCALE, VEL

CODE = 2
R_FLOOR = 1e-8  # (m/s)^2: keeps R positive definite at rest


@inline
def water_direction(C, aoa, mp):
    """The unit water-relative direction u_b (body) for the pitch of C and the angle-of-attack
    magnitude aoa [rad]; d(u_b)/d(aoa); d(u_b)/d(pitch) (inside the taper the angle follows the
    pitch); and the taper weight."""
    pitch = np.arctan2(C[2, 0], np.sqrt(C[2, 1] ** 2 + C[2, 2] ** 2))
    full = mp[MP_AOA_FULL_PITCH]
    w = min(abs(pitch) / full, 1.0)
    da = -w * np.sign(pitch)
    a = aoa * da
    du_da = np.array([-np.sin(a), 0.0, -np.cos(a)])
    da_dpitch = -aoa / full if abs(pitch) < full else 0.0
    return np.array([np.cos(a), 0.0, -np.sin(a)]), du_da * da, du_da * da_dpitch, w


@inline
def innovation(x, dx, ln, le, n, z, Rz, mp):
    C = quat_to_dcm(x[ln[ATT]:ln[ATT] + 4])
    aoa = x[ln[AOA]] if ln[AOA] >= 0 else mp[MP_AOA]
    u_b, du_b, du_dpitch, w = water_direction(C, aoa, mp)
    s = z[0]
    scale = 1.0 + x[ln[SPEED_SCALE]] if ln[SPEED_SCALE] >= 0 else 1.0
    u_n = matvec(C, u_b)
    v_w = u_n * (scale * s)
    y = x[ln[VEL]:ln[VEL] + 3] - v_w
    if ln[CURRENT] >= 0:
        y[0] -= x[ln[CURRENT]]
        y[1] -= x[ln[CURRENT] + 1]
    H = np.zeros((3, n))
    for i in range(3):
        H[i, le[VEL] + i] = 1.0
    a = le[ATT]
    # by element: a slice assignment compiles a shape check (``process.ins.core_into``)
    Sv = skew(v_w)
    for i in range(3):
        for k in range(3):
            H[i, a + k] = -Sv[i, k]
    if du_dpitch[0] != 0.0 or du_dpitch[2] != 0.0:  # inside the taper: the angle moves with the pitch
        J = euler_jacobian(C)
        Ht = outer(matvec(C, du_dpitch) * (scale * s), J[1])
        for i in range(3):
            for k in range(3):
                H[i, a + k] -= Ht[i, k]
    if le[CURRENT] >= 0:
        H[0, le[CURRENT]] = -1.0
        H[1, le[CURRENT] + 1] = -1.0
    if le[SPEED_SCALE] >= 0:
        for i in range(3):
            H[i, le[SPEED_SCALE]] = -u_n[i] * s
    if le[AOA] >= 0:
        Ca = matvec(C, du_b)
        for i in range(3):
            H[i, le[AOA]] = -Ca[i] * (scale * s)
    # R: speed noise along the path, direction noise across it (more near an inflection, where the
    # angle of attack is unknown)
    sig_dir2 = mp[MP_DIRECTION_STD] ** 2 + (aoa * (1.0 - w)) ** 2
    along = outer(u_n, u_n)
    R = along * (Rz[0, 0] * scale * scale) + (np.eye(3) - along) * (sig_dir2 * (scale * s) ** 2) + np.eye(3) * R_FLOOR
    return y, H, 3, R


class DrVelocity(MeasurementModel):
    name, dof, blocks, code = "dr_velocity", 3, ("VEL", "ATT", "CURRENT", "SPEED_SCALE", "AOA"), CODE

    def prepare(self, aiding) -> Measurements | None:
        lg = aiding.log
        if "speed" not in lg or "speed" not in lg["speed"].columns:
            return None
        sp = lg["speed"]
        ts = sp["t"].to_numpy()
        sv = sp["speed"].to_numpy(dtype=float)
        ok = np.isfinite(sv) & (sv >= 0) & (sv <= 10)
        if not ok.any():
            return None
        k = int(ok.sum())
        R = np.zeros((k, 3, 3))
        R[:, 0, 0] = aiding.speed_std**2
        return Measurements.of(ts[ok], sv[ok, None], R)
