"""The profile's ``[imu] mount``: an IMU logged in its own axes, with the mount saying so, gives the
solution of the same IMU logged in the body's (FLU) axes."""

from __future__ import annotations

import copy
import json

import numpy as np
import pytest

from gins import frames
from gins.align import align
from gins.nav.filters import body_axes, run_filter
from gins.sim import simulate
from gins.sim.defaults import SIM_TRUTH

AXES = ["x", "y", "z"]


@pytest.fixture(scope="module")
def aligned():
    lg = simulate("trolley-rect", duration=240.0, seed=21)
    return align(lg, offsets=json.loads(lg.meta["sim.true_offsets_s"])).log


def _in_sensor_axes(lg, mount: np.ndarray):
    """The log with its IMU in the sensor's axes: v^s = (C_s^b)^T v^b, rows v^b C_s^b."""
    out = copy.copy(lg)
    out.streams = dict(lg.streams)
    imu = lg["imu"].copy()
    for k in ("gyro", "accel"):
        cols = [f"{k}_{a}" for a in AXES]
        imu[cols] = imu[cols].to_numpy() @ mount
    out.streams["imu"] = imu
    return out


def _profile_in_sensor_axes(mount_name: str) -> dict:
    """SIM_TRUTH with the mount set and the per-axis constants given on the sensor's axes (the
    sensor's axis i is the body's axis j where C_s^b[j, i] = +-1)."""
    prof = copy.deepcopy(SIM_TRUTH)
    prof["imu"]["mount"] = mount_name
    perm = np.abs(frames.mount_matrix(mount_name)).argmax(axis=0)   # body axis of each sensor axis
    for sensor in ("gyro", "accel"):
        sec = prof["imu"][sensor]
        for key, v in sec.items():
            if isinstance(v, list) and len(v) == 3:
                sec[key] = [v[perm[i]] for i in range(3)]
    return prof


@pytest.mark.parametrize("mount_name", ["frd", "rfu"])
def test_mounted_imu_gives_the_body_frame_solution(aligned, mount_name):
    ref = run_filter(aligned, SIM_TRUTH, "ekf-rk4").nav
    M = frames.mount_matrix(mount_name)
    res = run_filter(_in_sensor_axes(aligned, M), _profile_in_sensor_axes(mount_name), "ekf-rk4").nav
    assert len(res) == len(ref)
    d_head = np.abs(frames.wrap_180(res["heading"].to_numpy() - ref["heading"].to_numpy())).max()
    d_tilt = np.abs(res[["pitch", "roll"]].to_numpy() - ref[["pitch", "roll"]].to_numpy()).max()
    d_pos = np.abs(res[["lat", "lon"]].to_numpy() - ref[["lat", "lon"]].to_numpy()).max() * 111e3
    print(f"{mount_name}: heading {d_head:.2e} deg, pitch/roll {d_tilt:.2e} deg, position {d_pos:.2e} m")
    # measured: 0 for both (the presets' entries are 0 and +-1: the rotated samples are exact)
    assert d_head < 1e-9 and d_tilt < 1e-9 and d_pos < 1e-6
    # the body-axis biases come out the same too
    for s in ("ba", "bg"):
        cols = [f"{s}_{a}" for a in AXES]
        assert np.abs(res[cols].to_numpy() - ref[cols].to_numpy()).max() < 1e-12


def test_body_axes_of_a_permutation_are_exact():
    M = frames.mount_matrix("rfu")   # body x = sensor y, body y = -sensor x
    v = np.array([1.0, 2.0, 3.0])
    assert np.allclose(body_axes(v, M, std=True), [2.0, 1.0, 3.0])
    assert np.allclose(body_axes(v, M, std=False), [2.0, 1.0, 3.0])
    # a general rotation: the diagonal of C diag(v^2) C^T
    C = frames.euler_to_dcm(0.3, -0.2, 0.5)
    assert np.allclose(body_axes(v, C, std=True) ** 2, np.diag(C @ np.diag(v**2) @ C.T))
