"""Small dense products and copies for the compiled filter, as element loops.

numba compiles ``@`` on small arrays into a BLAS call with its own checks (and, on loading the
cache, scipy's BLAS), and a slice or row assignment from an array into a shape check with a
formatted error message: seconds of first-run compile time in each kernel that holds one, for
3x3 to 21x21 matrices whose products cost microseconds. These loops compile in a fraction of that;
the sums run in index order (``sum_k A[i, k] B[k, j]``).

Each has a numpy twin (``gins.kernels.interpreted_as``) that runs in its place when the kernels run as
Python (a small job before the compile cache is warm): the same operation, summed in numpy's order.
"""

from __future__ import annotations

import numpy as np

from gins.kernels import inline, interpreted_as, jit


def _copy_vec(dst, src) -> None:
    dst[:len(src)] = src


def _copy_mat(dst, src) -> None:
    dst[:src.shape[0], :src.shape[1]] = src


def _all_finite(a) -> bool:
    return bool(np.isfinite(a).all())


def _solve(A, B):
    """``solve`` by LAPACK; an exactly singular A raises ZeroDivisionError, as the loops' zero pivot."""
    try:
        return np.linalg.solve(A, B)
    except np.linalg.LinAlgError as exc:
        raise ZeroDivisionError("solve: singular matrix") from exc


@interpreted_as(lambda A, B: A @ B)
@jit
def matmul(A, B):
    """A (m, k) B (k, n)."""
    m, k = A.shape
    n = B.shape[1]
    out = np.empty((m, n))
    for i in range(m):
        for j in range(n):
            s = 0.0
            for t in range(k):
                s += A[i, t] * B[t, j]
            out[i, j] = s
    return out


@interpreted_as(lambda A, v: A @ v)
@jit
def matvec(A, v):
    """A (m, k) v (k,)."""
    m, k = A.shape
    out = np.empty(m)
    for i in range(m):
        s = 0.0
        for t in range(k):
            s += A[i, t] * v[t]
        out[i] = s
    return out


@interpreted_as(np.outer)
@jit
def outer(u, v):
    """``np.outer(u, v)`` (m, n) by element (numba's ``np.outer`` costs two seconds of compile)."""
    out = np.empty((len(u), len(v)))
    for i in range(len(u)):
        for j in range(len(v)):
            out[i, j] = u[i] * v[j]
    return out


@jit
def sandwich(H, P):
    """H P H^T for H (d, n), P (n, n)."""
    return matmul(matmul(H, P), np.ascontiguousarray(H.T))


@interpreted_as(lambda v, M: float(v @ M @ v))
@jit
def quadratic(v, M):
    """v^T M v for v (d,), M (d, d), summed as (v^T M) v."""
    d = len(v)
    r = 0.0
    for j in range(d):
        s = 0.0
        for i in range(d):
            s += v[i] * M[i, j]
        r += s * v[j]
    return r


@interpreted_as(_copy_vec)
@jit
def copy_vec(dst, src):
    """dst[:] = src by element."""
    for i in range(len(src)):
        dst[i] = src[i]


@interpreted_as(_copy_mat)
@jit
def copy_mat(dst, src):
    """dst[:, :] = src by element."""
    for i in range(src.shape[0]):
        for j in range(src.shape[1]):
            dst[i, j] = src[i, j]


@interpreted_as(_all_finite)
@inline
def all_finite_vec(v) -> bool:
    """``np.isfinite(v).all()`` by element."""
    for i in range(len(v)):
        if not np.isfinite(v[i]):
            return False
    return True


@interpreted_as(_all_finite)
@inline
def all_finite_mat(A) -> bool:
    """``np.isfinite(A).all()`` by element."""
    for i in range(A.shape[0]):
        for j in range(A.shape[1]):
            if not np.isfinite(A[i, j]):
                return False
    return True


@interpreted_as(lambda A, j: np.abs(A[:, j]).max())
@inline
def column_max_abs(A, j):
    """``np.abs(A[:, j]).max()`` by element: NaN if the column holds one (as numpy's max)."""
    m = abs(A[0, j])
    for i in range(1, A.shape[0]):
        a = abs(A[i, j])
        if np.isnan(a):
            return a
        if a > m:
            m = a
    return m


@interpreted_as(_solve)
@jit
def solve(A, B):
    """X (n, m) with A X = B for a square A (n, n): Gaussian elimination with partial pivoting, then
    back substitution (the algorithm of LAPACK's ``gesv``, without numba's LAPACK wrapper and its
    seconds of compile; an exactly singular A meets a zero pivot: ZeroDivisionError)."""
    n = A.shape[0]
    m = B.shape[1]
    LU = A.copy()
    X = B.copy()
    for k in range(n):
        p = k
        big = abs(LU[k, k])
        for i in range(k + 1, n):
            if abs(LU[i, k]) > big:
                big = abs(LU[i, k])
                p = i
        if p != k:
            for j in range(n):
                LU[k, j], LU[p, j] = LU[p, j], LU[k, j]
            for j in range(m):
                X[k, j], X[p, j] = X[p, j], X[k, j]
        piv = LU[k, k]
        for i in range(k + 1, n):
            f = LU[i, k] / piv
            for j in range(k + 1, n):
                LU[i, j] -= f * LU[k, j]
            for j in range(m):
                X[i, j] -= f * X[k, j]
    for k in range(n - 1, -1, -1):
        for j in range(m):
            v = X[k, j]
            for t in range(k + 1, n):
                v -= LU[k, t] * X[t, j]
            X[k, j] = v / LU[k, k]
    return X
