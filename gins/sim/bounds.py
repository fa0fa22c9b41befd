"""Cramer-Rao bounds of what the clock-offset fits estimate, from a simulated log's own noise model.

The simulator's AHRS errors are three independent first-order Gauss-Markov processes, one per Euler
angle (heading, pitch, roll; time constant ``AHRS_CORRELATION_S``, the RMS in ``sim.ahrs_rms_deg``),
added to the true angles. In Euler coordinates the AHRS stamped ``o`` late reads
``a(t) = euler(t - o) + n(t)``; the Fisher information of ``o`` (and of the fit's other unknowns) is
then that of a linear model with AR(1) noise, exactly: each angle's derivative columns whitened by the
process's own AR(1) at the sample steps, ``(J_k - phi_k J_(k-1)) / sqrt(1 - phi_k^2)`` with
``phi_k = exp(-dt_k / T)``, over its RMS, summed over samples and angles. The gyro is taken as perfect
(its own errors only add), so the bound is a lower bound for any estimator of the lag from the AHRS
against the gyro.
"""

from __future__ import annotations

import json

import numpy as np

from gins import frames
from gins.sim.simulate import AHRS_CORRELATION_S
from gins.units import NS


def _euler_from_nav(heading: np.ndarray, pitch: np.ndarray) -> np.ndarray:
    """(n, 3, 3): the Euler angles' (heading, pitch, roll) change per nav-frame (ENU) small rotation of
    C_b^n = rot_z(pi/2 - heading) rot_y(-pitch) rot_x(roll): the inverse of the matrix whose columns
    are the nav-frame axes of the three elementary rotations (-z; -the pitch axis; the body x axis)."""
    n = len(heading)
    Rz, Ry = frames.rot_z(np.pi / 2 - heading), frames.rot_y(-pitch)
    ex, ey, ez = np.eye(3)
    E = np.stack([np.broadcast_to(-ez, (n, 3)), -(Rz @ ey), np.einsum("nij,njk,k->ni", Rz, Ry, ex)], -1)
    return np.linalg.inv(E)


def _ahrs_lag_problem(lg, nuisances: bool) -> tuple[np.ndarray, np.ndarray] | None:
    """The AHRS lag's linear model in Euler coordinates at the truth, whitened by the simulator's noise
    model (module docstring): (columns (3 n, p), the AHRS's error (3 n,)); the lag first. None for a
    log without an AHRS and a truth, or with a noiseless AHRS."""
    if "ahrs" not in lg or "truth" not in lg or "sim.ahrs_rms_deg" not in lg.meta:
        return None
    sig = np.radians(np.array(json.loads(lg.meta["sim.ahrs_rms_deg"]), dtype=float)[[0, 1, 1]])
    if np.any(sig <= 0):
        return None
    tr, a = lg["truth"], lg["ahrs"]
    t0 = int(tr["t"].iloc[0])
    tt = (tr["t"].to_numpy() - t0) / NS
    delay = json.loads(lg.meta["sim.clock_delay_s"]).get("ahrs", 0.0)
    t = (a["t"].to_numpy() - t0) / NS - delay                          # the samples' true times [s]
    names = ("heading", "pitch", "roll")
    angles = [np.unwrap(np.radians(tr[k].to_numpy())) for k in names]
    eul = np.stack([np.interp(t, tt, x) for x in angles], -1)
    err = np.radians(a[list(names)].to_numpy(dtype=float)) - eul
    err = (err + np.pi) % (2 * np.pi) - np.pi
    cols = [np.stack([np.interp(t, tt, np.gradient(x, tt)) for x in angles], -1)[..., None]]
    if nuisances:
        D = _euler_from_nav(eul[:, 0], eul[:, 1])
        C = frames.euler_to_dcm(eul[:, 0], eul[:, 1], eul[:, 2])
        Ct = frames.euler_to_dcm(*angles)
        h = np.diff(tt)[:, None, None]
        intC = np.concatenate([np.zeros((1, 3, 3)), np.cumsum(0.5 * (Ct[1:] + Ct[:-1]) * h, axis=0)])
        intC = np.stack([np.interp(t, tt, intC[:, i, j]) for i in range(3) for j in range(3)], -1).reshape(-1, 3, 3)
        cols += [D, D * (t - t.mean())[:, None, None], D @ C, -(D @ intC)]
    J = np.concatenate(cols, axis=2)                                      # (n, angle, parameter)
    phi = np.exp(-np.diff(t) / AHRS_CORRELATION_S)

    def white(x):
        f = phi.reshape(-1, *([1] * (x.ndim - 1)))
        w = np.concatenate([x[:1], (x[1:] - f * x[:-1]) / np.sqrt(1 - f**2)])
        return w / sig.reshape(1, 3, *([1] * (x.ndim - 2)))

    return white(J).reshape(-1, J.shape[2]), white(err).reshape(-1)


def ahrs_lag_crb_s(lg, nuisances: bool = True) -> float | None:
    """Cramer-Rao bound [s] (the std) of the AHRS clock offset of a simulated log, from all three
    attitude angles with the simulator's noise model (module docstring).

    Parameters
    ----------
    lg : a log from ``gins.sim.simulate`` with an ``ahrs`` and a ``truth`` stream
    nuisances : also estimate what the AHRS fit estimates beside the lag (``gins.align.lagfit``: a
        level and a mount, 3 angles each; a slow nav-frame rotation and a gyro bias, 3 rates each);
        False: the lag alone, all else known

    Returns None for a log without them or with a noiseless AHRS.
    """
    prob = _ahrs_lag_problem(lg, nuisances)
    if prob is None:
        return None
    Jw, _ = prob
    return float(np.sqrt(np.linalg.pinv(Jw.T @ Jw, rcond=1e-13)[0, 0]))


def ahrs_lag_gls_error_s(lg, nuisances: bool = True) -> float | None:
    """The error [s] (estimate - truth) of the efficient estimate of the AHRS clock offset: the
    generalized least squares of the AHRS's angles against the true ones on the exact noise model
    (the bound's, ``ahrs_lag_crb_s``), linear at the truth. Its RMS over seeds is the bound's; an
    estimator's error against it, seed by seed, is what that estimator loses. None as the bound."""
    prob = _ahrs_lag_problem(lg, nuisances)
    if prob is None:
        return None
    Jw, ew = prob
    return float(np.linalg.lstsq(Jw, ew, rcond=1e-13)[0][0])
