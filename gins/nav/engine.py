"""The filter loop, compiled: propagate -> predict -> gate -> update -> feed back.

One loop serves the three filters of DESIGN section 7; they differ only where the table says:

- ``MODE_EKF_RK4``: closed loop, RK4 nominal prediction, RK4 continuous-discrete covariance;
- ``MODE_EKF``: closed loop, first-order (Euler) nominal step, Phi = I + F dt;
- ``MODE_KF_RK4``: open loop (the INS runs free); the error state is propagated and updated
  linearized about it, and the output is the INS corrected by the estimated errors (eqs. 38-43).

The process model (``gins.nav.process.ins``) propagates the nominal state over each input
interval; the measurement models (``gins.nav.measurements``) give innovations, Jacobians and
noise. Errors are estimated minus true (``dx = x_est - x_true``, the nominal corrected as
``x (-) dx``). Each innovation y is signed so that y = H dx to first order, and the update is
dx + K y: for heading, depth, GPS and AHRS heading y = h(x) - z, the INS's value minus the
measured one; for the DR velocity the INS velocity minus the speed's velocity over the ground
(along the filter's attitude, plus its current); for tilt y = z - h(x), the measured specific
force minus the INS's (its H is -dh/dx to match).

Gating recovery: after ``recover_after`` rejections in a row of one sensor, the covariance of the
blocks that sensor observes is inflated until its innovation fits, and the measurement is used if
it then passes the gate (counted in ``recoveries``; ``gins.nav.gating.measure_update``): a filter
that has become over-confident is never locked out. The inflation is recorded in the epoch's P-
(process noise of the epoch) so that the smoother's P- and P+ belong together.

For the smoother the loop records, at the initial state and at each aiding epoch (the distinct
measurement times), the covariance before and after the epoch's updates, the transition matrix
from the previous epoch, the nominal state after the updates and the correction fed back.

The loop runs over a log in chunks of IMU samples (``run_chunk``): the filter's state
(``EngineState``) carries over from one chunk to the next, so that memory is bounded by the chunk
and the numbers do not depend on where the log is cut.
"""

from __future__ import annotations

from dataclasses import dataclass

import numba
import numpy as np

from gins.nav.gating import measure_update, record_recovery
from gins.nav.measurements import innovation_of_estimate
from gins.nav.process import ins
from gins.nav.state import ATT, BA, BA_RW, BG, BG_RW, VEL

MODE_EKF_RK4, MODE_EKF, MODE_KF_RK4 = 0, 1, 2
SUMMARY_EXTRA = 15   # covariance summary per epoch: the diagonal, then the ATT block (9), bias sums (6)

jit = numba.njit(cache=True, fastmath=False, nogil=True)


@dataclass(frozen=True)
class EngineModel:
    """The run's constants, as ``run_chunk`` takes them (see there)."""

    q_psd: np.ndarray
    T_a: np.ndarray
    T_g: np.ndarray
    ln: np.ndarray
    le: np.ndarray
    mode: int
    n_sub: int
    cov_dt: float
    gates: np.ndarray
    touch: np.ndarray
    recover_after: int
    mp: np.ndarray
    curvature: bool = True

    def as_tuple(self) -> tuple:
        f = np.ascontiguousarray
        return (f(self.q_psd, dtype=np.float64), f(self.T_a, dtype=np.float64), f(self.T_g, dtype=np.float64),
                f(self.ln, dtype=np.int64), f(self.le, dtype=np.int64), int(self.mode), int(self.n_sub),
                float(self.cov_dt), f(self.gates, dtype=np.float64), f(self.touch, dtype=np.bool_),
                int(self.recover_after), f(self.mp, dtype=np.float64), bool(self.curvature))


@dataclass
class EngineState:
    """The filter between two chunks: what ``run_chunk`` reads and updates in place."""

    x: np.ndarray            # nominal state
    P: np.ndarray            # error covariance
    dx: np.ndarray           # error estimate (zero in the closed loop)
    Phi: np.ndarray          # transition matrix since the last aiding epoch
    x_cov: np.ndarray        # nominal state and specific force at the start of the pending covariance step
    a_cov: np.ndarray
    acc_dt: np.ndarray       # (1,) [s] the pending covariance step's length so far
    rejected: np.ndarray     # (n_kinds,) rejections in a row per measurement kind
    recoveries: np.ndarray   # (n_kinds, 2) recoveries per kind: count, time of the first [s]

    @classmethod
    def initial(cls, x0: np.ndarray, P0: np.ndarray, accel0: np.ndarray, n_kinds: int) -> EngineState:
        """The state at the log's first IMU sample (specific force ``accel0``)."""
        x0 = np.array(x0, dtype=np.float64)
        n = len(P0)
        return cls(x0.copy(), np.array(P0, dtype=np.float64), np.zeros(n), np.eye(n), x0.copy(),
                   np.array(accel0, dtype=np.float64), np.zeros(1), np.zeros(n_kinds, dtype=np.int64),
                   np.zeros((n_kinds, 2)))

    def as_tuple(self) -> tuple:
        return (self.x, self.P, self.dx, self.Phi, self.x_cov, self.a_cov, self.acc_dt, self.rejected,
                self.recoveries)


@jit
def _riccati(P, F, Qc):
    return F @ P + P @ F.T + Qc


@jit
def predict(P, dx, F0, F1, Q0, Q1, dt, mode, want_phi):
    """Covariance, error-mean and (if ``want_phi``) transition-matrix prediction over dt [s].

    RK4 of dP/dt = F P + P F^T + G Q G^T, of d(dx)/dt = F dx and of dPhi/dt = F Phi with F and
    GQG^T re-linearized along the step: (F0, Q0) at its start (k1), their mean at the middle
    (k2, k3), (F1, Q1) at its end (k4) (the mean of the ends is the middle's F to second order
    in dt, RK4's own error order for a step whose F changes linearly). ``MODE_EKF``: the
    paper's first-order step, Phi = I + F0 dt, P = Phi P Phi^T + Q0 dt.
    Returns (P, dx, Phi); Phi is the identity when not wanted."""
    n = P.shape[0]
    if mode == MODE_EKF:
        Phi = np.eye(n) + F0 * dt
        P = Phi @ P @ Phi.T + Q0 * dt
        return 0.5 * (P + P.T), Phi @ dx, Phi
    Fm = 0.5 * (F0 + F1)
    Qm = 0.5 * (Q0 + Q1)
    k1 = _riccati(P, F0, Q0)
    k2 = _riccati(P + 0.5 * dt * k1, Fm, Qm)
    k3 = _riccati(P + 0.5 * dt * k2, Fm, Qm)
    k4 = _riccati(P + dt * k3, F1, Q1)
    P = P + dt / 6.0 * (k1 + 2 * k2 + 2 * k3 + k4)
    if want_phi:
        eye = np.eye(n)
        c2 = Fm @ (eye + 0.5 * dt * F0)
        c3 = Fm @ (eye + 0.5 * dt * c2)
        c4 = F1 @ (eye + dt * c3)
        Phi = eye + dt / 6.0 * (F0 + 2 * c2 + 2 * c3 + c4)
        return 0.5 * (P + P.T), Phi @ dx, Phi
    d1 = F0 @ dx
    d2 = Fm @ (dx + 0.5 * dt * d1)
    d3 = Fm @ (dx + 0.5 * dt * d2)
    d4 = F1 @ (dx + dt * d3)
    return 0.5 * (P + P.T), dx + dt / 6.0 * (d1 + 2 * d2 + 2 * d3 + d4), np.eye(n)


UNIFORM_RATIO = 1.5   # neighbouring IMU intervals further apart than this: no curvature estimate


@jit
def interpolation_noise(P, le, gyro, accel, t, k):
    """The IMU is interpolated linearly between samples: the curvature it misses enters the
    covariance as model noise, for the interval k (t[k] .. t[k+1]). The curvature f'' is the
    second divided difference of samples k-1, k, k+1, ``2 ((f[k+1]-f[k])/h2 - (f[k]-f[k-1])/h1)
    / (h1 + h2)`` (intervals h1, h2: exact for a parabola, any spacing); the straight line
    misses the interval's integral by f'' h2^3 / 12, its norm spread over the three axes as
    variance (attitude from the gyro, velocity from the accelerometer). It matters at the paper's
    1 s sample time in turns and vanishes at 100 Hz. Where the intervals differ by more than
    ``UNIFORM_RATIO`` (a gap, or the interval after one) three samples cannot tell a gap's
    curvature from its neighbour's noise: nothing is added (the gap's process noise, Q dt,
    still grows with its length)."""
    h1 = t[k] - t[k - 1]
    h2 = t[k + 1] - t[k]
    if h1 <= 0.0 or h2 <= 0.0 or max(h1, h2) > UNIFORM_RATIO * min(h1, h2):
        return
    w = 2.0 / (h1 + h2) * h2**3 / 12.0   # the integral's miss per unit of the rate difference change
    d2g = (gyro[k + 1] - gyro[k]) / h2 - (gyro[k] - gyro[k - 1]) / h1
    d2a = (accel[k + 1] - accel[k]) / h2 - (accel[k] - accel[k - 1]) / h1
    eg = (d2g[0] ** 2 + d2g[1] ** 2 + d2g[2] ** 2) * w**2 / 3.0
    ea = (d2a[0] ** 2 + d2a[1] ** 2 + d2a[2] ** 2) * w**2 / 3.0
    a, v = le[ATT], le[VEL]
    for i in range(3):
        P[a + i, a + i] += eg
        P[v + i, v + i] += ea


@jit
def summarize(P, le, row):
    """The covariance as the output needs it: the diagonal, the ATT block, the bias-sum variances."""
    n = P.shape[0]
    for i in range(n):
        row[i] = P[i, i]
    a = le[ATT]
    for i in range(3):
        for j in range(3):
            row[n + 3 * i + j] = P[a + i, a + j]
    for i in range(3):
        ba, bg = le[BA] + i, le[BG] + i
        if le[BA_RW] >= 0:
            ra, rg = le[BA_RW] + i, le[BG_RW] + i
            row[n + 9 + i] = P[ba, ba] + P[ra, ra] + 2 * P[ba, ra]
            row[n + 12 + i] = P[bg, bg] + P[rg, rg] + 2 * P[bg, rg]
        else:
            row[n + 9 + i] = P[ba, ba]
            row[n + 12 + i] = P[bg, bg]


@jit
def run_chunk(t, gyro, accel, g0, k_start, t_m, kind_m, z_m, R_m, model, state, n_epochs, record, keep_cov):
    """The filter over one chunk of IMU intervals and the measurements inside them.

    The chunk holds IMU samples ``t, gyro, accel`` [s, rad/s, m/s^2]; its local sample 0 is the log's
    (valid) sample ``g0``; the intervals ``k_start .. len(t) - 2`` are run (``k_start`` 1 keeps the
    sample before the chunk for the interpolation noise). The measurements ``t_m, kind_m, z_m, R_m``
    are those with ``t[k_start] < t_m <= t[-1]``, in time order: an epoch (measurements of one time)
    never straddles two chunks. ``model`` is the run's constants (``EngineModel.as_tuple``),
    ``state`` the filter's (``EngineState.as_tuple``): its arrays are updated in place, so that
    the next chunk resumes where this one ended, and any cut into chunks gives the same numbers as
    one chunk. At the log's first sample (``g0 + k_start == 0``) the initial state is output and
    recorded too.

    ``model``: q_psd (n,) continuous noise densities, T_a, T_g (3,) Gauss-Markov times [s], ln, le
    the layout's offsets, mode, n_sub, cov_dt [s], gates (n_kinds,) chi-square gates, touch
    (n_kinds, n) the states each kind observes, recover_after, mp the measurement parameters,
    curvature: add the interpolation noise (``interpolation_noise``).
    ``state``: x, P, dx, Phi (from the last aiding epoch), x_cov, a_cov (the linearization point
    of the pending covariance step), acc_dt (1,) [s] (its length so far), rejected (n_kinds,) runs
    of rejections, recoveries (n_kinds, 2) count and time of the first.
    ``n_epochs``: the chunk's aiding epochs (distinct measurement times), recorded for the
    smoother when ``record``.

    Returns (out, cov, nis, acc, innov, covs, hist, dx_out), a row per output epoch (the end of
    each interval run, and the initial state first at the log's start): out (rows, n_nom) nominal
    states (closed loop) or the free INS (open loop); cov (rows, n + 15) the covariance summary;
    nis (m,), acc (m,) int8 (1 used, 0 gated, 2 used after a recovery), innov (m, 3) the
    innovations; covs the full P per row if keep_cov; hist the smoother's records of the chunk's
    epochs (t, k, P-, P+, Phi, x+, dx-, dx+, jump; k the global interval); dx_out (rows, n) the
    open loop's error estimate per row (closed loop: (1, n) zeros).
    """
    q_psd, T_a, T_g, ln, le, mode, n_sub, cov_dt, gates, touch, recover_after, mp, curvature = model
    s_x, s_P, s_dx, s_Phi, s_xcov, s_acov, s_accdt, rejected_run, recoveries = state
    n = len(t)
    m = len(t_m)
    ns = len(s_P)
    at_start = g0 + k_start == 0
    off = 1 if at_start else 0
    rows = n - 1 - k_start + off
    out = np.empty((rows, len(s_x)))
    cov = np.empty((rows, ns + SUMMARY_EXTRA))
    covs = np.zeros((rows if keep_cov else 1, ns, ns))
    nis = np.full(m, np.nan)
    acc = np.full(m, -1, dtype=np.int8)
    innov = np.full((m, 3), np.nan)
    closed = mode != MODE_KF_RK4
    dx_out = np.zeros((1 if closed else rows, ns))
    # smoother records: at the log's start, record 0 is the initial state
    first_rec = 1 if (at_start and record) else 0
    ne = (n_epochs + first_rec) if record else 1
    h_t = np.zeros(ne)
    h_k = np.zeros(ne, dtype=np.int64)
    h_Pm = np.zeros((ne, ns, ns))
    h_Pp = np.zeros((ne, ns, ns))
    h_Phi = np.zeros((ne, ns, ns))
    h_x = np.zeros((ne, len(s_x)))
    h_dxm = np.zeros((ne, ns))
    h_dxp = np.zeros((ne, ns))
    h_jump = np.zeros((ne, ns))
    x = s_x.copy()
    P = s_P.copy()
    dx = s_dx.copy()
    Phi_acc = s_Phi.copy()
    x_cov = s_xcov.copy()
    a_cov = s_acov.copy()
    acc_dt = s_accdt[0]
    use_rk4 = mode != MODE_EKF
    lin_ok = False          # F0, Q0 hold the linearization at (x_cov, a_cov)
    F0 = np.zeros((ns, ns))
    Q0 = np.zeros((ns, ns))
    j = 0
    e = first_rec - 1

    if at_start:
        out[0] = x
        summarize(P, le, cov[0])
        if keep_cov:
            covs[0] = P
        if record:
            h_t[0] = t[0]
            h_Pm[0] = P
            h_Pp[0] = P
            h_Phi[0] = np.eye(ns)
            h_x[0] = x
    for k in range(k_start, n - 1):
        if curvature and g0 + k > 0:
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
                x = ins.propagate(x, ln, ga, aa, gb, ab, dt, n_sub, use_rk4, T_a, T_g)
                acc_dt += dt
            is_meas = j < m and t_m[j] <= t_end
            # --- predict the covariance (every cov_dt, and at each measurement)
            if acc_dt > 0 and (acc_dt >= cov_dt - 1e-9 or is_meas):  # sums of float steps fall just short
                # F and GQG^T at the step's start (x_cov, a_cov: the last step's end, unless an
                # update moved the state since) and at its end (x, ab)
                if not lin_ok:
                    F0 = ins.system(x_cov, ln, le, a_cov, T_a, T_g, ns)
                    Q0 = ins.noise(x_cov, ln, le, q_psd, ns)
                F1 = ins.system(x, ln, le, ab, T_a, T_g, ns)
                Q1 = ins.noise(x, ln, le, q_psd, ns)
                P, dx, Phi = predict(P, dx, F0, F1, Q0, Q1, acc_dt, mode, record)
                if record:
                    Phi_acc = Phi @ Phi_acc
                acc_dt = 0.0
                x_cov = x.copy()
                a_cov = ab.copy()
                F0, Q0, lin_ok = F1, Q1, True
            if not is_meas:
                break
            first = j == 0 or t_m[j - 1] != t_m[j]
            if record and first:
                e += 1
                h_t[e] = t_m[j]
                h_k[e] = g0 + k
                h_Pm[e] = P
                h_Phi[e] = Phi_acc
                h_dxm[e] = dx
                Phi_acc = np.eye(ns)
            # --- gate and update with measurement j, then feed back
            kind = kind_m[j]
            y, H, dim, Rfull = innovation_of_estimate(kind, x, dx, ln, le, ns, z_m[j], np.ascontiguousarray(R_m[j]), mp)
            innov[j, :dim] = y[:dim]
            Rj = np.ascontiguousarray(Rfull[:dim, :dim])
            P_prior = P
            P, dx, _, _, nis[j], acc[j], recovered = measure_update(P, dx, y, H, dim, Rj, gates[kind], touch[kind],
                                                                    rejected_run, kind, recover_after)
            ok = acc[j] > 0
            if recovered:
                if record:  # the inflation is process noise of this epoch: in its P- for the smoother
                    record_recovery(h_Pm[e], P_prior, touch[kind], np.ascontiguousarray(H[:dim]), Rj, y[:dim])
                if recoveries[kind, 0] == 0:
                    recoveries[kind, 1] = t_m[j]
                recoveries[kind, 0] += 1
            if ok and closed:
                x = ins.inject(x, dx, ln, le)
                if record:
                    h_jump[e] += dx
                dx[:] = 0.0
                x_cov = x.copy()
                lin_ok = False
            last = j + 1 >= m or t_m[j + 1] != t_m[j]
            if record and last:
                h_Pp[e] = P
                h_x[e] = x
                h_dxp[e] = dx
            j += 1
            ta, ga, aa = tb, gb, ab
        r = k - k_start + off
        out[r] = x
        if not closed:
            dx_out[r] = dx
        summarize(P, le, cov[r])
        if keep_cov:
            covs[r] = P
    s_x[:] = x
    s_P[:, :] = P
    s_dx[:] = dx
    s_Phi[:, :] = Phi_acc
    s_xcov[:] = x_cov
    s_acov[:] = a_cov
    s_accdt[0] = acc_dt
    ne = e + 1
    hist = (h_t[:ne], h_k[:ne], h_Pm[:ne], h_Pp[:ne], h_Phi[:ne], h_x[:ne], h_dxm[:ne], h_dxp[:ne], h_jump[:ne])
    return out, cov, nis, acc, innov, covs, hist, dx_out


@jit
def apply_corrections(out, ln, le, corr):
    """out[i] (-) corr[i] for each epoch: the nominal states corrected by error estimates (n, n_err)."""
    res = out.copy()
    for i in range(len(out)):
        res[i] = ins.inject(res[i].copy(), corr[i], ln, le)
    return res
