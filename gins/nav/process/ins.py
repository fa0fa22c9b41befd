"""The strapdown INS as a process model (docs/navigation.md#strapdown-mechanization), on the named state blocks.

Inputs are IMU samples (rate [rad/s] and specific force [m/s^2], FLU), linearly
interpolated within an interval. The nominal state holds q_b^n, v^n, (lat, lon, h),
the biases and any optional blocks (current, speed scale). The Gauss-Markov bias parts (BA, BG)
decay with their time constants T, nominal and error alike (T = inf: a random walk); every
other block is held constant and its error is a random walk (``q_psd``).
"""

from __future__ import annotations

import numpy as np

from gins.kernels import inline, jit
from gins.nav.error_model import system_matrix
from gins.nav.mechanization import (
    C_BA,
    C_BG,
    C_P,
    C_Q,
    C_V,
    CORE_SIZE,
    WORK_ROWS,
    euler_into,
    quat_mul,
    quat_to_dcm,
    rk4_into,
)
from gins.nav.process.position import correct_position
from gins.nav.state import ATT, BA, BA_RW, BG, BG_RW, ERR_DIM, POS, VEL


@inline
def core(x, ln):
    """The INS core vector (16): q, v, lat/lon/h, total accelerometer and gyro biases."""
    xc = np.empty(CORE_SIZE)
    core_into(x, ln, xc)
    return xc


@inline
def core_into(x, ln, xc):
    """``core`` written into xc (16,)."""
    # element loops, not slice assignments: numba compiles a slice assignment's shape check with
    # its formatted error message, seconds of first-run compile time per kernel that holds one
    for i in range(4):
        xc[C_Q + i] = x[ln[ATT] + i]
    for i in range(3):
        xc[C_V + i] = x[ln[VEL] + i]
        xc[C_P + i] = x[ln[POS] + i]
        xc[C_BA + i] = x[ln[BA] + i]
        xc[C_BG + i] = x[ln[BG] + i]
    if ln[BA_RW] >= 0:
        for i in range(3):
            xc[C_BA + i] += x[ln[BA_RW] + i]
            xc[C_BG + i] += x[ln[BG_RW] + i]


@jit
def workspace() -> np.ndarray:
    """The scratch ``propagate_into`` needs (one per loop, reused at every step)."""
    return np.empty((WORK_ROWS + 1, CORE_SIZE))


@inline
def _plain(ln) -> bool:
    """The INS core sits first in the state, in its own order (state.ins_layout) and without
    random-walk bias parts: the first 16 elements are the core as they are."""
    return ln[BA_RW] < 0 and ln[ATT] == C_Q and ln[VEL] == C_V and ln[POS] == C_P and ln[BA] == C_BA \
        and ln[BG] == C_BG


@jit
def propagate_into(x, ln, g0, a0, g1, a1, dt, n_sub, use_rk4, T_a, T_g, work):
    """The nominal state x advanced in place over dt [s], the IMU going linearly from (g0, a0) to
    (g1, a1); ``work`` from ``workspace``. As ``propagate``, without making an array."""
    plain = _plain(ln)
    if plain:
        xc = x[:CORE_SIZE]
    else:
        xc = work[WORK_ROWS]
        core_into(x, ln, xc)
    if use_rk4:
        rk4_into(xc, g0, a0, g1, a1, dt, n_sub, work)
    else:
        euler_into(xc, g0, a0, g1, a1, dt, n_sub, work)
    if not plain:
        for i in range(4):
            x[ln[ATT] + i] = xc[C_Q + i]
        for i in range(3):
            x[ln[VEL] + i] = xc[C_V + i]
            x[ln[POS] + i] = xc[C_P + i]
    decay_biases(x, ln, T_a, T_g, dt)


@jit
def propagate(x, ln, g0, a0, g1, a1, dt, n_sub, use_rk4, T_a, T_g):
    """The nominal state after dt [s], the IMU going linearly from (g0, a0) to (g1, a1).

    The Gauss-Markov bias blocks BA, BG decay as their error model says (``decay_biases``);
    every other block is held constant."""
    propagate_into(x, ln, g0, a0, g1, a1, dt, n_sub, use_rk4, T_a, T_g, workspace())
    return x


@inline
def decay_biases(x, ln, T_a, T_g, dt):
    """The nominal Gauss-Markov biases after dt [s]: b e^(-dt/T) per axis, the expected value of
    a first-order Gauss-Markov process, so that the nominal and its error (F = -1/T,
    ``error_model``) decay alike. T = inf (the 15-state bias, a random walk) holds it."""
    for i in range(3):
        if T_a[i] < np.inf:   # T = inf: exp(-0) = 1
            x[ln[BA] + i] *= np.exp(-dt / T_a[i])
        if T_g[i] < np.inf:
            x[ln[BG] + i] *= np.exp(-dt / T_g[i])


@jit
def system(x, ln, le, accel, T_a, T_g, n):
    """F (n, n) of the error state at nominal x for the raw specific force ``accel``."""
    return system_matrix(core(x, ln), accel, T_a, T_g, le, n)


@jit
def noise(x, ln, le, q_psd, n):
    """G Q G^T: the velocity and attitude white noises rotated to nav, the other blocks' driving noise."""
    Qc = np.zeros((n, n))
    noise_into(x, ln, le, q_psd, Qc)
    return Qc


@jit
def noise_into(x, ln, le, q_psd, Qc):
    """``noise`` written into Qc (n, n), zero outside its blocks; the rotated blocks C diag(q) C^T
    are summed in one order for (i, j) and (j, i), so that Qc is exactly symmetric."""
    C = quat_to_dcm(x[ln[ATT]:ln[ATT] + 4])
    n = len(q_psd)
    for i in range(n):
        Qc[i, i] = q_psd[i]
    for b in (VEL, ATT):
        o = le[b]
        for i in range(3):
            for j in range(i, 3):
                v = C[i, 0] * q_psd[o] * C[j, 0] + C[i, 1] * q_psd[o + 1] * C[j, 1] \
                    + C[i, 2] * q_psd[o + 2] * C[j, 2]
                Qc[o + i, o + j] = v
                Qc[o + j, o + i] = v


@jit
def inject(x, dx, ln, le):
    """x_true = x_est (-) dx: every block of the error estimate applied to the nominal state."""
    correct_position(x, ln[POS], dx, le[POS])
    for i in range(3):   # by element, as in ``core_into``
        x[ln[VEL] + i] -= dx[le[VEL] + i]
    phi = dx[le[ATT]:le[ATT] + 3]
    ang = np.sqrt(phi[0] ** 2 + phi[1] ** 2 + phi[2] ** 2)
    dq = np.array([1.0, 0.0, 0.0, 0.0])
    if ang > 0:
        s = np.sin(ang / 2) / ang
        dq = np.array([np.cos(ang / 2), s * phi[0], s * phi[1], s * phi[2]])
    a = ln[ATT]
    q = quat_mul(dq, x[a:a + 4])  # C_true = R(phi) C_est
    qn = np.sqrt(np.sum(q * q))
    for i in range(4):
        x[a + i] = q[i] / qn
    for b in range(len(ln)):
        if b != POS and b != VEL and b != ATT and ln[b] >= 0:
            d = le[b]
            k = ERR_DIM[b]
            for i in range(k):
                x[ln[b] + i] -= dx[d + i]
    return x
