"""Conventions (DESIGN section 1) against independent computations."""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from gins import earth, frames

angles = st.tuples(st.floats(0, 359.99), st.floats(-89, 89), st.floats(-179.9, 179.9))


@settings(max_examples=200, deadline=None)
@given(angles)
def test_euler_dcm_quat_round_trip(a):
    h, p, r = np.radians(a)
    C = frames.euler_to_dcm(h, p, r)
    assert np.allclose(C @ C.T, np.eye(3), atol=1e-12) and np.isclose(np.linalg.det(C), 1)
    h2, p2, r2 = frames.dcm_to_euler(C)
    assert abs(frames.wrap_pi(h2 - h)) < 1e-9 and abs(p2 - p) < 1e-9 and abs(frames.wrap_pi(r2 - r)) < 1e-9
    q = frames.dcm_to_quat(C)
    assert np.allclose(frames.quat_to_dcm(q), C, atol=1e-12)


def test_convention_by_hand():
    # heading 90 deg: the bow points east; pitch up: the bow rises; roll positive: starboard down
    C = frames.euler_to_dcm(np.radians(90), 0.0, 0.0)
    assert np.allclose(C @ [1, 0, 0], [1, 0, 0], atol=1e-15)
    C = frames.euler_to_dcm(0.0, np.radians(30), 0.0)
    assert np.allclose(C @ [1, 0, 0], [0, np.cos(np.radians(30)), 0.5])
    C = frames.euler_to_dcm(0.0, 0.0, np.radians(10))
    starboard = C @ [0, -1, 0]  # -y is starboard in FLU
    assert starboard[2] < 0


@settings(max_examples=100, deadline=None)
@given(angles)
def test_leveling_and_heading(a):
    h, p, r = np.radians(a)
    C = frames.euler_to_dcm(h, p, r)
    f_b = C.T @ [0, 0, 9.8]
    p2, r2 = frames.level_from_specific_force(f_b)
    assert abs(p2 - p) < 1e-9 and abs(frames.wrap_pi(r2 - r)) < 1e-9
    m_n = np.array([0.0, 2e-5, -4e-5])  # magnetic north, dipping down
    psi = frames.tilt_compensated_heading(C.T @ m_n, p, r, declination=0.0)
    assert abs(frames.wrap_pi(psi - h)) < 1e-9


def test_quaternion_product_matches_dcm():
    rng = np.random.default_rng(0)
    q1, q2 = frames.quat_normalize(rng.standard_normal((2, 4)))
    assert np.allclose(frames.quat_to_dcm(frames.quat_multiply(q1, q2)),
                       frames.quat_to_dcm(q1) @ frames.quat_to_dcm(q2))
    v = np.array([0.1, -0.2, 0.3])
    R = frames.quat_to_dcm(frames.rotvec_to_quat(v))
    from scipy.spatial.transform import Rotation

    assert np.allclose(R, Rotation.from_rotvec(v).as_matrix())


def test_earth_reference_values():
    # WGS-84 normal gravity: 9.7803253359 at the equator, 9.8321849378 at the poles
    assert abs(earth.gravity(0.0, 0.0) - 9.7803253359) < 1e-9
    assert abs(earth.gravity(np.pi / 2, 0.0) - 9.8321849378) < 1e-9
    # free-air gradient ~ -3.086e-6 s^-2
    assert abs((earth.gravity(0.7, 100.0) - earth.gravity(0.7, 0.0)) / 100 + 3.086e-6) < 2e-8
    rn, re = earth.radii(0.0)
    assert abs(re - 6378137.0) < 1e-6 and abs(rn - 6335439.327) < 1e-3
    e = earth.lla_to_enu(np.radians(45.0) + 1e-5, np.radians(10.0), 5.0, np.radians(45.0), np.radians(10.0), 0.0)
    assert abs(e[1] - 1e-5 * earth.radii(np.radians(45.0))[0]) < 1e-3 and abs(e[2] - 5.0) < 1e-3


def test_igrf_rounding_is_below_the_models_own_accuracy():
    """gins.geomag evaluates IGRF at the position rounded to 0.001 deg and the date's day (and
    remembers it): within 1 nT and 0.001 deg of declination of ppigrf at the exact place and time."""
    import datetime as dt

    import ppigrf

    from gins import geomag

    for lat, lon, when in ((8.14173, 84.70901, dt.datetime(2014, 9, 17, 13, 45)),
                           (-62.4567, -58.9876, dt.datetime(2025, 1, 2, 23, 59)),
                           (78.2234, 15.6543, dt.datetime(2019, 7, 1, 0, 1))):
        be, bn, bu = (float(np.ravel(c)[0]) * 1e-9 for c in ppigrf.igrf(lon, lat, 0.0, when))
        got = geomag.field_enu(lat, lon, 0.0, when)
        np.testing.assert_allclose(got, [be, bn, bu], rtol=0, atol=1e-9)
        assert abs(geomag.declination_deg(got) - np.degrees(np.arctan2(be, bn))) < 1e-3


def test_other_conventions_into_ours_known_answers():
    """NED, NWU and FRD vectors into ENU/FLU (one home, frames.C_*: both importers use them)."""
    from gins.io.importers import rosbag, ulog

    assert np.array_equal(frames.C_ENU_NED @ [1, 0, 0], [0, 1, 0])     # north
    assert np.array_equal(frames.C_ENU_NED @ [0, 1, 0], [1, 0, 0])     # east
    assert np.array_equal(frames.C_ENU_NED @ [0, 0, 1], [0, 0, -1])    # down
    assert np.array_equal(frames.C_ENU_NWU @ [1, 0, 0], [0, 1, 0])     # north
    assert np.array_equal(frames.C_ENU_NWU @ [0, 1, 0], [-1, 0, 0])    # west
    assert np.array_equal(frames.C_FLU_FRD @ [0, 1, 0], [0, -1, 0])    # right
    assert np.array_equal(frames.C_FLU_FRD @ [0, 0, 1], [0, 0, -1])    # down
    for C in (frames.C_ENU_NED, frames.C_ENU_NWU, frames.C_FLU_FRD):
        assert np.allclose(C @ C.T, np.eye(3)) and np.isclose(np.linalg.det(C), 1.0)
    assert ulog.C_ENU_NED is frames.C_ENU_NED and rosbag.C_ENU_WORLD["ned"] is frames.C_ENU_NED
    assert rosbag.C_ENU_WORLD["nwu"] is frames.C_ENU_NWU and ulog.C_FRD_FLU is frames.C_FLU_FRD
