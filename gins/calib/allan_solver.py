"""The Allan model's profile least squares, in closed form and vectorized over correlation times.

For a fixed T the model AVAR = A(T) c, c = (K3^2, K2^2, K1^2) >= 0, is linear in c;
the log-space objective

    P(T) = min_{c >= 0} sum_i w_i (ln(A_i(T) c) - ln y_i)^2

is solved for a whole grid of T at once: Newton steps whose bound-constrained
quadratic subproblem (3 unknowns) is solved exactly by enumerating the 7 sets of
free variables, with a backtracking line search. P is then minimized over ln T with
its analytic derivative dP/dlnT = 2 sum w r c_3 (dg/dlnT) / (A c) (envelope theorem),
and the interval ends P = P_min + q are found the same way.
"""

from __future__ import annotations

import itertools

import numpy as np

from gins.calib.allan_model import gm_shape, gm_shape_dlnT

_SUBSETS = np.array([s for s in itertools.product([0, 1], repeat=3) if any(s)], dtype=float)  # (7, 3)
_ALPHAS = 0.5 ** np.arange(12)


def design(tau: np.ndarray, Ts: np.ndarray) -> np.ndarray:
    """(G, n, 3) model columns 1/tau, tau/3, g(tau; T) for each T of ``Ts``."""
    G = len(Ts)
    A = np.empty((G, len(tau), 3))
    A[:, :, 0] = 1 / tau
    A[:, :, 1] = tau / 3
    A[:, :, 2] = gm_shape(tau[None, :], np.asarray(Ts, dtype=float)[:, None])
    return A


def _cost(An, c, ly, w):
    with np.errstate(divide="ignore", invalid="ignore"):
        r = np.log(np.einsum("...nk,...k->...n", An, c)) - ly
    out = np.einsum("n,...n->...", w, r * r)
    return np.where(np.isfinite(out), out, np.inf)


def _bounded_quadratic(N: np.ndarray, b: np.ndarray) -> np.ndarray:
    """argmin_{x >= 0} x'Nx/2 - b'x for a batch (G, 3, 3), (G, 3): exact, by the 7 free sets."""
    d = np.sqrt(np.maximum(np.einsum("gkk->gk", N), 1e-300))
    Ns = N / d[:, :, None] / d[:, None, :]
    bs = b / d
    S = _SUBSETS[None, :, :]                                        # (1, 7, 3)
    M = Ns[:, None] * S[..., :, None] * S[..., None, :] + np.eye(3) * (1 - S[..., None, :])
    x = np.linalg.solve(M, (bs[:, None] * S)[..., None])[..., 0]   # (G, 7, 3)
    q = 0.5 * np.einsum("gsk,gkl,gsl->gs", x, Ns, x) - np.einsum("gk,gsk->gs", bs, x)
    feasible = (x >= -1e-14).all(axis=-1) & (x > 0).any(axis=-1)
    q = np.where(feasible, q, np.inf)
    best = np.argmin(q, axis=1)
    xb = np.maximum(x[np.arange(len(x)), best], 0.0)
    none = ~np.isfinite(q.min(axis=1))
    return xb / d, none


def solve_fixed_T(An: np.ndarray, ly: np.ndarray, w: np.ndarray, c0: np.ndarray | None = None,
                  iters: int = 100) -> tuple[np.ndarray, np.ndarray]:
    """min_{c >= 0} sum w (ln(An c) - ly)^2 for each of G designs An (G, n, 3).

    Returns (cost (G,), c (G, 3)) in the units of An's columns.
    """
    G = An.shape[0]
    if c0 is None:
        # start: relative linear least squares An c / y = 1, clipped positive
        B = An / np.exp(ly)[None, :, None]
        c0 = np.stack([np.linalg.lstsq(Bg, np.ones(B.shape[1]), rcond=None)[0] for Bg in B])
        c0 = np.maximum(c0, 1e-12 * np.maximum(c0.max(axis=1, keepdims=True), 1e-300))
    c = np.array(c0, dtype=float)
    cost = _cost(An, c, ly, w)
    for it in range(iters):
        m = np.einsum("gnk,gk->gn", An, c)
        r = np.log(m) - ly
        J = An / m[:, :, None]
        grad = np.einsum("n,gn,gnk->gk", w, r, J)
        # Gauss-Newton first, then the exact Hessian sum w (1 - r) J J' (quadratic convergence)
        hw = w[None, :] * (np.maximum(1.0 - r, 0.0) if it >= 4 else 1.0)
        H = np.einsum("gn,gnk,gnl->gkl", hw, J, J)
        target, none = _bounded_quadratic(H, np.einsum("gkl,gl->gk", H, c) - grad)
        step = np.where(none[:, None], 0.0, target - c)
        cand = c[:, None, :] + _ALPHAS[None, :, None] * step[:, None, :]
        cc = _cost(An[:, None], cand, ly, w)
        k = np.argmin(cc, axis=1)
        better = cc[np.arange(G), k] < cost
        c = np.where(better[:, None], cand[np.arange(G), k], c)
        new_cost = np.where(better, cc[np.arange(G), k], cost)
        done = np.all(cost - new_cost <= 1e-15 * np.maximum(cost, 1e-300)) and it >= 6
        cost = new_cost
        if done:
            break
    return cost, c


class FastProfile:
    """The profile objective P(T) of one axis' AVAR curve (``allan.fit_axis``'s solver)."""

    def __init__(self, tau: np.ndarray, target: np.ndarray, w: np.ndarray):
        self.tau, self.ly, self.w = tau, np.log(target), w
        self.scale = np.array([1 / tau.min(), tau.max() / 3])

    def _design(self, Ts):
        A = design(self.tau, np.atleast_1d(Ts))
        s3 = np.maximum(A[:, :, 2].max(axis=1), 1e-300)
        scale = np.concatenate([np.broadcast_to(self.scale, (len(s3), 2)), s3[:, None]], axis=1)
        return A / scale[:, None, :], scale

    def profile(self, Ts, c0: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
        """(P(T) (G,), c (G, 3) in SI: K3^2, K2^2, K1^2) for each T of Ts (``c0``: a start, SI)."""
        An, scale = self._design(Ts)
        if c0 is not None:
            c0 = np.maximum(np.broadcast_to(c0, scale.shape) * scale, 0.0)
            c0 = np.where(c0.max(axis=1, keepdims=True) > 0, c0, 1.0)
            c0 = np.maximum(c0, 1e-12 * c0.max(axis=1, keepdims=True))
        cost, c = solve_fixed_T(An, self.ly, self.w, c0)
        return cost, c / scale

    def slope(self, Ts, c0: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(P, dP/dlnT, c) at each T (analytic derivative at the inner optimum)."""
        Ts = np.atleast_1d(np.asarray(Ts, dtype=float))
        P, c = self.profile(Ts, c0)
        A = design(self.tau, Ts)
        m = np.einsum("gnk,gk->gn", A, c)
        r = np.log(m) - self.ly
        dm = c[:, 2:3] * gm_shape_dlnT(self.tau[None, :], Ts[:, None])
        return P, 2 * np.einsum("n,gn,gn->g", self.w, r, dm / m), c

    def minimize(self, T_lo: float, T_hi: float, T0: float, iters: int = 60) -> tuple[float, float, np.ndarray]:
        """T in [T_lo, T_hi] minimizing P (safeguarded Newton on ln T), with P and c there."""
        a, b = np.log(T_lo), np.log(T_hi)
        u = np.log(T0)
        h = 1e-4
        best = None
        c_prev = None
        for _ in range(iters):
            P, d, c = self.slope(np.exp([u, u - h, u + h]), c_prev)
            c_prev = c[0]
            if best is None or P[0] <= best[1]:
                best = (u, P[0], c[0])
            if d[0] > 0:
                b = u
            else:
                a = u
            curv = (d[2] - d[1]) / (2 * h)
            un = u - d[0] / curv if curv > 0 else 0.5 * (a + b)
            if not a < un < b:
                un = 0.5 * (a + b)
            if abs(un - u) < 1e-12 or b - a < 1e-12:
                u = un
                break
            u = un
        P, _, c = self.slope(np.exp([u]), c_prev)
        if P[0] > best[1]:
            u, P0, c0 = best
            return float(np.exp(u)), float(P0), c0
        return float(np.exp(u)), float(P[0]), c[0]

    def crossing(self, T_in: float, T_out: float, level: float, iters: int = 60) -> float:
        """T between T_in (P < level) and T_out (P > level) where P(T) = level (Newton on ln T)."""
        a, b = np.log(T_in), np.log(T_out)
        u = 0.5 * (a + b)
        c_prev = None
        for _ in range(iters):
            P, d, c = self.slope(np.exp([u]), c_prev)
            c_prev = c[0]
            f = P[0] - level
            if f < 0:
                a = u
            else:
                b = u
            un = u - f / d[0] if d[0] != 0 else 0.5 * (a + b)
            if not min(a, b) < un < max(a, b):
                un = 0.5 * (a + b)
            if abs(un - u) < 1e-12 or abs(b - a) < 1e-12:
                u = un
                break
            u = un
        return float(np.exp(u))
