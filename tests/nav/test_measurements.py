"""Every measurement model's H against finite differences of its own innovation, the error applied
through the process model's injection (x_true = x (-) dx), so H's sign convention is checked too."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from gins import frames
from gins.nav.measurements import REGISTRY, innovation
from gins.nav.measurements.base import MP_AOA, MP_AOA_FULL_PITCH, MP_DECLINATION, MP_DIRECTION_STD, MP_SIZE
from gins.nav.process import ins
from gins.nav.state import ins_layout

LAY = ins_layout(15, ("CURRENT", "SPEED_SCALE", "AOA", "HEADING_BIAS"))
Z = {"heading": [2e-5, -1e-5, -4e-5, 0.0], "tilt": [1.0, -0.5, 9.7, 0.4], "dr_velocity": [0.3, 0.0, 0.0, 0.0],
     "depth": [-48.0, 0.0, 0.0, 0.0], "gps": [0.3 + 2e-6, 1.5 - 3e-6, 0.0, 0.0],
     "ahrs_heading": [np.radians(37.0), 0.0, 0.0, 0.0]}


def _state(pitch_deg: float) -> np.ndarray:
    x = np.zeros(LAY.n_nom)
    x[LAY.n("ATT")] = frames.euler_to_quat(np.radians(40), np.radians(pitch_deg), np.radians(2))
    x[LAY.n("POS")] = 0.3, 1.5, -50.0
    x[LAY.n("VEL")] = 0.2, 0.1, -0.1
    x[LAY.n("BA")] = 0.01, -0.02, 0.005
    x[LAY.n("BG")] = 2e-4, -3e-4, 1e-4
    x[LAY.n("CURRENT")] = 0.05, -0.02
    x[LAY.n("SPEED_SCALE")] = 0.03
    x[LAY.n("AOA")] = np.radians(3)
    x[LAY.n("HEADING_BIAS")] = np.radians(0.4)
    return x


@pytest.mark.parametrize("pitch", [5.0, -4.0, 20.0, -26.0])   # inside and outside the angle-of-attack taper
@pytest.mark.parametrize("model", [m.name for m in REGISTRY])
def test_H_equals_finite_differences(model, pitch):
    code = next(m.code for m in REGISTRY if m.name == model)
    mp = np.zeros(MP_SIZE)
    mp[MP_DECLINATION], mp[MP_AOA], mp[MP_AOA_FULL_PITCH] = 0.1, np.radians(3), np.radians(10)
    mp[MP_DIRECTION_STD] = 0.01
    x, n = _state(pitch), LAY.n_err
    z, Rz = np.array(Z[model]), np.eye(3) * 1e-4
    _, H, dim, _ = innovation(code, x, np.zeros(n), LAY.nom, LAY.err, n, z, Rz, mp)
    Hfd = np.zeros((3, n))
    step = np.full(n, 1e-7)
    step[LAY.e("POS")] = 1e-2   # metres: 1e-7 m of longitude is lost in the last bits of the radians
    for j in range(n):
        e = np.zeros(n)
        e[j] = step[j]
        xp, xm = ins.inject(x.copy(), -e, LAY.nom, LAY.err), ins.inject(x.copy(), e, LAY.nom, LAY.err)
        yp = innovation(code, xp, np.zeros(n), LAY.nom, LAY.err, n, z, Rz, mp)[0]
        ym = innovation(code, xm, np.zeros(n), LAY.nom, LAY.err, n, z, Rz, mp)[0]
        Hfd[:, j] = (yp - ym) / (2 * step[j])
    scale = max(np.abs(H[:dim]).max(), 1e-3)
    assert np.abs(H[:dim] - Hfd[:dim]).max() <= 1e-5 * scale


def test_heading_innovation_wrapped_after_the_error_estimate():
    """Open loop: the free INS heading (10 deg) minus a large error estimate is compared with the
    compass (340 deg); the innovation must be wrapped after H dx is taken off, not before."""
    from gins.nav.measurements import innovation_of_estimate

    code = next(m.code for m in REGISTRY if m.name == "heading")
    x, n = _state(0.0), LAY.n_err
    x[LAY.n("ATT")] = frames.euler_to_quat(np.radians(10), 0.0, 0.0)
    x[LAY.n("HEADING_BIAS")] = 0.0
    B = np.array([0.0, 2e-5, -4e-5])                       # north and down, no declination
    z = np.zeros(4)
    z[:3] = frames.euler_to_dcm(np.radians(340), 0.0, 0.0).T @ B
    mp = np.zeros(MP_SIZE)
    _, H, _, _ = innovation(code, x, np.zeros(n), LAY.nom, LAY.err, n, z, np.eye(3), mp)
    h = H[0, LAY.e("ATT")]
    dx = np.zeros(n)
    dx[LAY.e("ATT")] = h / (h @ h) * (2 * np.pi - 0.1)     # H dx = 2 pi - 0.1
    y, _, _, _ = innovation_of_estimate(code, x, dx, LAY.nom, LAY.err, n, z, np.eye(3), mp)
    expected = np.radians(30) - (2 * np.pi - 0.1) + 2 * np.pi   # 30 deg - (2 pi - 0.1), wrapped
    assert abs(y[0] - expected) < 1e-9


def test_tilt_still_known_case():
    """Epochs within the hold of a fast one are out, on both sides, and an epoch exactly at the hold's
    distance too (the hold is inclusive); no fast epoch: every epoch in."""
    from gins.nav.measurements.tilt import still

    t = np.arange(10) * 100  # ns
    rate = np.array([0, 0, 0, 0, 50, 0, 0, 0, 0, 40.0])
    assert still(t, rate, 30.0, 150).tolist() == [True, True, True, False, False, False, True, True, False, False]
    assert still(t, rate, 30.0, 200).tolist() == [True, True] + [False] * 8
    assert still(t, rate, 60.0, 200).all()
    assert still(t, rate, 30.0, 0).tolist() == [True] * 4 + [False] + [True] * 4 + [False]


@settings(max_examples=200, deadline=None)
@given(st.lists(st.tuples(st.integers(0, 10_000), st.floats(0, 100)), min_size=1, max_size=40),
       st.floats(0, 100), st.integers(0, 3000))
def test_tilt_still_against_brute_force(pairs, max_rate, hold):
    from gins.nav.measurements.tilt import still

    pairs = sorted(pairs)
    t = np.array([p[0] for p in pairs], dtype=np.int64)
    rate = np.array([p[1] for p in pairs])
    want = [all(abs(int(ti) - int(tj)) > hold for tj, rj in zip(t, rate, strict=True)
                if rj > max_rate) for ti in t]
    assert still(t, rate, max_rate, hold).tolist() == want
