"""Strapdown mechanization in ENU (docs/navigation.md#strapdown-mechanization): the nominal state's ODE and its steps.

dq/dt = q * [0, omega_nb^b] / 2,   omega_nb^b = (gyro - b_g) - C^T (omega_ie^n + omega_en^n)
dv/dt = C (accel - b_a) + g^n - (2 omega_ie^n + omega_en^n) x v
dlat/dt = v_N / (R_N + h), dlon/dt = v_E / ((R_E + h) cos lat), dh/dt = v_U

The IMU holds instantaneous rate and specific force at each stamp; within an
interval they are interpolated linearly. ``rk4_step`` integrates over N sub-steps;
``euler_step`` is the first-order step. Compiled with numba (cached).
"""

from __future__ import annotations

import numpy as np

from gins import earth
from gins.kernels import inline, jit

OMEGA = earth.OMEGA_IE



radii = jit(earth.radii)
gravity = jit(earth.gravity)



# The mechanization's own 16-element vector (its "core", in this order whatever the state layout):
# attitude quaternion (w, x, y, z), velocity ENU [m/s], position (lat, lon [rad], h [m]),
# accelerometer bias [m/s^2], gyro bias [rad/s]; ``process.ins.core`` gathers it from the state.
C_Q, C_V, C_P, C_BA, C_BG, CORE_SIZE = 0, 4, 7, 10, 13, 16

@jit
def quat_to_dcm(q):
    w, x, y, z = q[0], q[1], q[2], q[3]
    C = np.empty((3, 3))
    C[0, 0] = 1 - 2 * (y * y + z * z)
    C[0, 1] = 2 * (x * y - w * z)
    C[0, 2] = 2 * (x * z + w * y)
    C[1, 0] = 2 * (x * y + w * z)
    C[1, 1] = 1 - 2 * (x * x + z * z)
    C[1, 2] = 2 * (y * z - w * x)
    C[2, 0] = 2 * (x * z - w * y)
    C[2, 1] = 2 * (y * z + w * x)
    C[2, 2] = 1 - 2 * (x * x + y * y)
    return C


@jit
def quat_mul(p, q):
    r = np.empty(4)
    r[0] = p[0] * q[0] - p[1] * q[1] - p[2] * q[2] - p[3] * q[3]
    r[1] = p[0] * q[1] + p[1] * q[0] + p[2] * q[3] - p[3] * q[2]
    r[2] = p[0] * q[2] - p[1] * q[3] + p[2] * q[0] + p[3] * q[1]
    r[3] = p[0] * q[3] + p[1] * q[2] - p[2] * q[1] + p[3] * q[0]
    return r


@jit
def rates(lat, h, v):
    """omega_ie^n, omega_en^n [rad/s] in ENU."""
    rn, re = radii(lat)
    wie = np.array([0.0, OMEGA * np.cos(lat), OMEGA * np.sin(lat)])
    wen = np.array([-v[1] / (rn + h), v[0] / (re + h), v[0] * np.tan(lat) / (re + h)])
    return wie, wen


@jit
def coriolis_rate(wie, wen):
    """2 omega_ie^n + omega_en^n [rad/s] in ENU from ``rates``' (wie, wen) of the velocity over the
    ground: the rate whose cross product with v is the Coriolis and transport-rate acceleration of
    the velocity ODE (``derivative_into`` writes the same in scalars, the hot loop's), the home of
    the formula for every other use (the error model, the tilt), which have the rates at hand."""
    k = np.empty(3)
    for i in range(3):   # by element (error_model.lin3)
        k[i] = 2.0 * wie[i] + wen[i]
    return k


@jit
def coriolis(k, v):
    """k x v [m/s^2]: with k = ``coriolis_rate`` the Coriolis and transport-rate acceleration of the
    velocity v (3,) over the ground [m/s], ENU."""
    return np.array([k[1] * v[2] - k[2] * v[1], k[2] * v[0] - k[0] * v[2], k[0] * v[1] - k[1] * v[0]])


@inline
def derivative_into(x, gx, gy, gz, ax, ay, az, out):
    """d(nominal)/dt into ``out`` (16,) for nominal x (16,) and raw IMU rate (gx, gy, gz) [rad/s]
    and specific force (ax, ay, az) [m/s^2]: the ODE of the module docstring in scalars, with no
    array made (the hot loop's step; ``derivative`` is the same as a function)."""
    q0, q1, q2, q3 = x[C_Q], x[C_Q + 1], x[C_Q + 2], x[C_Q + 3]
    ve, vn, vu = x[C_V], x[C_V + 1], x[C_V + 2]
    lat, h = x[C_P], x[C_P + 2]
    # C = quat_to_dcm(q)
    c00 = 1 - 2 * (q2 * q2 + q3 * q3)
    c01 = 2 * (q1 * q2 - q0 * q3)
    c02 = 2 * (q1 * q3 + q0 * q2)
    c10 = 2 * (q1 * q2 + q0 * q3)
    c11 = 1 - 2 * (q1 * q1 + q3 * q3)
    c12 = 2 * (q2 * q3 - q0 * q1)
    c20 = 2 * (q1 * q3 - q0 * q2)
    c21 = 2 * (q2 * q3 + q0 * q1)
    c22 = 1 - 2 * (q1 * q1 + q2 * q2)
    rn, re = radii(lat)
    cl, sl = np.cos(lat), np.sin(lat)
    wie1, wie2 = OMEGA * cl, OMEGA * sl
    wen0, wen1, wen2 = -vn / (rn + h), ve / (re + h), ve * np.tan(lat) / (re + h)
    win0, win1, win2 = 0.0 + wen0, wie1 + wen1, wie2 + wen2
    # w_nb = (gyro - b_g) - C^T w_in
    w0 = (gx - x[C_BG]) - (c00 * win0 + c10 * win1 + c20 * win2)
    w1 = (gy - x[C_BG + 1]) - (c01 * win0 + c11 * win1 + c21 * win2)
    w2 = (gz - x[C_BG + 2]) - (c02 * win0 + c12 * win1 + c22 * win2)
    # dq = q * [0, w_nb] / 2
    out[C_Q] = 0.5 * (-q1 * w0 - q2 * w1 - q3 * w2)
    out[C_Q + 1] = 0.5 * (q0 * w0 + q2 * w2 - q3 * w1)
    out[C_Q + 2] = 0.5 * (q0 * w1 - q1 * w2 + q3 * w0)
    out[C_Q + 3] = 0.5 * (q0 * w2 + q1 * w1 - q2 * w0)
    f0, f1, f2 = ax - x[C_BA], ay - x[C_BA + 1], az - x[C_BA + 2]
    k0, k1, k2 = 2.0 * 0.0 + wen0, 2.0 * wie1 + wen1, 2.0 * wie2 + wen2   # 2 w_ie + w_en
    out[C_V] = (c00 * f0 + c01 * f1 + c02 * f2) - (k1 * vu - k2 * vn)
    out[C_V + 1] = (c10 * f0 + c11 * f1 + c12 * f2) - (k2 * ve - k0 * vu)
    out[C_V + 2] = (c20 * f0 + c21 * f1 + c22 * f2) - gravity(lat, h) - (k0 * vn - k1 * ve)
    out[C_P] = vn / (rn + h)
    out[C_P + 1] = ve / ((re + h) * cl)
    out[C_P + 2] = vu
    for i in range(C_BA, CORE_SIZE):
        out[i] = 0.0


@jit
def derivative(x, gyro, accel):
    """d(nominal)/dt for nominal x (16,) and raw IMU gyro (3,), accel (3,)."""
    out = np.empty(CORE_SIZE)
    derivative_into(x, gyro[0], gyro[1], gyro[2], accel[0], accel[1], accel[2], out)
    return out


@inline
def _normalize(x):
    n = np.sqrt(x[C_Q] ** 2 + x[C_Q + 1] ** 2 + x[C_Q + 2] ** 2 + x[C_Q + 3] ** 2)
    for i in range(C_Q, C_Q + 4):
        x[i] /= n
    return x


WORK_ROWS = 5   # rows of the step's workspace: k1..k4 and the trial state


@jit
def _deriv_at(x, g0, a0, g1, a1, s, out):
    """``derivative_into`` with the IMU linearly interpolated at fraction s of the interval."""
    derivative_into(x, g0[0] + s * (g1[0] - g0[0]), g0[1] + s * (g1[1] - g0[1]), g0[2] + s * (g1[2] - g0[2]),
                    a0[0] + s * (a1[0] - a0[0]), a0[1] + s * (a1[1] - a0[1]), a0[2] + s * (a1[2] - a0[2]), out)


@inline
def rk4_into(x, g0, a0, g1, a1, dt, n_sub, work):
    """RK4 over [0, dt] in n_sub sub-steps, IMU interpolated linearly from (g0, a0) to (g1, a1):
    x (16,) is advanced in place; ``work`` (WORK_ROWS, 16) is scratch."""
    h = dt / n_sub
    k1, k2, k3, k4, xt = work[0], work[1], work[2], work[3], work[4]
    for k in range(n_sub):
        _deriv_at(x, g0, a0, g1, a1, k / n_sub, k1)
        for i in range(CORE_SIZE):
            xt[i] = x[i] + 0.5 * h * k1[i]
        _deriv_at(xt, g0, a0, g1, a1, (k + 0.5) / n_sub, k2)
        for i in range(CORE_SIZE):
            xt[i] = x[i] + 0.5 * h * k2[i]
        _deriv_at(xt, g0, a0, g1, a1, (k + 0.5) / n_sub, k3)
        for i in range(CORE_SIZE):
            xt[i] = x[i] + h * k3[i]
        _deriv_at(xt, g0, a0, g1, a1, (k + 1.0) / n_sub, k4)
        for i in range(CORE_SIZE):
            x[i] = x[i] + h / 6.0 * (k1[i] + 2 * k2[i] + 2 * k3[i] + k4[i])
        _normalize(x)


@inline
def euler_into(x, g0, a0, g1, a1, dt, n_sub, work):
    """First-order (Euler) step with the IMU at the start of each sub-step, x advanced in place."""
    h = dt / n_sub
    k1 = work[0]
    for k in range(n_sub):
        _deriv_at(x, g0, a0, g1, a1, k / n_sub, k1)
        for i in range(CORE_SIZE):
            x[i] = x[i] + h * k1[i]
        _normalize(x)


@jit
def rk4_step(x, g0, a0, g1, a1, dt, n_sub):
    """RK4 over [0, dt] in n_sub sub-steps, IMU interpolated linearly from (g0, a0) to (g1, a1)."""
    x = x.copy()
    rk4_into(x, g0, a0, g1, a1, dt, n_sub, np.empty((WORK_ROWS, CORE_SIZE)))
    return x


@jit
def euler_step(x, g0, a0, g1, a1, dt, n_sub):
    """First-order (Euler) step with the IMU at the start of each sub-step."""
    x = x.copy()
    euler_into(x, g0, a0, g1, a1, dt, n_sub, np.empty((WORK_ROWS, CORE_SIZE)))
    return x


@jit
def integrate(x0, t, gyro, accel, n_sub, use_rk4, hold_h):
    """Free inertial integration over all IMU samples; returns the nominal state at each (n, 16).

    hold_h: optional (n,) heights to hold the (unstable) vertical channel to (NaN: free).
    """
    n = len(t)
    out = np.empty((n, 16))
    x = x0.copy()
    out[0] = x
    for k in range(n - 1):
        dt = t[k + 1] - t[k]
        if use_rk4:
            x = rk4_step(x, gyro[k], accel[k], gyro[k + 1], accel[k + 1], dt, n_sub)
        else:
            x = euler_step(x, gyro[k], accel[k], gyro[k + 1], accel[k + 1], dt, n_sub)
        if not np.isnan(hold_h[k + 1]):
            x[C_P + 2] = hold_h[k + 1]
            x[6] = 0.0 if np.isnan(hold_h[k]) else (hold_h[k + 1] - hold_h[k]) / dt
        out[k + 1] = x
    return out
