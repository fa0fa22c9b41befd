"""Dead reckoning as a process model: a glider without an IMU, driven by its heading and its speed
through the water (docs/navigation.md, "Dead reckoning").

The nominal state holds the position (lat, lon [rad], h [m]; h follows the depth sensor), the
current (east, north [m/s]) and the optional blocks: the speed scale factor k, the heading bias b
(measured heading = true + b) and the surface drift d (east, north [m/s]). Over the ground the
vehicle moves at

    v = (1 + k) u [sin(psi_m - b), cos(psi_m - b)] + c      flying,
    v = d                                                    drifting at the surface,

with u the horizontal speed through the water and psi_m the measured true heading. The inputs
(``U_*`` columns) are taken at the interval ends and the flying v is integrated by the trapezoid;
whether an interval is spent drifting is the state at its start (``drifting``).

The error state (estimated minus true) has dp/dt = F dx with F = dv/dx: its only non-zero rows
are the position's, so F F = 0 and Phi = I + F dt is exact. The heading and speed noises of each
input sample enter the position as discrete noise, G Sigma G^T dt^2 / 2 per interval end: a sample's
error holds over the half-intervals on both sides of it, so a dive of N samples gathers
N (dt G sigma)^2, as a white per-sample error does.
"""

from __future__ import annotations

import numpy as np

from gins.kernels import jit
from gins.nav.mechanization import radii
from gins.nav.process.position import correct_position
from gins.nav.state import CURRENT, ERR_DIM, HEADING_BIAS, POS, SPEED_SCALE, SURFACE_DRIFT

# the input columns, one row per input sample
U_HEADING = 0      # measured true heading [rad]
U_SPEED = 1        # horizontal speed through the water [m/s], before the scale factor
U_HEADING_VAR = 2  # variance of the heading [rad^2] (the sensor's noise, sideslip)
U_SPEED_VAR = 3    # variance of the horizontal speed [m^2/s^2]
U_SURFACE = 4      # 1: at the surface, moving with the surface drift; 0: flying (or drift not modelled)
U_HEIGHT = 5       # -depth [m]
N_U = 6


@jit
def velocity(x, ln, u):
    """Velocity over the ground (east, north) [m/s] of the vehicle flying with the inputs u: its
    speed through the water along the corrected heading, plus the current."""
    v = np.zeros(2)
    s = u[U_SPEED]
    if ln[SPEED_SCALE] >= 0:
        s *= 1.0 + x[ln[SPEED_SCALE]]
    psi = u[U_HEADING]
    if ln[HEADING_BIAS] >= 0:
        psi -= x[ln[HEADING_BIAS]]
    c = ln[CURRENT]
    v[0] = s * np.sin(psi) + x[c]
    v[1] = s * np.cos(psi) + x[c + 1]
    return v


@jit
def drifting(ln, u0):
    """Whether the interval starting at inputs u0 is spent drifting at the surface: the vehicle's
    state at the interval's start holds over it (a sample-and-hold: a fix that opens a dive's
    window, or the last sample at the surface, decides the interval that follows it)."""
    return u0[U_SURFACE] > 0.5 and ln[SURFACE_DRIFT] >= 0


@jit
def propagate(x, ln, u0, u1, dt):
    """The nominal state after dt [s] from inputs u0 to u1: the surface drift, or the trapezoid of
    the flying ground velocity."""
    if drifting(ln, u0):
        v = x[ln[SURFACE_DRIFT]:ln[SURFACE_DRIFT] + 2].copy()
    else:
        v = 0.5 * (velocity(x, ln, u0) + velocity(x, ln, u1))
    p = ln[POS]
    rn, re = radii(x[p])
    h = x[p + 2]
    x[p] += v[1] * dt / (rn + h)
    x[p + 1] += v[0] * dt / ((re + h) * np.cos(x[p]))
    x[p + 2] = u1[U_HEIGHT]
    return x


@jit
def _jacobian(x, ln, le, u, F, w):
    """Add w * dv/dx of the flying velocity (its Jacobian in the error state) into F's position rows."""
    e = le[POS]
    k = x[ln[SPEED_SCALE]] if ln[SPEED_SCALE] >= 0 else 0.0
    psi = u[U_HEADING] - (x[ln[HEADING_BIAS]] if ln[HEADING_BIAS] >= 0 else 0.0)
    c = le[CURRENT]
    F[e, c] += w
    F[e + 1, c + 1] += w
    if le[SPEED_SCALE] >= 0:
        F[e, le[SPEED_SCALE]] += w * u[U_SPEED] * np.sin(psi)
        F[e + 1, le[SPEED_SCALE]] += w * u[U_SPEED] * np.cos(psi)
    if le[HEADING_BIAS] >= 0:
        s = (1.0 + k) * u[U_SPEED]
        F[e, le[HEADING_BIAS]] -= w * s * np.cos(psi)
        F[e + 1, le[HEADING_BIAS]] += w * s * np.sin(psi)


@jit
def system(x, ln, le, u0, u1, n):
    """F (n, n) over an interval: d(drift)/d(drift) at the surface; else the mean of the flying
    velocity's Jacobians at the interval's two ends (as the trapezoid)."""
    F = np.zeros((n, n))
    if drifting(ln, u0):
        e, d = le[POS], le[SURFACE_DRIFT]
        F[e, d] = 1.0
        F[e + 1, d + 1] = 1.0
        return F
    _jacobian(x, ln, le, u0, F, 0.5)
    _jacobian(x, ln, le, u1, F, 0.5)
    return F


@jit
def _input_noise(x, ln, u, Q, e, w):
    """Add w * G Sigma G^T: the position-rate covariance of one sample's heading and speed errors."""
    k = x[ln[SPEED_SCALE]] if ln[SPEED_SCALE] >= 0 else 0.0
    psi = u[U_HEADING] - (x[ln[HEADING_BIAS]] if ln[HEADING_BIAS] >= 0 else 0.0)
    s = (1.0 + k) * u[U_SPEED]
    gh = np.array([s * np.cos(psi), -s * np.sin(psi)])                     # d v / d psi
    gs = np.array([(1.0 + k) * np.sin(psi), (1.0 + k) * np.cos(psi)])      # d v / d u
    for i in range(2):
        for j in range(2):
            Q[e + i, e + j] += w * (gh[i] * gh[j] * u[U_HEADING_VAR] + gs[i] * gs[j] * u[U_SPEED_VAR])


@jit
def noise(x, ln, le, u0, u1, dt, q, n):
    """The discrete process noise Qd (n, n) over dt [s]: the inputs' noise in the position (when
    flying), and the random walks of the other blocks (``q`` their densities per error state)."""
    Qd = np.zeros((n, n))
    for i in range(n):
        Qd[i, i] = q[i] * dt
    if not drifting(ln, u0):
        e = le[POS]
        _input_noise(x, ln, u0, Qd, e, 0.5 * dt * dt)
        _input_noise(x, ln, u1, Qd, e, 0.5 * dt * dt)
    return Qd


@jit
def inject(x, dx, ln, le):
    """x_true = x_est (-) dx: the position corrected in metres, every other block subtracted."""
    correct_position(x, ln[POS], dx, le[POS])
    for b in range(len(ln)):
        if b != POS and ln[b] >= 0:
            d = le[b]
            k = ERR_DIM[b]
            x[ln[b]:ln[b] + k] -= dx[d:d + k]
    return x
