"""Euler angles of C_b^n and their Jacobian in the phi-angle error (docs/navigation.md#the-euler-jacobian).

Attitude: with ``C_est = (I - [phi x]) C_true`` the Euler angles of C_est differ
from the true ones by ``J(C) phi`` where J is the full 3x3 Jacobian below (heading,
pitch and roll each depend on all three phi components). Gravity direction: the
bias-corrected specific force at rest is ``C^T g_up + b_a``, so
``z = f - b_a_est - C_est^T g_up = C^T [g_up x] phi - d b_a``.
"""

from __future__ import annotations

import numpy as np

from gins.kernels import jit


@jit
def euler_of(C):
    """heading (0..2 pi), pitch, roll [rad] of C_b^n (docs/conventions.md#attitude-and-euler-angles)."""
    pitch = np.arctan2(C[2, 0], np.sqrt(C[2, 1] ** 2 + C[2, 2] ** 2))
    roll = np.arctan2(C[2, 1], C[2, 2])
    heading = np.arctan2(C[0, 0], C[1, 0]) % (2 * np.pi)
    return heading, pitch, roll


@jit
def euler_jacobian(C):
    """d(heading, pitch, roll)/d(phi) (3, 3) at C for C' = (I - [phi x]) C."""
    J = np.zeros((3, 3))
    a, b = C[0, 0], C[1, 0]
    c0 = C[:, 0]
    # d(first column)/d(phi) = [c0 x]: d C'[:, 0] = -phi x c0 = c0 x phi
    da = np.array([0.0, -c0[2], c0[1]])     # row 0 of [c0 x]... d(C00)/d(phi)
    db = np.array([c0[2], 0.0, -c0[0]])     # d(C10)/d(phi)
    r = a * a + b * b
    for i in range(3):   # rows by element: a row assignment compiles a shape check (``process.ins.core_into``)
        J[0, i] = (b * da[i] - a * db[i]) / r
    # row 2 of C' = row2 - ([phi x] C)[2] = row2 + phi_y C[0] - phi_x C[1]
    d20 = np.array([-C[1, 0], C[0, 0], 0.0])
    d21 = np.array([-C[1, 1], C[0, 1], 0.0])
    d22 = np.array([-C[1, 2], C[0, 2], 0.0])
    cp = np.sqrt(C[2, 1] ** 2 + C[2, 2] ** 2)
    for i in range(3):
        J[1, i] = d20[i] / cp
        J[2, i] = (C[2, 2] * d21[i] - C[2, 1] * d22[i]) / (C[2, 1] ** 2 + C[2, 2] ** 2)
    return J


@jit
def euler_jacobians(C):
    """``euler_jacobian`` for each of (n, 3, 3) DCMs."""
    out = np.empty((C.shape[0], 3, 3))
    for i in range(C.shape[0]):
        J = euler_jacobian(np.ascontiguousarray(C[i]))
        for r in range(3):
            for c in range(3):
                out[i, r, c] = J[r, c]
    return out
