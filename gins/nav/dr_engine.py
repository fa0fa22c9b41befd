"""The dead-reckoning filter loop, compiled: propagate -> predict -> gate -> update -> feed back,
recording at every epoch what the RTS smoother needs (``gins.nav.smoother``).

The epochs are the input samples (heading, speed, depth) and the measurement times, merged
beforehand: every measurement falls on an epoch. The loop is closed (each accepted correction is
fed back into the nominal state), and Phi = I + F dt is exact for this model
(``gins.nav.process.dr``).
"""

from __future__ import annotations

import numpy as np

from gins.kernels import jit
from gins.nav.gating import measure
from gins.nav.process import dr


@jit
def run(t, u, t_m, kind_m, z_m, R_m, x0, P0, q, ln, le, gates, touch, recover_after, mp):
    """The filter over the epochs t [s] (inputs u (n, dr.N_U)) and the measurements (t_m on epochs).

    Returns (out, nis, acc, innov, recoveries, hist): out (n, n_nom) the nominal states after each
    epoch's updates; nis (m,), acc (m,) int8 (1 used, 0 gated, 2 used after a recovery), innov (m, 3)
    the innovations before the update; recoveries (n_kinds, 2) count and time of the first; hist the
    smoother's records (t, Pm, Pp, Phi, dxm, dxp, jump) at every epoch."""
    n = len(t)
    m = len(t_m)
    ns = len(P0)
    n_kinds = len(gates)
    out = np.empty((n, len(x0)))
    nis = np.full(m, np.nan)
    acc = np.full(m, -1, dtype=np.int8)
    innov = np.full((m, 3), np.nan)
    recoveries = np.zeros((n_kinds, 2))
    rejected_run = np.zeros(n_kinds, dtype=np.int64)
    h_Pm = np.empty((n, ns, ns))
    h_Pp = np.empty((n, ns, ns))
    h_Phi = np.empty((n, ns, ns))
    zero = np.zeros((n, ns))
    h_jump = np.zeros((n, ns))
    x = x0.copy()
    P = P0.copy()
    dx = np.zeros(ns)
    eye = np.eye(ns)
    j = 0
    while j < m and t_m[j] < t[0]:
        j += 1
    for k in range(n):
        # --- propagate and predict over the interval ending at epoch k
        Phi = eye.copy()
        if k > 0:
            dt = t[k] - t[k - 1]
            F = dr.system(x, ln, le, u[k - 1], u[k], ns)
            Qd = dr.noise(x, ln, le, u[k - 1], u[k], dt, q, ns)
            x = dr.propagate(x, ln, u[k - 1], u[k], dt)
            Phi = eye + F * dt
            P = Phi @ P @ Phi.T + Qd
            P = 0.5 * (P + P.T)
        h_Pm[k] = P
        h_Phi[k] = Phi
        # --- gate, update and feed back each measurement of the epoch
        while j < m and t_m[j] <= t[k]:
            kind = kind_m[j]
            P, dx, y, dim, nis[j], flag, recovered = measure(
                P, dx, x, ln, le, kind, z_m[j], np.ascontiguousarray(R_m[j]), mp, gates[kind], touch[kind],
                rejected_run, recover_after, h_Pm[k])
            innov[j, :dim] = y[:dim]
            acc[j] = flag
            if recovered:
                if recoveries[kind, 0] == 0:
                    recoveries[kind, 1] = t_m[j]
                recoveries[kind, 0] += 1
            if flag > 0:
                x = dr.inject(x, dx, ln, le)
                h_jump[k] += dx
                dx[:] = 0.0
            j += 1
        h_Pp[k] = P
        out[k] = x
    hist = (t.copy(), h_Pm, h_Pp, h_Phi, zero, zero.copy(), h_jump)
    return out, nis, acc, innov, recoveries, hist


@jit
def apply_corrections(out, ln, le, corr):
    """out[i] (-) corr[i] for each epoch (the smoothed states)."""
    res = out.copy()
    for i in range(len(out)):
        res[i] = dr.inject(res[i].copy(), corr[i], ln, le)
    return res
