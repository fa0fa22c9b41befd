"""One measurement through the gate: the Kalman update if its NIS passes, and the gating recovery
(after ``recover_after`` rejections in a row of one sensor, the covariance of what it sees is
inflated until the innovation fits and the measurement is used). The one home of the
Kalman update (Joseph form) and of the recovery, for the INS loop (``gins.nav.engine``) and the
dead-reckoning loop (``gins.nav.dr_engine``)."""

from __future__ import annotations

import numba
import numpy as np

from gins.nav.measurements import innovation_of_estimate

jit = numba.njit(cache=True, fastmath=False, nogil=True)

MAX_INFLATION = 1e6  # one recovery scales a covariance by at most this


@jit
def update(P, dx, y, H, dim, R, gate):
    """Gate the innovation by its NIS; if accepted, the Kalman update (Joseph form).

    Returns (P, dx, nis, accepted)."""
    Hd = H[:dim]
    S = Hd @ P @ Hd.T + R
    v = y[:dim]
    if not (np.isfinite(S).all() and np.isfinite(v).all()):
        return P, dx, np.inf, False
    dS = np.diag(S)
    if dS.min() <= 0 or abs(np.linalg.det(S / np.sqrt(np.outer(dS, dS)))) < 1e-12:
        return P, dx, np.inf, False  # a singular innovation covariance: nothing to learn from it
    Si = np.linalg.inv(S)
    nis = v @ Si @ v
    if nis > gate:
        return P, dx, nis, False
    K = P @ Hd.T @ Si
    return joseph(P, K, Hd, R), dx + K @ v, nis, True


@jit
def joseph(P, K, Hd, R):
    """The Joseph form (I - K H) P (I - K H)^T + K R K^T, symmetrized, for a symmetric P (n, n)
    and a gain K (n, d) of few rows d: with M = (I - K H) P = P - K (P H^T)^T, the first term
    is M - (M H^T) K^T, so that no n x n product is made (O(n^2 d) instead of O(n^3))."""
    n, d = K.shape
    PHt = P @ Hd.T
    M = P.copy()
    for i in range(n):
        for j in range(n):
            s = 0.0
            for a in range(d):
                s += K[i, a] * PHt[j, a]
            M[i, j] -= s
    MHt = M @ Hd.T
    KR = K @ R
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
    """Scale the covariance of the states the measurement sees (in ``touch``, the model's blocks, and
    with a non-zero column of ``Hd``) by ``factor`` (rows and columns by its root): a depth recovery
    widens the vertical, not the horizontal it has no evidence about."""
    n = P.shape[0]
    d = np.ones(n)
    r = np.sqrt(factor)
    for i in range(n):
        if touch[i] and np.abs(Hd[:, i]).max() > 0:
            d[i] = r
    return P * np.outer(d, d)


@jit
def measure_update(P, dx, y, H, dim, Rj, gate, touch, rejected_run, kind, recover_after):
    """Gate and update with an innovation already made (y, H, R): the Kalman update when its NIS
    passes ``gate``; after ``recover_after`` rejections in a row of ``kind`` the covariance of the
    states it sees (``touch``) is inflated until the innovation fits and it is used.

    Returns (P, dx, y, dim, nis, flag, recovered): flag 1 used, 0 gated, 2 used after a recovery;
    ``rejected_run`` (n_kinds,) is updated in place."""
    P, dx, nis, ok = update(P, dx, y, H, dim, Rj, gate)
    if ok:
        rejected_run[kind] = 0
        return P, dx, y, dim, nis, 1, False
    rejected_run[kind] += 1
    if rejected_run[kind] < recover_after:
        return P, dx, y, dim, nis, 0, False
    P = inflate(P, touch, H[:dim], min(max(2.0 * nis / dim, 2.0), MAX_INFLATION))
    P, dx, nis, ok = update(P, dx, y, H, dim, Rj, np.inf)
    rejected_run[kind] = 0
    return P, dx, y, dim, nis, 2 if ok else 0, ok


@jit
def measure(P, dx, x, ln, le, kind, z, Rz, mp, gate, touch, rejected_run, recover_after):
    """Innovation, gate and update of one measurement of ``kind``.

    Returns (P, dx, y (3,), dim, nis, flag, recovered): flag 1 used, 0 gated, 2 used after a
    recovery; ``rejected_run`` (n_kinds,) is updated in place."""
    ns = len(P)
    y, H, dim, Rfull = innovation_of_estimate(kind, x, dx, ln, le, ns, z, Rz, mp)
    Rj = np.ascontiguousarray(Rfull[:dim, :dim])
    return measure_update(P, dx, y, H, dim, Rj, gate, touch, rejected_run, kind, recover_after)
