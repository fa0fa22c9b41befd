"""Strapdown mechanization in ENU (DESIGN section 7): the nominal state's ODE and its steps.

dq/dt = q * [0, omega_nb^b] / 2,   omega_nb^b = (gyro - b_g) - C^T (omega_ie^n + omega_en^n)
dv/dt = C (accel - b_a) + g^n - (2 omega_ie^n + omega_en^n) x v
dlat/dt = v_N / (R_N + h), dlon/dt = v_E / ((R_E + h) cos lat), dh/dt = v_U

The IMU holds instantaneous rate and specific force at each stamp; within an
interval they are interpolated linearly. ``rk4_step`` integrates over N sub-steps;
``euler_step`` is the first-order step. Compiled with numba (cached).
"""

from __future__ import annotations

import numba
import numpy as np

from gins import earth

OMEGA = earth.OMEGA_IE

jit = numba.njit(cache=True, fastmath=False, nogil=True)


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
def derivative(x, gyro, accel):
    """d(nominal)/dt for nominal x (16,) and raw IMU gyro (3,), accel (3,)."""
    q = x[C_Q:C_Q + 4]
    v = x[C_V:C_V + 3]
    lat, h = x[C_P], x[C_P + 2]
    C = quat_to_dcm(q)
    wie, wen = rates(lat, h, v)
    w_ib = gyro - x[C_BG:C_BG + 3]
    f_b = accel - x[C_BA:C_BA + 3]
    w_in = wie + wen
    w_nb = w_ib - C.T @ w_in
    dq = 0.5 * quat_mul(q, np.array([0.0, w_nb[0], w_nb[1], w_nb[2]]))
    g = np.array([0.0, 0.0, -gravity(lat, h)])
    cor = 2.0 * wie + wen
    dv = C @ f_b + g - np.cross(cor, v)
    rn, re = radii(lat)
    out = np.zeros(CORE_SIZE)
    out[C_Q:C_Q + 4] = dq
    out[C_V:C_V + 3] = dv
    out[C_P] = v[1] / (rn + h)
    out[C_P + 1] = v[0] / ((re + h) * np.cos(lat))
    out[C_P + 2] = v[2]
    return out


@jit
def _normalize(x):
    n = np.sqrt(x[C_Q] ** 2 + x[C_Q + 1] ** 2 + x[C_Q + 2] ** 2 + x[C_Q + 3] ** 2)
    x[C_Q:C_Q + 4] /= n
    return x


@jit
def _imu_at(g0, a0, g1, a1, s):
    """The IMU linearly interpolated at fraction s of the interval."""
    return g0 + s * (g1 - g0), a0 + s * (a1 - a0)


@jit
def rk4_step(x, g0, a0, g1, a1, dt, n_sub):
    """RK4 over [0, dt] in n_sub sub-steps, IMU interpolated linearly from (g0, a0) to (g1, a1)."""
    h = dt / n_sub
    for k in range(n_sub):
        gs, as_ = _imu_at(g0, a0, g1, a1, k / n_sub)
        gm, am = _imu_at(g0, a0, g1, a1, (k + 0.5) / n_sub)
        ge, ae = _imu_at(g0, a0, g1, a1, (k + 1.0) / n_sub)
        k1 = derivative(x, gs, as_)
        k2 = derivative(x + 0.5 * h * k1, gm, am)
        k3 = derivative(x + 0.5 * h * k2, gm, am)
        k4 = derivative(x + h * k3, ge, ae)
        x = x + h / 6.0 * (k1 + 2 * k2 + 2 * k3 + k4)
        x = _normalize(x)
    return x


@jit
def euler_step(x, g0, a0, g1, a1, dt, n_sub):
    """First-order (Euler) step with the IMU at the start of each sub-step."""
    h = dt / n_sub
    for k in range(n_sub):
        gs, as_ = _imu_at(g0, a0, g1, a1, k / n_sub)
        x = x + h * derivative(x, gs, as_)
        x = _normalize(x)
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
