"""The phi-angle error model in ENU with metric position errors (docs/navigation.md#error-model).

Errors are estimated minus true, ``C_est = (I - [phi x]) C_true``; the gyro and
accelerometer bias errors enter as ``d omega_ib = -d b_g``, ``d f = -d b_a``:

    d(dp)/dt  = dv + (position-frame terms of order v/R)
    d(dv)/dt  = f^n x phi - C d b_a - (2 w_ie + w_en) x dv - (2 dw_ie + dw_en) x v + dg
    d(phi)/dt = -w_in x phi + dw_in + C d b_g
    d(b)/dt   = -b / T  (Gauss-Markov per axis; 21 states: Gauss-Markov + random walk)

with dw_ie, dw_en, dg linear in the position and velocity errors (Savage;
Titterton and Weston ch. 12; Groves ch. 14), written here for ENU and metres.
Blocks are placed by the error layout ``le`` (``gins.nav.state``).
"""

from __future__ import annotations

import numba
import numpy as np

from gins.nav.mechanization import C_BA, C_P, C_Q, C_V, OMEGA, gravity, quat_to_dcm, radii, rates
from gins.nav.state import ATT, BA, BA_RW, BG, BG_RW, POS, VEL

jit = numba.njit(cache=True, fastmath=False, nogil=True)


@jit
def skew(v):
    return np.array([[0.0, -v[2], v[1]], [v[2], 0.0, -v[0]], [-v[1], v[0], 0.0]])


@jit
def put(M, le, row, col, block):
    """Write a 3x3 ``block`` into M at the error-state blocks (row, col)."""
    r, c = le[row], le[col]
    M[r:r + 3, c:c + 3] = block


@jit
def add(M, le, row, col, block):
    r, c = le[row], le[col]
    M[r:r + 3, c:c + 3] += block


@jit
def position_jacobians(lat, h, v):
    """d(dp)/dt w.r.t. dp, and the partials of w_ie, w_en w.r.t. (dE, dN, dU) and dv (3x3 each)."""
    rn, re = radii(lat)
    RN, RE = rn + h, re + h
    tl = np.tan(lat)
    sec2 = 1.0 / np.cos(lat) ** 2
    ve, vn, vu = v[0], v[1], v[2]
    Fpp = np.zeros((3, 3))
    Fpp[0, 0] = vu / RE - vn * tl / RN
    Fpp[0, 1] = ve * tl / RN
    Fpp[0, 2] = -ve / RE
    Fpp[1, 1] = vu / RN
    Fpp[1, 2] = -vn / RN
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
    return Fpp, dwie_dp, dwen_dp, dwen_dv


@jit
def system_matrix(xc, accel, T_a, T_g, le, n):
    """F (n, n) at the INS core state xc (16: q, v, lat/lon/h, total accel and gyro biases) for the raw
    specific force ``accel`` (3,); T_a, T_g (3,) [s] the Gauss-Markov time constants."""
    F = np.zeros((n, n))
    C = quat_to_dcm(xc[C_Q:C_Q + 4])
    v = xc[C_V:C_V + 3]
    lat, h = xc[C_P], xc[C_P + 2]
    rn, _ = radii(lat)
    wie, wen = rates(lat, h, v)
    f_n = C @ (accel - xc[C_BA:C_BA + 3])
    Fpp, dwie_dp, dwen_dp, dwen_dv = position_jacobians(lat, h, v)
    eye = np.eye(3)
    put(F, le, POS, POS, Fpp)
    put(F, le, POS, VEL, eye)
    put(F, le, VEL, ATT, skew(f_n))
    put(F, le, VEL, VEL, -skew(2.0 * wie + wen) + skew(v) @ dwen_dv)
    dv_dp = skew(v) @ (2.0 * dwie_dp + dwen_dp)
    # the free-air gradient (the unstable vertical channel) and its latitude dependence
    dv_dp[2, 2] -= (gravity(lat, h + 1.0) - gravity(lat, h - 1.0)) / 2.0
    dv_dp[2, 1] -= (gravity(lat + 1e-6, h) - gravity(lat - 1e-6, h)) / 2e-6 / (rn + h)
    put(F, le, VEL, POS, dv_dp)
    put(F, le, VEL, BA, -C)
    put(F, le, ATT, ATT, -skew(wie + wen))
    put(F, le, ATT, POS, dwie_dp + dwen_dp)
    put(F, le, ATT, VEL, dwen_dv)
    put(F, le, ATT, BG, C)
    a, g = le[BA], le[BG]
    for i in range(3):
        F[a + i, a + i] = -1.0 / T_a[i]
        F[g + i, g + i] = -1.0 / T_g[i]
    if le[BA_RW] >= 0:
        put(F, le, VEL, BA_RW, -C)
        put(F, le, ATT, BG_RW, C)
    return F
