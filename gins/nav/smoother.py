"""Rauch-Tung-Striebel smoothing of the error-state filter's forward pass (docs/navigation.md#rts-smoother).

The forward pass records, at the initial state and at each aiding epoch k: P-(k) and P+(k) (before
and after the epoch's updates), Phi(k, k-1) the transition from the previous epoch, the error
estimate before (dxm) and after (dxp) the updates, and the correction fed back into the nominal
state (jump; zero in the open loop). With A_k = P+(k) Phi(k+1, k)^T P-(k+1)^-1, the smoothed
error about the nominal state after epoch k is

    s(k) = dxp(k) + A_k (s(k+1) + jump(k+1) - dxm(k+1)),   s(N) = dxp(N)
    Ps(k) = P+(k) + A_k (Ps(k+1) - P-(k+1)) A_k^T

and the smoothed state is x+(k) (-) s(k). Between epochs the correction is interpolated in time:
the nominal runs continuously from x+(k) to x-(k+1) = x+(k+1) (+) jump(k+1).

Averages over groups of epochs (a dive's depth-averaged current) take their variance from the
smoothed cross-covariances, Cov(x_j, x_k) = A_j ... A_(k-1) Ps(k) for j < k, summed by the
backward recursion M_j = Ps_j + A_j M_(j+1) over the selected columns.
"""

from __future__ import annotations

import numpy as np

from gins.kernels import jit
from gins.nav.small import all_finite_mat, copy_mat, copy_vec, matmul, matvec, solve

# products, solve and copies by element (gins.nav.small), not numba's BLAS/LAPACK wrappers, slice
# assignments and fancy indexing: each costs seconds of first-run compile time (issue 14)


@jit
def gain(Pp, Phi, Pm_next):
    """A = P+ Phi^T (P-)^-1, through a solve on the unit-diagonal scaling of P- (its diagonal spans
    metres squared to (rad/s)^2)."""
    n = Pp.shape[0]
    if not (all_finite_mat(Pp) and all_finite_mat(Phi) and all_finite_mat(Pm_next)):
        return np.zeros((n, n))  # a diverged forward pass: nothing to carry back
    d = np.empty(n)
    for i in range(n):
        d[i] = 1.0 / np.sqrt(max(Pm_next[i, i], 1e-300))
    Pn = np.empty((n, n))
    for i in range(n):
        for j in range(n):
            # 1e-12 on the diagonal: a state without variance (a fixed block)
            Pn[i, j] = Pm_next[i, j] * (d[i] * d[j]) + (1e-12 if i == j else 0.0)
    B = matmul(Phi, Pp)
    for i in range(n):                   # D Phi P+
        for j in range(n):
            B[i, j] *= d[i]
    At = solve(Pn, B)
    A = np.empty((n, n))
    for i in range(n):
        for j in range(n):
            A[j, i] = At[i, j] * d[i]
    return A


@jit
def rts_block(Pm, Pp, Phi, dxm, dxp, jump, group, cols, s, M, gsum, gcount, last):
    """The backward pass over a block of consecutive epochs 0..L-1, in place.

    The block's last epoch L-1 is either the log's last (``last``: its smoothed error and
    covariance are the forward ones) or the first epoch of the block after it, already smoothed:
    ``s[L-1]`` and ``Pp[L-1]`` then hold its smoothed error and covariance, and ``M`` (n, c) the
    running sum of cross-covariances of its group. Fills ``s[:L-1]`` (all of ``s`` if ``last``),
    overwrites ``Pp`` with the smoothed covariances, updates ``M`` for epoch 0 and adds the
    block's part to ``gsum`` and ``gcount``; a log run block by block from its end gives the same
    numbers as one block (see ``rts_backward`` for the arrays)."""
    L, n = dxp.shape
    c = len(cols)
    if last:
        copy_vec(s[L - 1], dxp[L - 1])
        g = group[L - 1]
        if g >= 0:
            for i in range(n):
                for b in range(c):
                    M[i, b] = Pp[L - 1, i, cols[b]]
            _add_group(gsum[g], M, Pp[L - 1], cols)
            gcount[g] += 1
    r = np.empty(n)
    D = np.empty((n, n))
    for k in range(L - 2, -1, -1):
        A = gain(Pp[k], Phi[k + 1], Pm[k + 1])
        for i in range(n):
            r[i] = s[k + 1, i] + jump[k + 1, i] - dxm[k + 1, i]
        Ar = matvec(A, r)
        for i in range(n):
            s[k, i] = dxp[k, i] + Ar[i]
        for i in range(n):
            for j in range(n):
                D[i, j] = Pp[k + 1, i, j] - Pm[k + 1, i, j]
        ADA = matmul(matmul(A, D), np.ascontiguousarray(A.T))
        for i in range(n):
            for j in range(n):
                D[i, j] = Pp[k, i, j] + ADA[i, j]
        Ps = np.empty((n, n))
        for i in range(n):   # symmetrized
            for j in range(n):
                Ps[i, j] = 0.5 * (D[i, j] + D[j, i])
        g = group[k]
        if g >= 0:
            if group[k + 1] == g:
                AM = matmul(A, M)
                for i in range(n):
                    for b in range(c):
                        M[i, b] = Ps[i, cols[b]] + AM[i, b]
            else:
                for i in range(n):
                    for b in range(c):
                        M[i, b] = Ps[i, cols[b]]
            _add_group(gsum[g], M, Ps, cols)
            gcount[g] += 1
        copy_mat(Pp[k], Ps)


@jit
def _add_group(G, M, Ps, cols):
    """G += M[cols, :] + M[cols, :]^T - Ps[cols][:, cols] by element (G (c, c), M (n, c))."""
    c = len(cols)
    for a in range(c):
        for b in range(c):
            G[a, b] += M[cols[a], b] + M[cols[b], a] - Ps[cols[a], cols[b]]


@jit
def rts_backward(Pm, Pp, Phi, dxm, dxp, jump, group, cols):
    """The backward pass over all epochs at once. Overwrites ``Pp`` with the smoothed covariances Ps.

    Parameters
    ----------
    Pm, Pp, Phi : (N, n, n) ; dxm, dxp, jump : (N, n)
        The forward records (epoch 0: the initial state).
    group : (N,) int
        The group (e.g. dive) of each epoch, -1 for none; the groups' averages of ``cols`` get a
        covariance from the smoothed cross-covariances.
    cols : (c,) int
        State indices whose group averages are wanted.

    Returns
    -------
    s : (N, n) the smoothed errors about the post-update nominal states.
    group_sum_cov : (n_groups, c, c) the covariance of the sum over each group's epochs.
    group_count : (n_groups,) epochs per group.
    """
    N, n = dxp.shape
    n_groups = max(group.max() + 1, 1)
    s = np.zeros((N, n))
    gsum = np.zeros((n_groups, len(cols), len(cols)))
    gcount = np.zeros(n_groups, dtype=np.int64)
    rts_block(Pm, Pp, Phi, dxm, dxp, jump, group, cols, s, np.zeros((n, len(cols))), gsum, gcount, True)
    return s, gsum, gcount


@jit
def interpolate(t, t_ep, s, jump, fallback):
    """The smoothed correction at each output time t: s of the epoch at or before t, interpolated
    towards s + jump of the next epoch; ``fallback`` (n_t, n) after the last epoch (the forward
    pass's own estimate), or (1, n) zeros.

    The epochs may be a run of the log's (for a block of output times): from the last at or before
    the block's first time to the first after its last time (or the log's last epoch); the block's
    corrections are then those of the whole log."""
    n_t = len(t)
    n = s.shape[1]
    corr = np.zeros((n_t, n))
    N = len(t_ep)
    e = 0
    for i in range(n_t):
        while e + 1 < N and t_ep[e + 1] <= t[i]:
            e += 1
        if t[i] < t_ep[0]:
            copy_vec(corr[i], s[0])
        elif e + 1 >= N:
            copy_vec(corr[i], fallback[i] if fallback.shape[0] == n_t else fallback[0])
            if t[i] == t_ep[N - 1]:
                copy_vec(corr[i], s[N - 1])
        else:
            w = (t[i] - t_ep[e]) / (t_ep[e + 1] - t_ep[e])
            for j in range(n):   # by element, the same sums as the row expression
                corr[i, j] = (1.0 - w) * s[e, j] + w * (s[e + 1, j] + jump[e + 1, j])
    return corr
