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

import numpy as np

from gins.kernels import inline, jit
from gins.nav.mechanization import C_BA, C_P, C_Q, C_V, OMEGA, coriolis_rate, gravity, quat_to_dcm, radii, rates
from gins.nav.small import matmul, matvec
from gins.nav.state import ATT, BA, BA_RW, BG, BG_RW, POS, VEL


@jit
def skew(v):
    return np.array([[0.0, -v[2], v[1]], [v[2], 0.0, -v[0]], [-v[1], v[0], 0.0]])


@jit
def put(M, r, c, block):
    """Write a 3x3 ``block`` into M at rows r.., columns c.. (the error-state offsets ``le[row]``,
    ``le[col]``: taken as run-time integers, so that one compiled ``put`` serves every block)."""
    for i in range(3):
        for j in range(3):
            M[r + i, c + j] = block[i, j]


@jit
def lin3(a, A, b, B):
    """a A + b B for 3x3 A, B, by element: numba compiles each array expression into a broadcasting
    loop of its own (first-run compile time); with a, b of +-1 and 2 the same numbers as the
    expression."""
    out = np.empty((3, 3))
    for i in range(3):
        for j in range(3):
            out[i, j] = a * A[i, j] + b * B[i, j]
    return out


@jit
def neg3(A):
    """-A for a 3x3 A, by element (``lin3``)."""
    out = np.empty((3, 3))
    for i in range(3):
        for j in range(3):
            out[i, j] = -A[i, j]
    return out


@inline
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


@inline
def system_matrix(xc, accel, T_a, T_g, le, n):
    """F (n, n) at the INS core state xc (16: q, v, lat/lon/h, total accel and gyro biases) for the raw
    specific force ``accel`` (3,); T_a, T_g (3,) [s] the Gauss-Markov time constants."""
    F = np.zeros((n, n))
    C = quat_to_dcm(xc[C_Q:C_Q + 4])
    v = xc[C_V:C_V + 3]
    lat, h = xc[C_P], xc[C_P + 2]
    rn, _ = radii(lat)
    wie, wen = rates(lat, h, v)
    f_b = np.empty(3)
    w2 = coriolis_rate(wie, wen)   # 2 w_ie + w_en
    w1 = np.empty(3)   # w_ie + w_en
    for i in range(3):   # by element, as ``lin3``
        f_b[i] = accel[i] - xc[C_BA + i]
        w1[i] = wie[i] + wen[i]
    f_n = matvec(C, f_b)
    Fpp, dwie_dp, dwen_dp, dwen_dv = position_jacobians(lat, h, v)
    eye = np.eye(3)
    sv = skew(v)
    put(F, le[POS], le[POS], Fpp)
    put(F, le[POS], le[VEL], eye)
    put(F, le[VEL], le[ATT], skew(f_n))
    put(F, le[VEL], le[VEL], lin3(-1.0, skew(w2), 1.0, matmul(sv, dwen_dv)))
    dv_dp = matmul(sv, lin3(2.0, dwie_dp, 1.0, dwen_dp))
    # the free-air gradient (the unstable vertical channel) and its latitude dependence
    dv_dp[2, 2] -= (gravity(lat, h + 1.0) - gravity(lat, h - 1.0)) / 2.0
    dv_dp[2, 1] -= (gravity(lat + 1e-6, h) - gravity(lat - 1e-6, h)) / 2e-6 / (rn + h)
    put(F, le[VEL], le[POS], dv_dp)
    mC = neg3(C)
    put(F, le[VEL], le[BA], mC)
    put(F, le[ATT], le[ATT], neg3(skew(w1)))
    put(F, le[ATT], le[POS], lin3(1.0, dwie_dp, 1.0, dwen_dp))
    put(F, le[ATT], le[VEL], dwen_dv)
    put(F, le[ATT], le[BG], C)
    a, g = le[BA], le[BG]
    for i in range(3):
        F[a + i, a + i] = -1.0 / T_a[i]
        F[g + i, g + i] = -1.0 / T_g[i]
    if le[BA_RW] >= 0:
        put(F, le[VEL], le[BA_RW], mC)
        put(F, le[ATT], le[BG_RW], C)
    return F
