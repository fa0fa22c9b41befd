"""The filter loop, compiled: propagate, predict, gate, update, feed back.

One loop serves the three filters of DESIGN section 7; they differ only where
the table says:

- ``MODE_EKF_RK4``: closed loop, RK4 nominal prediction, RK4 continuous-discrete covariance;
- ``MODE_EKF``: closed loop, first-order (Euler) nominal step, Phi = I + F dt;
- ``MODE_KF_RK4``: open loop (the INS runs free), the error state is propagated
  and updated linearized about it; the output is the INS corrected by the
  estimated errors (eqs. 38-43). RK4 prediction and covariance as ekf-rk4.

Measurement kinds: 0 magnetic heading, given as the calibrated field in the body
frame (3) [T] and tilt-compensated with the filter's own pitch and roll (the
Jacobian carries that dependence); 1 specific force at rest (3) [m/s^2]; 2 DR
velocity (3) [m/s]; 3 height [m]. Innovations are predicted minus measured.
"""

from __future__ import annotations

import numba
import numpy as np

from gins.nav.error_model import skew, system_matrix
from gins.nav.measurements import euler_jacobian, euler_of
from gins.nav.mechanization import _imu_at, euler_step, gravity, quat_mul, quat_to_dcm, radii, rk4_step

MODE_EKF_RK4, MODE_EKF, MODE_KF_RK4 = 0, 1, 2
HEADING, GRAVITY, DR_VELOCITY, HEIGHT = 0, 1, 2, 3

jit = numba.njit(cache=True, fastmath=False, nogil=True)


@jit
def _noise_matrix(x, q_psd, n):
    """G Q G^T: white noise of the gyro and accelerometer rotated to nav; bias driving noise."""
    C = quat_to_dcm(x[0:4])
    Qc = np.zeros((n, n))
    Qa = np.diag(q_psd[3:6])
    Qg = np.diag(q_psd[6:9])
    Qc[3:6, 3:6] = C @ Qa @ C.T
    Qc[6:9, 6:9] = C @ Qg @ C.T
    for i in range(9, n):
        Qc[i, i] = q_psd[i]
    return Qc


@jit
def _riccati(P, F, Qc):
    return F @ P + P @ F.T + Qc


@jit
def _propagate_cov(P, dx, F, Qc, dt, mode):
    if mode == MODE_EKF:
        Phi = np.eye(P.shape[0]) + F * dt
        P = Phi @ P @ Phi.T + Qc * dt
        dx = Phi @ dx
    else:
        k1 = _riccati(P, F, Qc)
        k2 = _riccati(P + 0.5 * dt * k1, F, Qc)
        k3 = _riccati(P + 0.5 * dt * k2, F, Qc)
        k4 = _riccati(P + dt * k3, F, Qc)
        P = P + dt / 6.0 * (k1 + 2 * k2 + 2 * k3 + k4)
        d1 = F @ dx
        d2 = F @ (dx + 0.5 * dt * d1)
        d3 = F @ (dx + 0.5 * dt * d2)
        d4 = F @ (dx + dt * d3)
        dx = dx + dt / 6.0 * (d1 + 2 * d2 + 2 * d3 + d4)
    return 0.5 * (P + P.T), dx


@jit
def _feedback(x, dx, n):
    """x_true = x_est (-) dx: apply the estimated errors to the nominal state."""
    rn, re = radii(x[7])
    h = x[9]
    x[7] -= dx[1] / (rn + h)
    x[8] -= dx[0] / ((re + h) * np.cos(x[7]))
    x[9] -= dx[2]
    x[4:7] -= dx[3:6]
    phi = dx[6:9]
    ang = np.sqrt(phi[0] ** 2 + phi[1] ** 2 + phi[2] ** 2)
    dq = np.array([1.0, 0.0, 0.0, 0.0])
    if ang > 0:
        s = np.sin(ang / 2) / ang
        dq = np.array([np.cos(ang / 2), s * phi[0], s * phi[1], s * phi[2]])
    q = quat_mul(dq, x[0:4])  # C_true = R(phi) C_est
    x[0:4] = q / np.sqrt(np.sum(q * q))
    x[10:13] -= dx[9:12]
    x[13:16] -= dx[12:15]
    if n == 21:
        x[10:13] -= dx[15:18]
        x[13:16] -= dx[18:21]
    return x


@jit
def _mag_heading(m_b, pitch, roll, decl):
    """atan2 of the levelled field + declination: DESIGN section 1."""
    cr, sr = np.cos(roll), np.sin(roll)
    cp, sp = np.cos(pitch), np.sin(pitch)
    # Rx(roll) m
    y1 = cr * m_b[1] - sr * m_b[2]
    z1 = sr * m_b[1] + cr * m_b[2]
    # Ry(-pitch)
    xh = cp * m_b[0] - sp * z1
    return np.arctan2(y1, xh) + decl


@jit
def _measure(x, dx, kind, z, n, decl):
    """Innovation (predicted - measured) and H for one measurement; (y, H, dim)."""
    C = quat_to_dcm(x[0:4])
    H = np.zeros((3, n))
    y = np.zeros(3)
    if kind == HEADING:
        psi, th, ph = euler_of(C)
        J = euler_jacobian(C)
        e = 1e-6
        psi_m = _mag_heading(z, th, ph, decl)
        dth = (_mag_heading(z, th + e, ph, decl) - _mag_heading(z, th - e, ph, decl)) / (2 * e)
        dph = (_mag_heading(z, th, ph + e, decl) - _mag_heading(z, th, ph - e, decl)) / (2 * e)
        H[0, 6:9] = J[0] - dth * J[1] - dph * J[2]
        d = psi - psi_m
        y[0] = (d + np.pi) % (2 * np.pi) - np.pi
        dim = 1
    elif kind == GRAVITY:
        g_up = np.array([0.0, 0.0, gravity(x[7], x[9])])
        y[:] = z - x[10:13] - C.T @ g_up
        H[:, 6:9] = C.T @ skew(g_up)
        for i in range(3):
            H[i, 9 + i] = -1.0
            if n == 21:
                H[i, 15 + i] = -1.0
        dim = 3
    elif kind == DR_VELOCITY:
        y[:] = x[4:7] - z
        for i in range(3):
            H[i, 3 + i] = 1.0
        dim = 3
    else:
        y[0] = x[9] - z[0]
        H[0, 2] = 1.0
        dim = 1
    y[:dim] -= H[:dim] @ dx
    return y, H, dim


@jit
def _inv_small(S, dim):
    return np.linalg.inv(S[:dim, :dim])


@jit
def run(t, gyro, accel, t_m, kind_m, z_m, R_m, x0, P0, q_psd, T_a, T_g, mode, n_sub, cov_dt, gates,
        n_states, keep_cov, decl):
    """The filter over all IMU samples and measurements (both sorted by time).

    Returns (states (n, 16) corrected, P diagonals (n, n_states), nis (m,), accepted (m,) int8,
    covariances of the 9 navigation states (n, 9, 9) if keep_cov else (1, 9, 9)).
    """
    n = len(t)
    m = len(t_m)
    ns = n_states
    out = np.empty((n, 16))
    pdiag = np.empty((n, ns))
    covs = np.zeros((n if keep_cov else 1, 9, 9))
    nis = np.full(m, np.nan)
    acc = np.full(m, -1, dtype=np.int8)
    x = x0.copy()
    P = P0.copy()
    dx = np.zeros(ns)
    use_rk4 = mode != MODE_EKF
    closed = mode != MODE_KF_RK4
    j = 0
    acc_dt = 0.0
    x_cov = x.copy()
    a_cov = accel[0].copy()

    # epoch 0
    out[0] = x
    for i in range(ns):
        pdiag[0, i] = P[i, i]
    if keep_cov:
        covs[0] = P[:9, :9]
    while j < m and t_m[j] <= t[0]:
        j += 1  # before the first IMU sample: nothing to predict from
    for k in range(n - 1):
        # the IMU is interpolated linearly between samples: the curvature it misses (second
        # difference over 12, per interval) is added to the covariance as model noise; it
        # matters at the paper's 1 s sample time in turns, and vanishes at 100 Hz
        if 0 < k < n - 1:
            dtk = t[k + 1] - t[k]
            d2g = gyro[k + 1] - 2.0 * gyro[k] + gyro[k - 1]
            d2a = accel[k + 1] - 2.0 * accel[k] + accel[k - 1]
            eg = (d2g[0] ** 2 + d2g[1] ** 2 + d2g[2] ** 2) * (dtk / 12.0) ** 2 / 3.0
            ea = (d2a[0] ** 2 + d2a[1] ** 2 + d2a[2] ** 2) * (dtk / 12.0) ** 2 / 3.0
            for i in range(3):
                P[6 + i, 6 + i] += eg
                P[3 + i, 3 + i] += ea
        ta = t[k]
        ga = gyro[k].copy()
        aa = accel[k].copy()
        t_end = t[k + 1]
        span = t_end - t[k]
        while True:
            if j < m and t_m[j] <= t_end:
                tb = t_m[j]
            else:
                tb = t_end
            dt = tb - ta
            fb = (tb - t[k]) / span if span > 0 else 1.0
            gb, ab = _imu_at(gyro[k], accel[k], gyro[k + 1], accel[k + 1], fb)
            if dt > 0:
                if use_rk4:
                    x = rk4_step(x, ga, aa, gb, ab, dt, n_sub)
                else:
                    x = euler_step(x, ga, aa, gb, ab, dt, n_sub)
                acc_dt += dt
            is_meas = j < m and t_m[j] <= t_end
            if acc_dt > 0 and (acc_dt >= cov_dt or is_meas):
                F = system_matrix(x_cov, a_cov, T_a, T_g, ns)
                Qc = _noise_matrix(x_cov, q_psd, ns)
                P, dx = _propagate_cov(P, dx, F, Qc, acc_dt, mode)
                acc_dt = 0.0
                x_cov = x.copy()
                a_cov = ab.copy()
            if not is_meas:
                break
            # --- update with measurement j
            y, H, dim = _measure(x, dx, kind_m[j], z_m[j], ns, decl)
            Hd = H[:dim]
            S = Hd @ P @ Hd.T + np.ascontiguousarray(R_m[j, :dim, :dim])
            Si = _inv_small(S, dim)
            v = y[:dim]
            nis[j] = v @ Si @ v
            if nis[j] <= gates[dim - 1]:
                K = P @ Hd.T @ Si
                IKH = np.eye(ns) - K @ Hd
                Rj = np.ascontiguousarray(R_m[j, :dim, :dim])
                P = IKH @ P @ IKH.T + K @ Rj @ K.T
                P = 0.5 * (P + P.T)
                dx = dx + K @ v
                acc[j] = 1
                if closed:
                    x = _feedback(x, dx, ns)
                    dx[:] = 0.0
                    x_cov = x.copy()
            else:
                acc[j] = 0
            j += 1
            ta, ga, aa = tb, gb, ab
        if closed:
            out[k + 1] = x
        else:
            out[k + 1] = _feedback(x.copy(), dx, ns)
        for i in range(ns):
            pdiag[k + 1, i] = P[i, i]
        if keep_cov:
            covs[k + 1] = P[:9, :9]
    return out, pdiag, nis, acc, covs
