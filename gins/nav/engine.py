"""The filter loop, compiled: propagate -> predict -> gate -> update -> feed back.

One loop serves the three filters of docs/navigation.md#the-three-filters; they differ only where the table says:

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

The loop calls its big pieces (the INS propagation, F, G Q G^T, the covariance prediction, each
measurement model's innovation, the gated update, the error injection) through function values
(``kernels``; ``gins.nav.compiled``): each is compiled once in a module of its own, not again
inside the loop's, and only the measurement models of the kinds a log has are compiled.
"""

from __future__ import annotations

from dataclasses import dataclass

import numba
import numpy as np

from gins.kernels import inline, interpreted_as, interpreting, jit
from gins.kernels import python as standin
from gins.nav import compiled
from gins.nav.compiled import B1, BVEC, F8, I8, IMAT, IMAT3, IVEC, MAT, MAT3, VEC
from gins.nav.gating import measure_update
from gins.nav.measurements import innovation_values, of_estimate
from gins.nav.mechanization import quat_to_dcm
from gins.nav.process import ins
from gins.nav.small import copy_mat, copy_vec, matmul
from gins.nav.state import ATT, BA, BA_RW, BG, BG_RW, VEL

MODE_EKF_RK4, MODE_EKF, MODE_KF_RK4 = 0, 1, 2
SUMMARY_EXTRA = 15   # covariance summary per epoch: the diagonal, then the ATT block (9), bias sums (6)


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


# the covariance step's scratch (``PredictWork``): float matrices and the sparsity of F0, Fm, F1
W_FM, W_QM, W_A, W_K1, W_K2, W_K3, W_K4, W_PT, W_PHI, N_WORK = range(10)
S_F0, S_FM, S_F1 = range(3)


@jit
def predict_work(n):
    """(float scratch (N_WORK, n, n), column lists (3, n, n), counts (3, n)) for ``predict_into``."""
    return np.zeros((N_WORK, n, n)), np.zeros((3, n, n), dtype=np.int64), np.zeros((3, n), dtype=np.int64)


@jit
def sparsity(F, cols, cnt):
    """The non-zero columns of each row of F: cols[i, :cnt[i]] (F's blocks are few: ``error_model``)."""
    n = F.shape[0]
    for i in range(n):
        c = 0
        for j in range(n):
            if F[i, j] != 0.0:
                cols[i, c] = j
                c += 1
        cnt[i] = c


@jit
def sparse_mul(F, cols, cnt, M, out):
    """out = F M for F with the sparsity (cols, cnt), M (n, m) dense."""
    n, m = out.shape
    for i in range(n):
        for c in range(m):
            out[i, c] = 0.0
        for t in range(cnt[i]):
            j = cols[i, t]
            f = F[i, j]
            for c in range(m):
                out[i, c] += f * M[j, c]


@jit
def sparse_vec(F, cols, cnt, v, out):
    """out = F v for F with the sparsity (cols, cnt)."""
    for i in range(len(out)):
        s = 0.0
        for t in range(cnt[i]):
            j = cols[i, t]
            s += F[i, j] * v[j]
        out[i] = s


@jit
def riccati_into(P, F, cols, cnt, Qc, A, out):
    """out = F P + P F^T + Qc for a symmetric P, as A + A^T + Qc with A = F P (exactly symmetric
    when Qc is)."""
    sparse_mul(F, cols, cnt, P, A)
    n = P.shape[0]
    for i in range(n):
        for j in range(n):
            out[i, j] = A[i, j] + A[j, i] + Qc[i, j]


@jit
def predict(P, dx, F0, F1, Q0, Q1, dt, mode, want_phi):
    """``predict_into`` on copies: returns (P, dx, Phi)."""
    n = P.shape[0]
    P = P.copy()
    dx = dx.copy()
    Phi = np.eye(n)
    fw, cols, cnt = predict_work(n)
    predict_into(P, dx, F0, F1, Q0, Q1, dt, mode, want_phi, Phi, fw, cols, cnt)
    return P, dx, Phi


def _predict_into_np(P, dx, F0, F1, Q0, Q1, dt, mode, want_phi, Phi, fw, cols, cnt) -> None:
    """``predict_into`` in numpy (its twin when the kernels run as Python; the scratch unused).
    Dense products do not skip F's zeros as the loops do: with a non-finite P or dx (a diverged
    filter) the loops' own Python run, so that a zero times NaN stays out as there."""
    if not (np.isfinite(P).all() and np.isfinite(dx).all()):
        standin(predict_into, twin=False)(P, dx, F0, F1, Q0, Q1, dt, mode, want_phi, Phi, fw, cols, cnt)
        return
    eye = np.eye(P.shape[0])
    if mode == MODE_EKF:
        B = P + dt * (F0 @ P)
        A = B + dt * (B @ F0.T) + Q0 * dt
        P[...] = 0.5 * (A + A.T)
        dx += dt * (F0 @ dx)
        Phi[...] = eye + F0 * dt
        return
    Fm, Qm = 0.5 * (F0 + F1), 0.5 * (Q0 + Q1)

    def riccati(X, F, Q):
        FX = F @ X
        return FX + FX.T + Q

    k1 = riccati(P, F0, Q0)
    k2 = riccati(P + 0.5 * dt * k1, Fm, Qm)
    k3 = riccati(P + 0.5 * dt * k2, Fm, Qm)
    k4 = riccati(P + dt * k3, F1, Q1)
    Pt = P + dt / 6.0 * (k1 + 2 * k2 + 2 * k3 + k4)
    P[...] = 0.5 * (Pt + Pt.T)
    if want_phi:
        c2 = Fm @ (eye + 0.5 * dt * F0)
        c3 = Fm @ (eye + 0.5 * dt * c2)
        c4 = F1 @ (eye + dt * c3)
        Phi[...] = eye + dt / 6.0 * (F0 + 2 * c2 + 2 * c3 + c4)
        dx[...] = Phi @ dx
        return
    Phi[...] = eye
    d1 = F0 @ dx
    d2 = Fm @ (dx + 0.5 * dt * d1)
    d3 = Fm @ (dx + 0.5 * dt * d2)
    d4 = F1 @ (dx + dt * d3)
    dx += dt / 6.0 * (d1 + 2 * d2 + 2 * d3 + d4)


@interpreted_as(_predict_into_np)
@jit
def predict_into(P, dx, F0, F1, Q0, Q1, dt, mode, want_phi, Phi, fw, cols, cnt):
    """Covariance, error-mean and (if ``want_phi``) transition-matrix prediction over dt [s], in
    place in (P, dx, Phi); (fw, cols, cnt) the scratch of ``predict_work``.

    RK4 of dP/dt = F P + P F^T + G Q G^T, of d(dx)/dt = F dx and of dPhi/dt = F Phi with F and
    GQG^T re-linearized along the step: (F0, Q0) at its start (k1), their mean at the middle
    (k2, k3), (F1, Q1) at its end (k4) (the mean of the ends is the middle's F to second order
    in dt, RK4's own error order for a step whose F changes linearly). ``MODE_EKF``: the
    paper's first-order step, Phi = I + F0 dt, P = Phi P Phi^T + Q0 dt. Phi is the identity
    when not wanted. F is block-sparse (a third of its entries at 15 states): the products skip
    its zeros, and P F^T is (F P)^T, P being symmetric."""
    n = P.shape[0]
    sparsity(F0, cols[S_F0], cnt[S_F0])
    A, Pt = fw[W_A], fw[W_PT]
    if mode == MODE_EKF:
        # B = Phi P = P + dt F P; P = B Phi^T + Q0 dt = B + dt (F B^T)^T + Q0 dt
        sparse_mul(F0, cols[S_F0], cnt[S_F0], P, A)
        for i in range(n):
            for j in range(n):
                Pt[i, j] = P[i, j] + dt * A[i, j]
        c0, k0 = cols[S_F0], cnt[S_F0]
        for i in range(n):
            for j in range(n):
                s = 0.0
                for t in range(k0[j]):
                    k = c0[j, t]
                    s += F0[j, k] * Pt[i, k]
                A[i, j] = Pt[i, j] + dt * s + Q0[i, j] * dt
        for i in range(n):
            for j in range(n):
                P[i, j] = 0.5 * (A[i, j] + A[j, i])
        d = fw[W_K1][0]
        sparse_vec(F0, c0, k0, dx, d)
        for i in range(n):
            dx[i] = dx[i] + dt * d[i]
        for i in range(n):
            for j in range(n):
                Phi[i, j] = (1.0 if i == j else 0.0) + F0[i, j] * dt
        return
    Fm, Qm = fw[W_FM], fw[W_QM]
    for i in range(n):
        for j in range(n):
            Fm[i, j] = 0.5 * (F0[i, j] + F1[i, j])
            Qm[i, j] = 0.5 * (Q0[i, j] + Q1[i, j])
    sparsity(Fm, cols[S_FM], cnt[S_FM])
    sparsity(F1, cols[S_F1], cnt[S_F1])
    k1, k2, k3, k4 = fw[W_K1], fw[W_K2], fw[W_K3], fw[W_K4]
    riccati_into(P, F0, cols[S_F0], cnt[S_F0], Q0, A, k1)
    for i in range(n):
        for j in range(n):
            Pt[i, j] = P[i, j] + 0.5 * dt * k1[i, j]
    riccati_into(Pt, Fm, cols[S_FM], cnt[S_FM], Qm, A, k2)
    for i in range(n):
        for j in range(n):
            Pt[i, j] = P[i, j] + 0.5 * dt * k2[i, j]
    riccati_into(Pt, Fm, cols[S_FM], cnt[S_FM], Qm, A, k3)
    for i in range(n):
        for j in range(n):
            Pt[i, j] = P[i, j] + dt * k3[i, j]
    riccati_into(Pt, F1, cols[S_F1], cnt[S_F1], Q1, A, k4)
    for i in range(n):
        for j in range(n):
            Pt[i, j] = P[i, j] + dt / 6.0 * (k1[i, j] + 2 * k2[i, j] + 2 * k3[i, j] + k4[i, j])
    for i in range(n):
        for j in range(n):
            P[i, j] = 0.5 * (Pt[i, j] + Pt[j, i])
    if want_phi:
        # c2 = Fm (I + dt/2 F0), c3 = Fm (I + dt/2 c2), c4 = F1 (I + dt c3); Phi = I + dt/6 (F0 + 2 c2 + 2 c3 + c4)
        c2, c3, c4 = k2, k3, k4
        for i in range(n):
            for j in range(n):
                Pt[i, j] = (1.0 if i == j else 0.0) + 0.5 * dt * F0[i, j]
        sparse_mul(Fm, cols[S_FM], cnt[S_FM], Pt, c2)
        for i in range(n):
            for j in range(n):
                Pt[i, j] = (1.0 if i == j else 0.0) + 0.5 * dt * c2[i, j]
        sparse_mul(Fm, cols[S_FM], cnt[S_FM], Pt, c3)
        for i in range(n):
            for j in range(n):
                Pt[i, j] = (1.0 if i == j else 0.0) + dt * c3[i, j]
        sparse_mul(F1, cols[S_F1], cnt[S_F1], Pt, c4)
        for i in range(n):
            for j in range(n):
                Phi[i, j] = (1.0 if i == j else 0.0) + dt / 6.0 * (F0[i, j] + 2 * c2[i, j] + 2 * c3[i, j] + c4[i, j])
        # the error mean by Phi, as the loop before
        d = A[0]
        for i in range(n):
            s = 0.0
            for j in range(n):
                s += Phi[i, j] * dx[j]
            d[i] = s
        for i in range(n):
            dx[i] = d[i]
        return
    for i in range(n):
        for j in range(n):
            Phi[i, j] = 1.0 if i == j else 0.0
    d1, d2, d3, d4, dt_ = k1[0], k2[0], k3[0], k4[0], A[0]
    sparse_vec(F0, cols[S_F0], cnt[S_F0], dx, d1)
    for i in range(n):
        dt_[i] = dx[i] + 0.5 * dt * d1[i]
    sparse_vec(Fm, cols[S_FM], cnt[S_FM], dt_, d2)
    for i in range(n):
        dt_[i] = dx[i] + 0.5 * dt * d2[i]
    sparse_vec(Fm, cols[S_FM], cnt[S_FM], dt_, d3)
    for i in range(n):
        dt_[i] = dx[i] + dt * d3[i]
    sparse_vec(F1, cols[S_F1], cnt[S_F1], dt_, d4)
    for i in range(n):
        dx[i] = dx[i] + dt / 6.0 * (d1[i] + 2 * d2[i] + 2 * d3[i] + d4[i])


UNIFORM_RATIO = 1.5   # neighbouring IMU intervals further apart than this: no curvature estimate


@inline
def interpolation_noise(P, le, gyro, accel, t, k, C):
    """The IMU is interpolated linearly between samples: the curvature it misses enters the
    covariance as model noise, for the interval k (t[k] .. t[k+1]). The curvature f'' is the
    second divided difference of samples k-1, k, k+1, ``2 ((f[k+1]-f[k])/h2 - (f[k]-f[k-1])/h1)
    / (h1 + h2)`` (intervals h1, h2: exact for a parabola, any spacing); the straight line
    misses the interval's integral by f'' h2^3 / 12, each body axis's miss squared as variance on
    that axis, turned to the navigation frame by the body-to-navigation rotation ``C`` at the
    interval's start, C diag(miss^2) C^T (attitude from the gyro, velocity from the
    accelerometer: a turn's yaw curvature is heading variance, not roll and pitch). It matters at the paper's
    1 s sample time in turns and vanishes at 100 Hz. Where the intervals differ by more than
    ``UNIFORM_RATIO`` (a gap, or the interval after one) three samples cannot tell a gap's
    curvature from its neighbour's noise: nothing is added (the gap's process noise, Q dt,
    still grows with its length)."""
    h1 = t[k] - t[k - 1]
    h2 = t[k + 1] - t[k]
    if h1 <= 0.0 or h2 <= 0.0 or max(h1, h2) > UNIFORM_RATIO * min(h1, h2):
        return
    w = 2.0 / (h1 + h2) * h2**3 / 12.0   # the integral's miss per unit of the rate difference change
    eg = np.empty(3)
    ea = np.empty(3)
    for i in range(3):
        d2g = (gyro[k + 1, i] - gyro[k, i]) / h2 - (gyro[k, i] - gyro[k - 1, i]) / h1
        d2a = (accel[k + 1, i] - accel[k, i]) / h2 - (accel[k, i] - accel[k - 1, i]) / h1
        eg[i] = (d2g * w) ** 2
        ea[i] = (d2a * w) ** 2
    # each body axis's miss on that axis, turned to the navigation frame: C diag(e) C^T
    a, v = le[ATT], le[VEL]
    for i in range(3):
        for j in range(3):
            sg = 0.0
            sa = 0.0
            for m in range(3):
                sg += C[i, m] * eg[m] * C[j, m]
                sa += C[i, m] * ea[m] * C[j, m]
            P[a + i, a + j] += sg
            P[v + i, v + j] += sa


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
def run_chunk(t, gyro, accel, g0, k_start, t_m, kind_m, z_m, R_m, model, state, n_epochs, record, keep_cov, kern):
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
    ``kern``: the compiled pieces, ``kernels(mode, kinds)`` for the kinds in ``kind_m``.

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
    (propagate_into_k,), (system_k,), (noise_into_k,), (predict_into_k,), innovations, (measure_update_k,), \
        (inject_k,) = kern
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
    Q1 = np.zeros((ns, ns))   # zero outside noise_into's blocks, as Q0
    Phi = np.eye(ns)
    work = ins.workspace()
    fw, cols, cnt = predict_work(ns)
    ga, aa, gb, ab = np.empty(3), np.empty(3), np.empty(3), np.empty(3)
    no_rec = np.zeros((ns, ns))   # measure_update's record of a recovery when nothing is recorded
    j = 0
    e = first_rec - 1

    if at_start:
        copy_vec(out[0], x)
        summarize(P, le, cov[0])
        if keep_cov:
            copy_mat(covs[0], P)
        if record:
            h_t[0] = t[0]
            copy_mat(h_Pm[0], P)
            copy_mat(h_Pp[0], P)
            for i in range(ns):
                h_Phi[0, i, i] = 1.0
            copy_vec(h_x[0], x)
    for k in range(k_start, n - 1):
        if curvature and g0 + k > 0:
            interpolation_noise(P, le, gyro, accel, t, k, quat_to_dcm(x[ln[ATT]:ln[ATT] + 4]))
        ta = t[k]
        for i in range(3):
            ga[i] = gyro[k, i]
            aa[i] = accel[k, i]
        t_end = t[k + 1]
        span = t_end - t[k]
        while True:
            # --- propagate the nominal state to the next measurement or the interval's end
            tb = t_m[j] if (j < m and t_m[j] <= t_end) else t_end
            dt = tb - ta
            fb = (tb - t[k]) / span if span > 0 else 1.0
            for i in range(3):
                gb[i] = gyro[k, i] + fb * (gyro[k + 1, i] - gyro[k, i])
                ab[i] = accel[k, i] + fb * (accel[k + 1, i] - accel[k, i])
            if dt > 0:
                propagate_into_k(x, ln, ga, aa, gb, ab, dt, n_sub, use_rk4, T_a, T_g, work)
                acc_dt += dt
            is_meas = j < m and t_m[j] <= t_end
            # --- predict the covariance (every cov_dt, and at each measurement)
            if acc_dt > 0 and (acc_dt >= cov_dt - 1e-9 or is_meas):  # sums of float steps fall just short
                # F and GQG^T at the step's start (x_cov, a_cov: the last step's end, unless an
                # update moved the state since) and at its end (x, ab)
                if not lin_ok:
                    F0 = system_k(x_cov, ln, le, a_cov, T_a, T_g, ns)
                    noise_into_k(x_cov, ln, le, q_psd, Q0)
                F1 = system_k(x, ln, le, ab, T_a, T_g, ns)
                noise_into_k(x, ln, le, q_psd, Q1)
                predict_into_k(P, dx, F0, F1, Q0, Q1, acc_dt, mode, record, Phi, fw, cols, cnt)
                if record:
                    Phi_acc = matmul(Phi, Phi_acc)
                acc_dt = 0.0
                copy_vec(x_cov, x)
                copy_vec(a_cov, ab)
                F0 = F1
                Q0, Q1 = Q1, Q0
                lin_ok = True
            if not is_meas:
                break
            first = j == 0 or t_m[j - 1] != t_m[j]
            if record and first:
                e += 1
                h_t[e] = t_m[j]
                h_k[e] = g0 + k
                copy_mat(h_Pm[e], P)
                copy_mat(h_Phi[e], Phi_acc)
                copy_vec(h_dxm[e], dx)
                Phi_acc = np.eye(ns)
            # --- gate and update with measurement j, then feed back
            kind = kind_m[j]
            y, H, dim, Rfull = innovations[kind](x, dx, ln, le, ns, z_m[j], np.ascontiguousarray(R_m[j]), mp)
            of_estimate(kind, y, H, dim, dx)
            for i in range(dim):
                innov[j, i] = y[i]
            Rj = np.ascontiguousarray(Rfull[:dim, :dim])
            # a recovery's inflation is process noise of this epoch: in its P- for the smoother
            Pm_rec = h_Pm[e] if record else no_rec
            P, dx, _, _, nis[j], acc[j], recovered = measure_update_k(P, dx, y, H, dim, Rj, gates[kind], touch[kind],
                                                                      rejected_run, kind, recover_after, Pm_rec)
            ok = acc[j] > 0
            if recovered:
                if recoveries[kind, 0] == 0:
                    recoveries[kind, 1] = t_m[j]
                recoveries[kind, 0] += 1
            if ok and closed:
                x = inject_k(x, dx, ln, le)
                if record:
                    for i in range(ns):
                        h_jump[e, i] += dx[i]
                dx[:] = 0.0
                copy_vec(x_cov, x)
                lin_ok = False
            last = j + 1 >= m or t_m[j + 1] != t_m[j]
            if record and last:
                copy_mat(h_Pp[e], P)
                copy_vec(h_x[e], x)
                copy_vec(h_dxp[e], dx)
            j += 1
            ta = tb
            copy_vec(ga, gb)
            copy_vec(aa, ab)
        r = k - k_start + off
        copy_vec(out[r], x)
        if not closed:
            copy_vec(dx_out[r], dx)
        summarize(P, le, cov[r])
        if keep_cov:
            copy_mat(covs[r], P)
    copy_vec(s_x, x)
    copy_mat(s_P, P)
    copy_vec(s_dx, dx)
    copy_mat(s_Phi, Phi_acc)
    copy_vec(s_xcov, x_cov)
    copy_vec(s_acov, a_cov)
    s_accdt[0] = acc_dt
    ne = e + 1
    hist = (h_t[:ne], h_k[:ne], h_Pm[:ne], h_Pp[:ne], h_Phi[:ne], h_x[:ne], h_dxm[:ne], h_dxp[:ne], h_jump[:ne])
    return out, cov, nis, acc, innov, covs, hist, dx_out


# the pieces' signatures (``kernels``): the types run_chunk calls them with
PROPAGATE_SIG = numba.types.none(VEC, IVEC, VEC, VEC, VEC, VEC, F8, I8, B1, VEC, VEC, MAT)
SYSTEM_SIG = MAT(VEC, IVEC, IVEC, VEC, VEC, VEC, I8)
NOISE_SIG = numba.types.none(VEC, IVEC, IVEC, VEC, MAT)
PREDICT_SIG = numba.types.none(MAT, VEC, MAT, MAT, MAT, MAT, F8, I8, B1, MAT, MAT3, IMAT3, IMAT)
UPDATE_SIG = numba.types.Tuple((MAT, VEC, VEC, I8, F8, I8, B1))(MAT, VEC, VEC, MAT, I8, MAT, F8, BVEC, IVEC, I8, I8,
                                                                  MAT)
INJECT_SIG = VEC(VEC, VEC, IVEC, IVEC)
_KERNELS: dict = {}


def kernels(mode: int, kinds) -> tuple:
    """``run_chunk``'s pieces as function values for the filter ``mode`` and a chunk whose
    measurements are of ``kinds`` (codes): each compiled (or loaded from numba's cache) the first
    time a run needs it, the measurement models of the kinds in ``kinds`` only
    (``innovation_values``). The propagation and the covariance step are one piece for every mode
    (``run_chunk`` passes the mode): per-mode copies (RK4 / first-order, each with the common
    step inlined) cost the pipeline, which runs the three filters, a second compile of each
    (issue 14). Each piece is in a 1-tuple (``compiled.values``)."""
    codes = frozenset(int(k) for k in np.unique(np.asarray(kinds)))
    key = (int(mode), codes, interpreting())
    kern = _KERNELS.get(key)
    if kern is None:
        v = compiled.value
        kern = compiled.values(((v(ins.propagate_into, PROPAGATE_SIG),), (v(ins.system, SYSTEM_SIG),),
                                (v(ins.noise_into, NOISE_SIG),), (v(predict_into, PREDICT_SIG),),
                                innovation_values(codes), (v(measure_update, UPDATE_SIG),),
                                (v(ins.inject, INJECT_SIG),)))
        _KERNELS[key] = kern
    return kern


@jit
def apply_corrections(out, ln, le, corr):
    """out[i] (-) corr[i] for each epoch: the nominal states corrected by error estimates (n, n_err)."""
    res = out.copy()
    for i in range(len(out)):
        copy_vec(res[i], ins.inject(res[i].copy(), corr[i], ln, le))
    return res
