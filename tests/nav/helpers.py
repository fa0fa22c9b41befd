"""Error-state retraction for tests: nominal (+) error and nominal (-) nominal, by their definitions."""

from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation

from gins import frames
from gins.nav import mechanization as mech


def boxplus(x, dx):
    y = x.copy()
    rn, re = mech.radii(x[7])
    y[7] = x[7] + dx[1] / (rn + x[9])
    y[8] = x[8] + dx[0] / ((re + x[9]) * np.cos(x[7]))
    y[9] = x[9] + dx[2]
    y[4:7] = x[4:7] + dx[3:6]
    C = frames.quat_to_dcm(x[0:4])
    y[0:4] = frames.dcm_to_quat(Rotation.from_rotvec(-dx[6:9]).as_matrix() @ C)  # C' = (I - [phi x]) C
    if np.dot(y[0:4], x[0:4]) < 0:
        y[0:4] *= -1
    y[10:13] = x[10:13] + dx[9:12]
    y[13:16] = x[13:16] + dx[12:15]
    return y


def boxminus(y, x):
    dx = np.zeros(15)
    rn, re = mech.radii(x[7])
    dx[1] = (y[7] - x[7]) * (rn + x[9])
    dx[0] = (y[8] - x[8]) * (re + x[9]) * np.cos(x[7])
    dx[2] = y[9] - x[9]
    dx[3:6] = y[4:7] - x[4:7]
    Cy, Cx = frames.quat_to_dcm(y[0:4]), frames.quat_to_dcm(x[0:4])
    dx[6:9] = -Rotation.from_matrix(Cy @ Cx.T).as_rotvec()
    dx[9:12] = y[10:13] - x[10:13]
    dx[12:15] = y[13:16] - x[13:16]
    return dx


def fd_system_matrix(x, gyro, acc, tau=1e-3):
    """d(error rate)/d(error) by central differences in the error and in time."""
    eps = np.array([1.0] * 3 + [1e-2] * 3 + [1e-5] * 3 + [1e-4] * 3 + [1e-6] * 3)
    F = np.zeros((15, 15))

    def err_rate(d):
        xp = boxplus(x, d)
        fwd = boxminus(xp + tau * mech.derivative(xp, gyro, acc), x + tau * mech.derivative(x, gyro, acc))
        bwd = boxminus(xp - tau * mech.derivative(xp, gyro, acc), x - tau * mech.derivative(x, gyro, acc))
        return (fwd - bwd) / (2 * tau)

    for j in range(15):
        d = np.zeros(15)
        d[j] = eps[j]
        F[:, j] = (err_rate(d) - err_rate(-d)) / (2 * eps[j])
    return F
