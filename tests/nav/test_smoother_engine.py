"""The RTS smoother on the records the dead-reckoning engine writes (not records made in a test),
against a batch least-squares solution of the same problem set up here from its physics.

With the position and the current as the only states the dead reckoning is linear: over an
interval of dt the position moves by dt times the trapezoid of the water-relative velocity
u [sin psi, cos psi] plus the current, the current walks randomly, and each fix measures the
horizontal position. At the equator the local metric is the geodetic one to second order, so a
batch solution in metres (prior, dynamics and measurement residuals over every epoch at once,
the normal equations solved directly) is an independent computation of what the engine's forward
pass plus ``rts_backward`` must give: the same smoothed track, current and covariances.
"""

from __future__ import annotations

import numpy as np
import pytest

from gins import earth
from gins.nav import dr_engine
from gins.nav.filters import _touch_matrix
from gins.nav.measurements.base import MP_SIZE
from gins.nav.measurements.gps import CODE as GPS_CODE
from gins.nav.process import dr
from gins.nav.smoother import rts_backward
from gins.nav.state import dr_layout

N = 61                 # epochs, 1 s apart
SPEED = 0.4            # m/s through the water
HEADING_STD = 0.03     # rad, per sample
SPEED_STD = 0.02       # m/s, per sample
CURRENT_RW = 2e-3      # m/s/sqrt(s)
P0_POS, P0_CUR = 30.0, 0.2   # prior stds [m], [m/s]
FIX_STD = 3.0          # m per axis
FIX_EPOCHS = (0, 15, 16, 30, 45, 60)
LAT0, LON0, H = 0.0, 0.5, -10.0


def _problem(seed: int):
    rng = np.random.default_rng(seed)
    t = np.arange(N, dtype=float)
    u = np.zeros((N, dr.N_U))
    u[:, dr.U_HEADING] = np.cumsum(rng.normal(0.0, 0.2, N))
    u[:, dr.U_SPEED] = SPEED
    u[:, dr.U_HEADING_VAR] = HEADING_STD**2
    u[:, dr.U_SPEED_VAR] = SPEED_STD**2
    u[:, dr.U_HEIGHT] = H
    rn, re = earth.radii(LAT0)
    fixes_en = rng.normal(0.0, 20.0, (len(FIX_EPOCHS), 2)) + np.outer(np.array(FIX_EPOCHS), [0.1, 0.3])
    z = np.zeros((len(FIX_EPOCHS), 3))
    z[:, 0] = LAT0 + fixes_en[:, 1] / (rn + H)
    z[:, 1] = LON0 + fixes_en[:, 0] / ((re + H) * np.cos(LAT0))
    z[:, 2] = H
    return t, u, fixes_en, z


def _engine(t, u, z):
    lay = dr_layout(())
    e = lay.e
    P0 = np.zeros((lay.n_err, lay.n_err))
    P0[e("POS"), e("POS")] = np.diag([P0_POS**2, P0_POS**2, 0.01])
    P0[e("CURRENT"), e("CURRENT")] = np.eye(2) * P0_CUR**2
    q = np.zeros(lay.n_err)
    q[e("CURRENT")] = CURRENT_RW**2
    x0 = np.zeros(lay.n_nom)
    x0[lay.n("POS")] = LAT0, LON0, H
    R = np.zeros((len(z), 3, 3))
    R[:, 0, 0] = R[:, 1, 1] = FIX_STD**2
    R[:, 2, 2] = 1.0
    kinds = np.full(len(z), GPS_CODE, dtype=np.int64)
    gates = np.full(len(_touch_matrix(lay)), 1e12)   # nothing gated
    out, _, acc, _, _, hist = dr_engine.run(t, u, t[list(FIX_EPOCHS)], kinds, z, R, x0, P0, q, lay.nom, lay.err,
                                            gates, _touch_matrix(lay), 10**9, np.zeros(MP_SIZE))
    assert (acc == 1).all()
    _, Pm, Pp, Phi, dxm, dxp, jump = hist
    s, _, _ = rts_backward(Pm, Pp, Phi, dxm, dxp, jump, np.full(N, -1, dtype=np.int64), np.zeros(0, np.int64))
    states = dr_engine.apply_corrections(out, lay.nom, lay.err, s)
    hz = [e("POS").start, e("POS").start + 1, e("CURRENT").start, e("CURRENT").start + 1]
    # Pp holds the smoothed covariances after rts_backward
    return _metric(states, lay), _metric(out, lay), Pp[:, hz][:, :, hz]


def _metric(states, lay) -> np.ndarray:
    """(east, north [m] from the origin, current east, north [m/s]) of nominal states."""
    rn, re = earth.radii(LAT0)
    p, c = lay.n("POS"), lay.n("CURRENT")
    east = (states[:, p.start + 1] - LON0) * (re + H) * np.cos(LAT0)
    north = (states[:, p.start] - LAT0) * (rn + H)
    return np.column_stack([east, north, states[:, c]])


def _g_sigma_g(psi: float) -> np.ndarray:
    """The velocity's covariance from one sample's heading and speed noise (dv/dpsi, dv/du)."""
    gh = SPEED * np.array([np.cos(psi), -np.sin(psi)])
    gs = np.array([np.sin(psi), np.cos(psi)])
    return HEADING_STD**2 * np.outer(gh, gh) + SPEED_STD**2 * np.outer(gs, gs)


def _batch(u, fixes_en):
    """argmin over (east, north, current east, current north) at every epoch, in metres."""
    nx = 4 * N
    rows, rhs = [], []

    def add(A, b, cov):
        L = np.linalg.cholesky(np.linalg.inv(np.atleast_2d(cov)))
        rows.append(L.T @ A)
        rhs.append(L.T @ np.atleast_1d(b))

    A = np.zeros((4, nx))
    A[:, :4] = np.eye(4)
    add(A, np.zeros(4), np.diag([P0_POS**2, P0_POS**2, P0_CUR**2, P0_CUR**2]))
    psi = u[:, dr.U_HEADING]
    for k in range(1, N):
        v_water = 0.5 * SPEED * (np.array([np.sin(psi[k - 1]), np.cos(psi[k - 1])])
                                 + np.array([np.sin(psi[k]), np.cos(psi[k])]))
        A = np.zeros((4, nx))
        A[:, 4 * k:4 * k + 4] = np.eye(4)
        A[:, 4 * (k - 1):4 * k] -= np.eye(4)
        A[0, 4 * (k - 1) + 2] -= 1.0      # dt = 1 s times the current
        A[1, 4 * (k - 1) + 3] -= 1.0
        Q = np.zeros((4, 4))
        Q[:2, :2] = 0.5 * (_g_sigma_g(psi[k - 1]) + _g_sigma_g(psi[k]))
        Q[2:, 2:] = np.eye(2) * CURRENT_RW**2
        add(A, np.concatenate([v_water, [0.0, 0.0]]), Q)
    for i, k in enumerate(FIX_EPOCHS):
        A = np.zeros((2, nx))
        A[0, 4 * k] = A[1, 4 * k + 1] = 1.0
        add(A, fixes_en[i], np.eye(2) * FIX_STD**2)
    A, b = np.vstack(rows), np.concatenate(rhs)
    info = A.T @ A
    cov = np.linalg.inv(info)
    x = cov @ (A.T @ b)
    return x.reshape(N, 4), np.stack([cov[4 * k:4 * k + 4, 4 * k:4 * k + 4] for k in range(N)])


@pytest.mark.parametrize("seed", [0, 1])
def test_engine_records_smooth_to_the_batch_solution(seed):
    t, u, fixes_en, z = _problem(seed)
    est, forward, P = _engine(t, u, z)
    xb, Pb = _batch(u, fixes_en)
    print(f"max |track - batch| {np.abs(est[:, :2] - xb[:, :2]).max():.2e} m, current "
          f"{np.abs(est[:, 2:] - xb[:, 2:]).max():.2e} m/s, covariance {np.abs(P - Pb).max():.2e}; "
          f"forward pass {np.abs(forward[:, :2] - xb[:, :2]).max():.2f} m")
    # measured: 1.1-1.3e-9 m, 1.4-3.5e-11 m/s, 2.9-3.2e-10 (double precision over 61 epochs)
    assert np.abs(est[:, :2] - xb[:, :2]).max() < 3e-9          # m
    assert np.abs(est[:, 2:] - xb[:, 2:]).max() < 1e-10         # m/s
    assert np.abs(P - Pb).max() < 1e-9
    assert np.abs(forward[:, :2] - xb[:, :2]).max() > 1.0      # the forward pass alone is metres off
