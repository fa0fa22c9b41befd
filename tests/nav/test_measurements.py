"""Every measurement model's H against finite differences of its own innovation, the error applied
through the process model's injection (x_true = x (-) dx), so H's sign convention is checked too."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from gins import frames
from gins.nav.measurements import REGISTRY, innovation
from gins.nav.measurements.base import MP_AOA, MP_AOA_FULL_PITCH, MP_DECLINATION, MP_DIRECTION_STD, MP_SIZE, Z_WIDTH
from gins.nav.process import ins
from gins.nav.state import ins_layout

LAY = ins_layout(15, ("CURRENT", "SPEED_SCALE", "AOA", "HEADING_BIAS"))
Z = {"heading": [2e-5, -1e-5, -4e-5, 0.0], "tilt": [1.0, -0.5, 9.7, 0.4, 0.03], "dr_velocity": [0.3, 0.0, 0.0, 0.0],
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
    z, Rz = np.zeros(Z_WIDTH), np.eye(3) * 1e-4
    z[:len(Z[model])] = Z[model]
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
    # per element, not relative to the largest: the tilt's attitude columns hold terms of 2e-5 (the
    # Earth rate's and the Coriolis acceleration's turn, the lead's) beside g's 7.5, which a bound of
    # 1e-5 of the largest entry could not see. Measured |H - Hfd|: 6e-9 (ATT), 6e-8 (the tilt's VEL:
    # w_en's own dependence on v, left out), 3e-6 in POS (the GPS's 1e-2 m step; the tilt's gravity
    # height gradient, 3.1e-6 m/s^2 per m, left out of its H).
    err = np.abs(H[:dim] - Hfd[:dim])
    pos = np.zeros(n, dtype=bool)
    pos[LAY.e("POS")] = True
    assert err[:, ~pos].max() <= 1.5e-7
    assert err[:, pos].max() <= 6e-6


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


@pytest.mark.parametrize("current", [(0.0, 0.0), (0.2, -0.15)])
@pytest.mark.parametrize("heading_deg", [90.0, 0.0, 225.0])
def test_tilt_innovation_of_a_vehicle_moving_along_its_body_x_is_zero(heading_deg, current):
    """A level vehicle at 0.5 m/s through the water along its body x in a constant current c, no
    bias: the simulator's specific force f = C^T ((2 w_ie + w_en) x v + g_up) for the velocity over
    the ground v = C (s, 0, 0) + c, and the raw rate C^T (w_ie + w_en). The tilt compensated with
    the rate's w x (s, 0, 0) (``tilt.body_acceleration``) leaves the rest of the Coriolis
    acceleration in z, which the innovation takes out with the filter's own v: the Earth's rate's
    other w_ie x (s, 0, 0) (2.6e-5 m/s^2 at 45.78 deg heading east, the same sign at every epoch
    of a leg) and the current's (2 w_ie + w_en) x c (3.6e-5 m/s^2 for c = (0.2, -0.15) m/s: the
    compensation of (s, 0, 0) alone left it)."""
    from gins import earth
    from gins.nav.measurements.tilt import CODE, body_acceleration

    lay = ins_layout(15)
    lat, h, s = np.radians(45.78), 150.0, 0.5
    x = np.zeros(lay.n_nom)
    x[lay.n("ATT")] = frames.euler_to_quat(np.radians(heading_deg), 0.0, 0.0)
    x[lay.n("POS")] = lat, np.radians(126.68), h
    C = frames.euler_to_dcm(np.radians(heading_deg), 0.0, 0.0)
    c = np.array([current[0], current[1], 0.0])
    v = C @ np.array([s, 0.0, 0.0]) + c
    x[lay.n("VEL")] = v
    w_ie, w_en = earth.earth_rate_n(lat), earth.transport_rate_n(lat, h, v)
    f = C.T @ (np.cross(2 * w_ie + w_en, v) + np.array([0.0, 0.0, earth.gravity(lat, h)]))
    w = C.T @ (w_ie + w_en)

    class Speed:   # the speed log's fit: constant speed, known exactly
        @staticmethod
        def speed_fit(t):
            return np.full(len(t), s), np.zeros(len(t)), np.zeros(len(t)), np.zeros(len(t))

    a_b, _, fit, speed = body_acceleration(Speed, np.zeros(1), w[None])
    assert fit.all()
    z = np.r_[f - a_b[0], speed[0], 0.0]
    n = lay.n_err
    y = innovation(CODE, x, np.zeros(n), lay.nom, lay.err, n, z, np.eye(3), np.zeros(MP_SIZE))[0]
    assert np.abs(y[:3]).max() < 1e-9
    # what the compensation of the water-relative motion alone leaves: the Earth's rate's other
    # (C^T w_ie) x (s, 0, 0) and the current's C^T ((2 w_ie + w_en) x c)
    left = np.cross(C.T @ w_ie, [s, 0.0, 0.0]) + C.T @ np.cross(2 * w_ie + w_en, c)
    assert np.abs(left).max() > 1e-5


@pytest.mark.parametrize("lead_s", [0.05, -0.05])
def test_tilt_window_turned_to_its_stamp_with_the_body_rate_against_the_navigation_frame(lead_s):
    """A level vehicle at rest with a gyro bias, its tilt window's samples half an IMU interval off
    the stamp (the magnetometer's stamps off the IMU's grid): ``Tilt.prepare`` turns the mean to
    the stamp with the raw rate, b_g + C^T w_ie here, where the specific force does not turn at all
    (it turns with the body's rate against the navigation frame, 0). The innovation takes the
    difference out: y ~ 0 (without: 1.5e-4 m/s^2, the same sign at every epoch whose window sits
    on the same side of its stamp; while the tilt's Coriolis term left the current observable it
    moved the glider's current by +-0.5 m/s without fixes at a tight allowance, as the
    magnetometer's stamps moved by +-3 us across the IMU's; since, by 0.02 m/s at most)."""
    from gins import earth
    from gins.nav.measurements.tilt import CODE

    lay = ins_layout(15)
    lat, h = np.radians(45.78), 150.0
    x = np.zeros(lay.n_nom)
    C = frames.euler_to_dcm(np.radians(30.0), np.radians(1.0), np.radians(-2.0))
    x[lay.n("ATT")] = frames.dcm_to_quat(C[None])[0]
    x[lay.n("POS")] = lat, np.radians(126.68), h
    bg = np.array([2e-4, -1.5e-4, 3e-4])
    x[lay.n("BG")] = bg
    f = C.T @ np.array([0.0, 0.0, earth.gravity(lat, h)])
    w_raw = bg + C.T @ earth.earth_rate_n(lat)
    z = np.r_[f - np.cross(w_raw, f) * lead_s, 0.0, lead_s]
    n = lay.n_err
    y = innovation(CODE, x, np.zeros(n), lay.nom, lay.err, n, z, np.eye(3), np.zeros(MP_SIZE))[0]
    assert np.abs(y[:3]).max() < 1e-8
    assert np.abs(np.cross(w_raw, f) * lead_s).max() > 1e-4   # what the raw rate's turn leaves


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
