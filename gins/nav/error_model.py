"""The phi-angle error model in ENU with metric position errors (DESIGN section 7).

Errors are estimated minus true, ``C_est = (I - [phi x]) C_true``; the gyro and
accelerometer bias errors enter as ``d omega_ib = -d b_g``, ``d f = -d b_a``:

    d(dp)/dt  = dv + (position-frame terms of order v/R)
    d(dv)/dt  = f^n x phi - C d b_a - (2 w_ie + w_en) x dv - (2 dw_ie + dw_en) x v + dg
    d(phi)/dt = -w_in x phi + dw_in + C d b_g
    d(b)/dt   = -b / T  (Gauss-Markov per axis; 21 states: Gauss-Markov + random walk)

with dw_ie, dw_en, dg linear in the position and velocity errors (Savage;
Titterton and Weston ch. 12; Groves ch. 14), written here for ENU and metres.
"""

from __future__ import annotations

import numba
import numpy as np

from gins.nav.mechanization import OMEGA, gravity, quat_to_dcm, radii, rates

jit = numba.njit(cache=True, fastmath=False, nogil=True)


@jit
def skew(v):
    return np.array([[0.0, -v[2], v[1]], [v[2], 0.0, -v[0]], [-v[1], v[0], 0.0]])


@jit
def system_matrix(x, accel, T_a, T_g, n_states):
    """F (n, n) at nominal x for the raw specific force ``accel`` (3,); T_a, T_g (3,) [s]."""
    F = np.zeros((n_states, n_states))
    C = quat_to_dcm(x[0:4])
    v = x[4:7]
    lat, h = x[7], x[9]
    rn, re = radii(lat)
    RN, RE = rn + h, re + h
    wie, wen = rates(lat, h, v)
    win = wie + wen
    f_n = C @ (accel - x[10:13])
    tl = np.tan(lat)
    sec2 = 1.0 / np.cos(lat) ** 2
    ve, vn, vu = v[0], v[1], v[2]
    # position error dp = (dE, dN, dU): dlat = dN/RN, dh = dU
    # d(dp)/dt
    F[0, 3] = 1.0
    F[1, 4] = 1.0
    F[2, 5] = 1.0
    F[0, 0] = vu / RE - vn * tl / RN
    F[0, 1] = ve * tl / RN
    F[0, 2] = -ve / RE
    F[1, 1] = vu / RN
    F[1, 2] = -vn / RN
    # partials of w_ie and w_en with respect to (dE, dN, dU) and dv
    dwie_dp = np.zeros((3, 3))
    dwie_dp[1, 1] = -OMEGA * np.sin(lat) / RN
    dwie_dp[2, 1] = OMEGA * np.cos(lat) / RN
    dwen_dp = np.zeros((3, 3))
    dwen_dp[0, 2] = vn / RN**2
    dwen_dp[1, 2] = -ve / RE**2
    dwen_dp[2, 1] = ve * sec2 / (RE * RN)
    dwen_dp[2, 2] = -ve * tl / RE**2
    dwen_dv = np.zeros((3, 3))
    dwen_dv[0, 1] = -1.0 / RN
    dwen_dv[1, 0] = 1.0 / RE
    dwen_dv[2, 0] = tl / RE
    # velocity error
    Vx = skew(v)
    F[3:6, 6:9] = skew(f_n)
    F[3:6, 3:6] = -skew(2.0 * wie + wen) + Vx @ dwen_dv
    F[3:6, 0:3] = Vx @ (2.0 * dwie_dp + dwen_dp)
    F[5, 2] -= (gravity(lat, h + 1.0) - gravity(lat, h - 1.0)) / 2.0  # free-air gradient: the unstable channel
    F[5, 1] -= (gravity(lat + 1e-6, h) - gravity(lat - 1e-6, h)) / 2e-6 / RN  # its latitude dependence
    F[3:6, 9:12] = -C
    # attitude error
    F[6:9, 6:9] = -skew(win)
    F[6:9, 0:3] = dwie_dp + dwen_dp
    F[6:9, 3:6] = dwen_dv
    F[6:9, 12:15] = C
    for i in range(3):
        F[9 + i, 9 + i] = -1.0 / T_a[i]
        F[12 + i, 12 + i] = -1.0 / T_g[i]
    if n_states == 21:
        F[3:6, 15:18] = -C
        F[6:9, 18:21] = C
    return F
