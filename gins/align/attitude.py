"""Gyro-integrated attitude for the clock-offset fits: the IMU's own orientation, on its own clock,
at any instant between its samples.

The gyro samples are instantaneous rates ``w_i`` at ``t_i``, taken as linear in time between
samples; over ``[t_i, t_i + tau]`` the body turns by ``theta(tau) = (w_i - b) tau +
(w_(i+1) - w_i) tau^2 / (2 h)`` (h the interval, b a gyro bias), the same formula for the
integration and for the sub-sample interpolation, so the two agree exactly. Coning over one
interval is neglected (second order in the rate change, well below the fits' noise).
"""

from __future__ import annotations

import numpy as np

from gins import frames, kernels

# gyro samples below which the integration runs as Python before its compile is cached: some
# 6 us a sample interpreted, against some 1 s of compile (measured)
INTERPRET_MAX_SAMPLES = 100_000


@kernels.jit
def _integrate(t, w, b):
    n = len(t)
    q = np.empty((n, 4))
    q[0, 0], q[0, 1], q[0, 2], q[0, 3] = 1.0, 0.0, 0.0, 0.0
    for i in range(n - 1):
        h = t[i + 1] - t[i]
        vx = (0.5 * (w[i, 0] + w[i + 1, 0]) - b[0]) * h
        vy = (0.5 * (w[i, 1] + w[i + 1, 1]) - b[1]) * h
        vz = (0.5 * (w[i, 2] + w[i + 1, 2]) - b[2]) * h
        a = np.sqrt(vx * vx + vy * vy + vz * vz)
        c = np.cos(0.5 * a)
        s = np.sin(0.5 * a) / a if a > 1e-12 else 0.5
        dw, dx, dy, dz = c, s * vx, s * vy, s * vz
        pw, px, py, pz = q[i, 0], q[i, 1], q[i, 2], q[i, 3]
        rw = pw * dw - px * dx - py * dy - pz * dz
        rx = pw * dx + px * dw + py * dz - pz * dy
        ry = pw * dy - px * dz + py * dw + pz * dx
        rz = pw * dz + px * dy - py * dx + pz * dw
        nn = np.sqrt(rw * rw + rx * rx + ry * ry + rz * rz)
        q[i + 1, 0], q[i + 1, 1], q[i + 1, 2], q[i + 1, 3] = rw / nn, rx / nn, ry / nn, rz / nn
    return q


def quat_log(q: np.ndarray) -> np.ndarray:
    """Rotation vector [rad] of unit quaternions [w, x, y, z] (the shorter way round), shape (..., 3)."""
    q = np.asarray(q, dtype=float)
    q = np.where(q[..., :1] < 0, -q, q)
    v = q[..., 1:]
    s = np.linalg.norm(v, axis=-1, keepdims=True)
    ang = 2 * np.arctan2(s, q[..., :1])
    k = np.where(s > 1e-12, ang / np.where(s > 1e-12, s, 1.0), 2.0)
    return k * v


def dcm_log(C: np.ndarray) -> np.ndarray:
    """Rotation vector [rad] of rotation matrices, shape (..., 3)."""
    return quat_log(frames.dcm_to_quat(C))


def dcm_exp(v: np.ndarray) -> np.ndarray:
    """Rotation matrix of rotation vectors v [rad], shape (..., 3, 3)."""
    return frames.quat_to_dcm(frames.rotvec_to_quat(v))


class GyroAttitude:
    """The attitude of the IMU body relative to its attitude at the first sample: the DCM
    ``C(t) = C_b(t)^b(t0)`` (body at t to body at t0, ``C(t0) = I``), integrated from
    the gyro less a bias ``b`` [rad/s].

    Parameters
    ----------
    t : (n,) sample times [s], increasing
    w : (n, 3) angular rates [rad/s]
    b : (3,) gyro bias removed before integrating [rad/s]
    """

    def __init__(self, t: np.ndarray, w: np.ndarray, b: np.ndarray | None = None):
        self.t = np.ascontiguousarray(t, dtype=np.float64)
        self.w = np.ascontiguousarray(w, dtype=np.float64)
        self.b = np.zeros(3) if b is None else np.asarray(b, dtype=np.float64)
        with kernels.kernels_for(len(self.t), _integrate, INTERPRET_MAX_SAMPLES):
            self.q = kernels.impl(_integrate)(self.t, self.w, self.b)
        C = frames.quat_to_dcm(self.q)
        # the running integral of C(t) dt [s], for the first-order effect of a bias change
        h = np.diff(self.t)[:, None, None]
        self._C = C
        self._intC = np.concatenate([np.zeros((1, 3, 3)), np.cumsum(0.5 * (C[1:] + C[:-1]) * h, axis=0)])

    def _where(self, tq: np.ndarray):
        i = np.clip(np.searchsorted(self.t, tq, side="right") - 1, 0, len(self.t) - 2)
        h = self.t[i + 1] - self.t[i]
        tau = tq - self.t[i]
        return i, tau, h

    def at(self, tq: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """At times ``tq`` [s]: the DCM C(t) (m, 3, 3), the body rate less the bias (m, 3) [rad/s], and
        the integral of C from t_0 (m, 3, 3) [s]. Outside the samples the end intervals are extended."""
        tq = np.asarray(tq, dtype=np.float64)
        i, tau, h = self._where(tq)
        w0, w1 = self.w[i], self.w[i + 1]
        th = (w0 - self.b) * tau[:, None] + (w1 - w0) * (tau**2 / (2 * h))[:, None]
        q = frames.quat_multiply(self.q[i], frames.rotvec_to_quat(th))
        C = frames.quat_to_dcm(q)
        rate = w0 + (w1 - w0) * (tau / h)[:, None] - self.b
        intC = self._intC[i] + 0.5 * (self._C[i] + C) * tau[:, None, None]
        return C, rate, intC
