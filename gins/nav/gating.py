"""One measurement through the gate: the Kalman update if its NIS passes, and the gating recovery
(after ``recover_after`` rejections in a row of one sensor, the covariance of what it sees is
inflated until the innovation fits, and the measurement used if it then passes the gate). The one home of the
Kalman update (Joseph form) and of the recovery, for the INS loop (``gins.nav.engine``) and the
dead-reckoning loop (``gins.nav.dr_engine``)."""

from __future__ import annotations

import numpy as np

from gins.kernels import inline, interpreted_as, jit
from gins.nav.measurements import innovation_of_estimate
from gins.nav.small import all_finite_mat, all_finite_vec, column_max_abs, matmul, quadratic, sandwich

MAX_INFLATION = 1e6  # one recovery scales a covariance by at most this


@jit
def det_small(A):
    """det of a 1x1, 2x2 or 3x3 matrix in closed form (no LAPACK call: a measurement has at most
    three rows, ``measurements.base``; LAPACK's wrappers cost seconds of first-run compile time)."""
    d = A.shape[0]
    if d == 1:
        return A[0, 0]
    if d == 2:
        return A[0, 0] * A[1, 1] - A[0, 1] * A[1, 0]
    if d == 3:
        return (A[0, 0] * (A[1, 1] * A[2, 2] - A[1, 2] * A[2, 1]) - A[0, 1] * (A[1, 0] * A[2, 2] - A[1, 2] * A[2, 0])
                + A[0, 2] * (A[1, 0] * A[2, 1] - A[1, 1] * A[2, 0]))
    raise ValueError("det_small: at most 3x3")


@jit
def inv_small(A):
    """The inverse of a 1x1, 2x2 or 3x3 matrix by its adjugate (no LAPACK call: ``det_small``)."""
    d = A.shape[0]
    if d > 3:
        raise ValueError("inv_small: at most 3x3")
    out = np.empty((d, d))
    if d == 1:
        out[0, 0] = 1.0 / A[0, 0]
        return out
    det = det_small(A)
    if d == 2:
        out[0, 0], out[0, 1] = A[1, 1] / det, -A[0, 1] / det
        out[1, 0], out[1, 1] = -A[1, 0] / det, A[0, 0] / det
        return out
    for i in range(3):
        for j in range(3):
            r0, r1 = (j + 1) % 3, (j + 2) % 3   # the cofactor of A[j, i], transposed
            c0, c1 = (i + 1) % 3, (i + 2) % 3
            out[i, j] = (A[r0, c0] * A[r1, c1] - A[r0, c1] * A[r1, c0]) / det
    return out


@inline
def usable_innovation_covariance(S) -> bool:
    """Whether an innovation covariance S (d x d, d <= 3) can gate a measurement: positive definite
    and not nearly singular. Sylvester's criterion on its correlation matrix: the leading principal
    minors positive (the diagonal, then S00 S11 - S01 S10), the last, the determinant, at least
    1e-12. (A positive diagonal and determinant alone pass an indefinite 3x3 with two negative
    eigenvalues: (10, -1, -1).) A singular or indefinite S (a diverged covariance) fits nothing:
    the update and the recovery's NIS search both refuse it."""
    if not all_finite_mat(S):
        return False
    diag = 1.0
    for a in range(S.shape[0]):
        if not S[a, a] > 0.0:
            return False
        diag *= S[a, a]
    if S.shape[0] == 3 and not S[0, 0] * S[1, 1] - S[0, 1] * S[1, 0] > 0.0:
        return False
    return det_small(S) / diag >= 1e-12


@jit
def update(P, dx, y, H, dim, R, gate):
    """Gate the innovation by its NIS; if accepted, the Kalman update (Joseph form).

    Returns (P, dx, nis, accepted)."""
    Hd = np.ascontiguousarray(H[:dim])
    n = P.shape[0]
    PHt = matmul(P, np.ascontiguousarray(Hd.T))   # P H^T: H P is its transpose (P symmetric)
    S = matmul(Hd, PHt)
    for a in range(dim):
        for b in range(dim):
            S[a, b] += R[a, b]
    v = y[:dim]
    if not (all_finite_vec(v) and usable_innovation_covariance(S)):
        return P, dx, np.inf, False
    Si = inv_small(S)
    nis = 0.0
    for a in range(dim):
        for b in range(dim):
            nis += v[a] * Si[a, b] * v[b]
    if nis > gate:
        return P, dx, nis, False
    K = matmul(PHt, Si)
    dx2 = dx.copy()
    for i in range(n):
        for a in range(dim):
            dx2[i] += K[i, a] * v[a]
    return joseph(P, K, Hd, R, PHt), dx2, nis, True


def _joseph_np(P, K, Hd, R, PHt):
    """``joseph`` in numpy (its twin when the kernels run as Python)."""
    M = P - K @ PHt.T
    out = M + (K @ R - M @ Hd.T) @ K.T
    return 0.5 * (out + out.T)


@interpreted_as(_joseph_np)
@inline
def joseph(P, K, Hd, R, PHt):
    """The Joseph form (I - K H) P (I - K H)^T + K R K^T, symmetrized, for a symmetric P (n, n),
    a gain K (n, d) of few columns d and PHt = P H^T: with M = (I - K H) P = P - K PHt^T, the
    first term is M - (M H^T) K^T, so that no n x n product is made (O(n^2 d), not O(n^3))."""
    n, d = K.shape
    M = P.copy()
    for i in range(n):
        for j in range(n):
            s = 0.0
            for a in range(d):
                s += K[i, a] * PHt[j, a]
            M[i, j] -= s
    MHt = np.empty((n, d))
    KR = np.empty((n, d))
    for i in range(n):
        for a in range(d):
            s = 0.0
            r = 0.0
            for j in range(n):
                s += M[i, j] * Hd[a, j]
            for b in range(d):
                r += K[i, b] * R[b, a]
            MHt[i, a] = s
            KR[i, a] = r
    out = np.empty((n, n))
    for i in range(n):
        for j in range(n):
            s = 0.0
            for a in range(d):
                s += KR[i, a] * K[j, a] - MHt[i, a] * K[j, a]
            out[i, j] = M[i, j] + s
    for i in range(n):
        for j in range(i + 1, n):
            v = 0.5 * (out[i, j] + out[j, i])
            out[i, j] = v
            out[j, i] = v
    return out


@jit
def inflate(P, touch, Hd, factor):
    """Inflate the covariance along what the measurement sees, by ``factor``.

    With h the rows of ``Hd`` restricted to the states in ``touch`` (the model's blocks) and
    S = h P h^T, the touched block gets P + (factor - 1) P h^T S^-1 h P: the predicted measurement
    covariance h P h^T becomes factor S, and only the directions of the state that the measurement
    sees grow (a heading recovery widens the heading, and pitch and roll by no more than their
    correlation with it; a depth recovery the vertical, not the horizontal it has no evidence
    about). Scaling every touched state's rows and columns instead inflated all three attitude
    angles for a heading rejection, and the next heading update pulled pitch and roll by degrees
    (PX4 sample.ulg with the default-mems profile). When S is not usable, the touched states' rows
    and columns are scaled by the root of ``factor``."""
    n = P.shape[0]
    d = Hd.shape[0]
    ht = np.zeros((d, n))      # h: the rows of Hd on the touched states
    for a in range(d):
        for j in range(n):
            if touch[j]:
                ht[a, j] = Hd[a, j]
    V = matmul(P, np.ascontiguousarray(ht.T))   # P h^T, kept on the touched rows
    for i in range(n):
        if not touch[i]:
            for a in range(d):
                V[i, a] = 0.0
    S = matmul(ht, V)
    out = P.copy()
    if not usable_innovation_covariance(S):
        r = np.sqrt(factor)
        for i in range(n):
            for j in range(n):
                out[i, j] *= (r if (touch[i] and column_max_abs(Hd, i) > 0) else 1.0) * \
                    (r if (touch[j] and column_max_abs(Hd, j) > 0) else 1.0)
        return out
    G = matmul(matmul(V, inv_small(S)), np.ascontiguousarray(V.T))   # zero off the touched block
    for i in range(n):
        for j in range(n):
            out[i, j] += (factor - 1.0) * G[i, j]
    return out
    Si = inv_small(S)
    W = np.zeros((n, d))       # V S^-1
    for i in range(n):
        for a in range(d):
            s = 0.0
            for b in range(d):
                s += V[i, b] * Si[b, a]
            W[i, a] = s
    for i in range(n):
        if touch[i]:
            for j in range(n):
                if touch[j]:
                    s = 0.0
                    for a in range(d):
                        s += W[i, a] * V[j, a]
                    out[i, j] += (factor - 1.0) * s
    return out


@jit
def _inflated_nis(P, touch, Hd, R, v, f):
    S = sandwich(Hd, inflate(P, touch, Hd, f))
    for a in range(S.shape[0]):
        for b in range(S.shape[1]):
            S[a, b] += R[a, b]
    if not usable_innovation_covariance(S):
        return np.inf
    return quadratic(v, inv_small(S))


@inline
def recovery_factor(P, touch, Hd, R, v):
    """The inflation of a recovery: the smallest factor in [2, ``MAX_INFLATION``] whose inflated
    covariance (``inflate``) makes the innovation's NIS its expected value, the degrees of freedom
    (found by bisection in log space; the NIS falls as the factor grows). ``MAX_INFLATION`` when
    even that leaves the NIS larger."""
    dim = len(v)
    lo, hi = np.log(2.0), np.log(MAX_INFLATION)
    if _inflated_nis(P, touch, Hd, R, v, 2.0) <= dim:
        return 2.0
    if _inflated_nis(P, touch, Hd, R, v, MAX_INFLATION) > dim:
        return MAX_INFLATION
    for _ in range(60):
        mid = 0.5 * (lo + hi)
        if _inflated_nis(P, touch, Hd, R, v, np.exp(mid)) > dim:
            lo = mid
        else:
            hi = mid
    return np.exp(hi)


@inline
def recovery_prior(P, touch, Hd, R, v):
    """The covariance a recovery gives the measurement ``v`` (innovation, H ``Hd``, noise ``R``)
    from ``P`` (the covariance it was rejected against): the states it sees inflated by
    ``recovery_factor``. The smoother takes the difference to ``P`` as process noise added at the
    epoch, so that its P- and P+ belong together. Compiled into its one caller, ``measure_update``:
    a library of its own re-optimized the recovery's whole call tree once more (0.9 s of a first
    run, issue 14)."""
    return inflate(P, touch, Hd, recovery_factor(P, touch, Hd, R, v))


@jit
def measure_update(P, dx, y, H, dim, Rj, gate, touch, rejected_run, kind, recover_after, Pm_rec):
    """Gate and update with an innovation already made (y, H, R): the Kalman update when its NIS
    passes ``gate``. After ``recover_after`` rejections in a row of ``kind`` the filter may be
    over-confident: the covariance of the states the sensor sees (``touch``) is inflated until the
    innovation fits (``recovery_prior``) and the measurement gated again against the inflated
    covariance, with the same gate; it is used, with the inflation, only if it passes. One that fails even so (its own
    noise R cannot explain it, or it needs more than ``MAX_INFLATION``) is an outlier: rejected,
    and the covariance left as it was (each further rejection in the run tries again). A recovery's
    inflation is added to ``Pm_rec`` (the epoch's recorded P-, ``record_recovery``; a caller that
    records nothing passes scratch).

    Returns (P, dx, y, dim, nis, flag, recovered): flag 1 used, 0 gated, 2 used after a recovery;
    ``rejected_run`` (n_kinds,) is updated in place."""
    P1, dx1, nis, ok = update(P, dx, y, H, dim, Rj, gate)
    if ok:
        rejected_run[kind] = 0
        return P1, dx1, y, dim, nis, 1, False
    rejected_run[kind] += 1
    if rejected_run[kind] < recover_after or not np.isfinite(nis):
        return P, dx, y, dim, nis, 0, False
    Pi = recovery_prior(P, touch, H[:dim], Rj, y[:dim])
    P2, dx2, nis2, ok = update(Pi, dx, y, H, dim, Rj, gate)
    if not ok:
        return P, dx, y, dim, nis, 0, False
    rejected_run[kind] = 0
    record_recovery(Pm_rec, P, Pi)
    return P2, dx2, y, dim, nis2, 2, True


@inline
def record_recovery(Pm_rec, P_prior, Pi):
    """Add a recovery's inflation ``Pi - P_prior`` (``recovery_prior`` of the covariance the
    measurement was rejected against) to the smoother's record ``Pm_rec`` of the epoch's P-, in
    place: the inflation is process noise added at the epoch, and the record's P- must hold it for
    the RTS gain and covariance to match the P+ the inflated update gave (without it the smoothed
    covariance came out larger than the forward one before a recovery)."""
    for i in range(Pm_rec.shape[0]):
        for j in range(Pm_rec.shape[1]):
            Pm_rec[i, j] += Pi[i, j] - P_prior[i, j]


@jit
def measure(P, dx, x, ln, le, kind, z, Rz, mp, gate, touch, rejected_run, recover_after, Pm_rec):
    """Innovation, gate and update of one measurement of ``kind``; a recovery's inflation added to
    ``Pm_rec`` (the epoch's recorded P-, ``record_recovery``).

    Returns (P, dx, y (3,), dim, nis, flag, recovered): flag 1 used, 0 gated, 2 used after a
    recovery; ``rejected_run`` (n_kinds,) is updated in place."""
    ns = len(P)
    y, H, dim, Rfull = innovation_of_estimate(kind, x, dx, ln, le, ns, z, Rz, mp)
    Rj = np.ascontiguousarray(Rfull[:dim, :dim])
    return measure_update(P, dx, y, H, dim, Rj, gate, touch, rejected_run, kind, recover_after, Pm_rec)
