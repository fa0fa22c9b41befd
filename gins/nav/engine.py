"""The filter loop, compiled: propagate -> predict -> gate -> update -> feed back.

One loop serves the three filters of DESIGN section 7; they differ only where the table says:

- ``MODE_EKF_RK4``: closed loop, RK4 nominal prediction, RK4 continuous-discrete covariance;
- ``MODE_EKF``: closed loop, first-order (Euler) nominal step, Phi = I + F dt;
- ``MODE_KF_RK4``: open loop (the INS runs free); the error state is propagated and updated
  linearized about it, and the output is the INS corrected by the estimated errors (eqs. 38-43).

The process model (``gins.nav.process.ins``) propagates the nominal state over each input
interval; the measurement models (``gins.nav.measurements``) give innovations and Jacobians.
Errors are estimated minus true; innovations are predicted minus measured.
"""

from __future__ import annotations

import numba
import numpy as np

from gins.nav.measurements import innovation
from gins.nav.process import ins
from gins.nav.state import ATT, VEL

MODE_EKF_RK4, MODE_EKF, MODE_KF_RK4 = 0, 1, 2

jit = numba.njit(cache=True, fastmath=False, nogil=True)


@jit
def _riccati(P, F, Qc):
    return F @ P + P @ F.T + Qc


@jit
def predict(P, dx, F, Qc, dt, mode):
    """Covariance and error-mean prediction over dt: RK4 of dP/dt = FP + PF^T + GQG^T, or Phi = I + F dt."""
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
def interpolation_noise(P, le, gyro, accel, t, k):
    """The IMU is interpolated linearly between samples: the curvature it misses (second difference
    over 12, per interval) enters the covariance as model noise; it matters at the paper's 1 s
    sample time in turns and vanishes at 100 Hz."""
    dtk = t[k + 1] - t[k]
    d2g = gyro[k + 1] - 2.0 * gyro[k] + gyro[k - 1]
    d2a = accel[k + 1] - 2.0 * accel[k] + accel[k - 1]
    eg = (d2g[0] ** 2 + d2g[1] ** 2 + d2g[2] ** 2) * (dtk / 12.0) ** 2 / 3.0
    ea = (d2a[0] ** 2 + d2a[1] ** 2 + d2a[2] ** 2) * (dtk / 12.0) ** 2 / 3.0
    a, v = le[ATT], le[VEL]
    for i in range(3):
        P[a + i, a + i] += eg
        P[v + i, v + i] += ea


@jit
def update(P, dx, y, H, dim, R, gate):
    """Gate the innovation by its NIS; if accepted, the Kalman update (Joseph form).

    Returns (P, dx, nis, accepted)."""
    Hd = H[:dim]
    S = Hd @ P @ Hd.T + R
    Si = np.linalg.inv(S)
    v = y[:dim]
    nis = v @ Si @ v
    if nis > gate:
        return P, dx, nis, False
    K = P @ Hd.T @ Si
    IKH = np.eye(P.shape[0]) - K @ Hd
    P = IKH @ P @ IKH.T + K @ R @ K.T
    return 0.5 * (P + P.T), dx + K @ v, nis, True


@jit
def run(t, gyro, accel, t_m, kind_m, z_m, R_m, x0, P0, q_psd, T_a, T_g, ln, le, mode, n_sub, cov_dt, gates,
        keep_cov, mp):
    """The filter over all IMU samples and measurements (both sorted by time).

    Returns (nominal states (n, n_nom) corrected, P diagonals (n, n_err), nis (m,), accepted (m,) int8,
    covariances (n, n_err, n_err) if keep_cov else (1, n_err, n_err)).
    """
    n = len(t)
    m = len(t_m)
    ns = len(P0)
    out = np.empty((n, len(x0)))
    pdiag = np.empty((n, ns))
    covs = np.zeros((n if keep_cov else 1, ns, ns))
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

    out[0] = x
    for i in range(ns):
        pdiag[0, i] = P[i, i]
    if keep_cov:
        covs[0] = P
    while j < m and t_m[j] <= t[0]:
        j += 1  # before the first IMU sample: nothing to predict from
    for k in range(n - 1):
        if 0 < k < n - 1:
            interpolation_noise(P, le, gyro, accel, t, k)
        ta = t[k]
        ga = gyro[k].copy()
        aa = accel[k].copy()
        t_end = t[k + 1]
        span = t_end - t[k]
        while True:
            # --- propagate the nominal state to the next measurement or the interval's end
            tb = t_m[j] if (j < m and t_m[j] <= t_end) else t_end
            dt = tb - ta
            fb = (tb - t[k]) / span if span > 0 else 1.0
            gb = gyro[k] + fb * (gyro[k + 1] - gyro[k])
            ab = accel[k] + fb * (accel[k + 1] - accel[k])
            if dt > 0:
                x = ins.propagate(x, ln, ga, aa, gb, ab, dt, n_sub, use_rk4)
                acc_dt += dt
            is_meas = j < m and t_m[j] <= t_end
            # --- predict the covariance (every cov_dt, and at each measurement)
            if acc_dt > 0 and (acc_dt >= cov_dt or is_meas):
                F = ins.system(x_cov, ln, le, a_cov, T_a, T_g, ns)
                Qc = ins.noise(x_cov, ln, le, q_psd, ns)
                P, dx = predict(P, dx, F, Qc, acc_dt, mode)
                acc_dt = 0.0
                x_cov = x.copy()
                a_cov = ab.copy()
            if not is_meas:
                break
            # --- gate and update with measurement j, then feed back
            y, H, dim = innovation(kind_m[j], x, dx, ln, le, ns, z_m[j], mp)
            y[:dim] -= H[:dim] @ dx
            Rj = np.ascontiguousarray(R_m[j, :dim, :dim])
            P, dx, nis[j], ok = update(P, dx, y, H, dim, Rj, gates[dim - 1])
            acc[j] = 1 if ok else 0
            if ok and closed:
                x = ins.inject(x, dx, ln, le)
                dx[:] = 0.0
                x_cov = x.copy()
            j += 1
            ta, ga, aa = tb, gb, ab
        out[k + 1] = x if closed else ins.inject(x.copy(), dx, ln, le)
        for i in range(ns):
            pdiag[k + 1, i] = P[i, i]
        if keep_cov:
            covs[k + 1] = P
    return out, pdiag, nis, acc, covs
