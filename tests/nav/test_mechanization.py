"""Mechanization and error model against the simulator's truth and finite differences."""

from __future__ import annotations

import numpy as np
import pytest

from gins import earth, frames
from gins.nav import error_model as em
from gins.nav import mechanization as mech
from gins.nav.attitude import euler_jacobian, euler_of
from gins.nav.state import ins_layout
from gins.sim import simulate
from tests.nav.helpers import fd_system_matrix


def _integrate_clean(lg, rk4=True, hold=True):
    c, tr = lg["imu_clean"], lg["truth"]
    t = (c["t"].to_numpy() - c["t"].iloc[0]) / 1e9
    g = c[["gyro_x", "gyro_y", "gyro_z"]].to_numpy()
    a = c[["accel_x", "accel_y", "accel_z"]].to_numpy()
    x0 = np.zeros(16)
    x0[0:4] = frames.euler_to_quat(*np.radians([tr.heading[0], tr.pitch[0], tr.roll[0]]))
    x0[4:7] = tr[["v_e", "v_n", "v_u"]].to_numpy()[0]
    x0[7], x0[8], x0[9] = np.radians(tr.lat[0]), np.radians(tr.lon[0]), tr.alt[0]
    hold_h = tr["alt"].to_numpy() if hold else np.full(len(t), np.nan)
    out = mech.integrate(x0, t, g, a, 1, rk4, hold_h)
    e = earth.lla_difference_enu(out[:, 7], out[:, 8], out[:, 9], np.radians(tr.lat.to_numpy()),
                                 np.radians(tr.lon.to_numpy()), tr.alt.to_numpy())
    h, p, r = frames.quat_to_euler(out[:, 0:4])
    att = np.stack([frames.wrap_180(np.degrees(h) - tr.heading.to_numpy()), np.degrees(p) - tr.pitch.to_numpy(),
                    frames.wrap_180(np.degrees(r) - tr.roll.to_numpy())], -1)
    return np.hypot(e[:, 0], e[:, 1]).max(), np.abs(att).max()


@pytest.mark.parametrize("scenario", ["trolley-rect", "trolley-line", "glider-sawtooth"])
def test_rk4_reproduces_truth_at_100hz(scenario):
    lg = simulate(scenario, duration=600, imu_rate=100, seed=0)
    horiz, att = _integrate_clean(lg)
    assert horiz < 0.1 and att < 0.01, (horiz, att)


def test_first_order_step_worse_at_one_second():
    lg = simulate("trolley-rect", duration=330, imu_rate=1, seed=0)
    h_rk4, a_rk4 = _integrate_clean(lg, rk4=True)
    h_eul, a_eul = _integrate_clean(lg, rk4=False)
    assert a_eul > 5 * a_rk4 and h_eul > 2 * h_rk4, (a_rk4, a_eul, h_rk4, h_eul)


def test_stationary_imu_stays_put():
    lg = simulate("static-bench", duration=600, imu_rate=100, seed=0, truth_rate=100)
    horiz, att = _integrate_clean(lg, hold=False)
    tr = lg["truth"]
    assert horiz < 1e-3 and att < 1e-5, (horiz, att)
    assert abs(tr["lat"].iloc[-1] - tr["lat"].iloc[0]) < 1e-12


def _random_state(rng):
    x = np.zeros(16)
    x[0:4] = frames.euler_to_quat(rng.uniform(0, 2 * np.pi), rng.uniform(-1.2, 1.2), rng.uniform(-3, 3))
    x[4:7] = rng.normal(0, 2, 3)
    x[7], x[8], x[9] = rng.uniform(-1.3, 1.3), rng.uniform(-3, 3), rng.uniform(-300, 100)
    x[10:13] = rng.normal(0, 0.02, 3)
    x[13:16] = rng.normal(0, 1e-3, 3)
    return x


@pytest.mark.parametrize("seed", [0, 1, 2, 3])
def test_F_equals_finite_difference_jacobian(seed):
    rng = np.random.default_rng(seed)
    x = _random_state(rng)
    gyro, acc = rng.normal(0, 0.1, 3), rng.normal(0, 1, 3) + [0, 0, 9.8]
    big = np.full(3, 1e12)
    F = em.system_matrix(x, acc, big, big, ins_layout(15).err, 15)
    Ffd = fd_system_matrix(x, gyro, acc)
    for i in range(5):
        for j in range(5):
            a, b = F[3 * i:3 * i + 3, 3 * j:3 * j + 3], Ffd[3 * i:3 * i + 3, 3 * j:3 * j + 3]
            scale = max(np.abs(a).max(), np.abs(b).max())
            # the position-position terms are of order v/R (< 1e-6 /s) and depend on where the
            # radii of the metric conversion are taken: compared in absolute terms
            atol = 1e-6 if (i, j) == (0, 0) else 1e-9
            assert np.abs(a - b).max() <= 1e-3 * scale + atol, (i, j, a, b)


def test_F_bias_and_21_state_blocks():
    rng = np.random.default_rng(5)
    x = _random_state(rng)
    T = np.array([50.0, 100.0, 200.0])
    F15 = em.system_matrix(x, np.array([0, 0, 9.8]), T, T * 2, ins_layout(15).err, 15)
    F21 = em.system_matrix(x, np.array([0, 0, 9.8]), T, T * 2, ins_layout(21).err, 21)
    assert np.allclose(np.diag(F15)[9:12], -1 / T) and np.allclose(np.diag(F15)[12:15], -1 / (2 * T))
    assert np.allclose(F21[:15, :15], F15)
    assert np.allclose(F21[3:6, 15:18], F15[3:6, 9:12]) and np.allclose(F21[6:9, 18:21], F15[6:9, 12:15])
    assert np.all(F21[15:, :] == 0)  # random walks


@pytest.mark.parametrize("seed", range(5))
def test_attitude_jacobian_against_finite_differences(seed):
    from scipy.spatial.transform import Rotation

    rng = np.random.default_rng(seed)
    C = frames.euler_to_dcm(rng.uniform(0, 2 * np.pi), rng.uniform(-1.3, 1.3), rng.uniform(-3, 3))
    J = euler_jacobian(C)
    Jfd = np.zeros((3, 3))
    for j in range(3):
        d = np.zeros(3)
        d[j] = 1e-6
        ep = np.array(euler_of(Rotation.from_rotvec(-d).as_matrix() @ C))
        emn = np.array(euler_of(Rotation.from_rotvec(d).as_matrix() @ C))
        Jfd[:, j] = frames.wrap_pi(ep - emn) / 2e-6
    assert np.allclose(J, Jfd, atol=1e-6)
    # the DESIGN section 7 example: 26 deg pitch, phiE = phiN = 0.5 deg, heading 45 deg
    C = frames.euler_to_dcm(np.radians(45), np.radians(26), 0.0)
    assert abs(abs(np.degrees(euler_jacobian(C)[0] @ np.radians([0.5, 0.5, 0]))) - 0.345) < 0.005


def test_compiled_earth_and_quaternion_helpers_equal_the_numpy_api_over_a_grid():
    """One home per formula: the compiled rates and quaternion helpers agree with gins.earth / gins.frames."""
    from gins import earth

    rng = np.random.default_rng(11)
    for lat in np.radians(np.linspace(-85, 85, 35)):
        for h in (-1000.0, 0.0, 5000.0):
            v = rng.normal(0, 3, 3)
            wie, wen = mech.rates(lat, h, v)
            assert np.allclose(wie, earth.earth_rate_n(lat), rtol=1e-14, atol=0)
            assert np.allclose(wen, earth.transport_rate_n(lat, h, v), rtol=1e-14, atol=0)
            assert np.allclose(mech.radii(lat), earth.radii(lat), rtol=1e-15, atol=0)
            assert mech.gravity(lat, h) == pytest.approx(earth.gravity(lat, h), rel=1e-15)
    for _ in range(50):
        p, q = frames.quat_normalize(rng.normal(size=4)), frames.quat_normalize(rng.normal(size=4))
        assert np.allclose(mech.quat_mul(p, q), frames.quat_multiply(p, q), atol=1e-15)
        assert np.allclose(mech.quat_to_dcm(q), frames.quat_to_dcm(q), atol=1e-15)
