"""PX4 ULog import: the FRD/NED -> FLU/ENU conversions on cases with a known answer, and the importer
end to end on the two real logs (checked against the autopilot's own attitude)."""

from __future__ import annotations

import datetime as dt
import json
import random
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from gins import frames
from gins.errors import InputError
from gins.io import read_log
from gins.io.importers.ulog import first_of_repeats, frd_to_flu, ned_to_enu, px4_quat_to_ours, read_ulog
from gins.units import NS

pytest.importorskip("pyulog")
REAL = Path(__file__).resolve().parents[2].parent / "shared" / "realdata" / "px4-ulog"
G = 9.80665
_angles = dict(yaw=st.floats(-180, 180), pitch=st.floats(-85, 85), roll=st.floats(-180, 180))


def _px4_quat(yaw, pitch, roll):
    """PX4's q (FRD -> NED) of aerospace Z-Y-X Euler angles [deg], by the half-angle product formula
    (an independent route: no DCM, no gins.frames)."""
    y, p, r = np.radians([yaw, pitch, roll]) / 2
    cy, sy, cp, sp, cr, sr = np.cos(y), np.sin(y), np.cos(p), np.sin(p), np.cos(r), np.sin(r)
    return np.array([cr * cp * cy + sr * sp * sy, sr * cp * cy - cr * sp * sy,
                     cr * sp * cy + sr * cp * sy, cr * cp * sy - sr * sp * cy])


@settings(max_examples=200, deadline=None)
@given(**_angles)
def test_px4_attitude_to_marine_euler(yaw, pitch, roll):
    """PX4's yaw/pitch/roll (NED, FRD) are our heading/pitch/roll: same signs, same meaning."""
    q = px4_quat_to_ours(_px4_quat(yaw, pitch, roll))
    h, p, r = np.degrees(frames.quat_to_euler(q))
    assert frames.wrap_180(h - yaw) == pytest.approx(0, abs=1e-7)
    assert p == pytest.approx(pitch, abs=1e-7)
    assert frames.wrap_180(r - roll) == pytest.approx(0, abs=1e-7)


def test_px4_attitude_known_axes():
    """Nose east, level: body forward is east, body left is north, body up is up (ENU)."""
    C = frames.quat_to_dcm(px4_quat_to_ours(_px4_quat(90, 0, 0)))
    np.testing.assert_allclose(C @ [1, 0, 0], [1, 0, 0], atol=1e-12)
    np.testing.assert_allclose(C @ [0, 1, 0], [0, 1, 0], atol=1e-12)
    np.testing.assert_allclose(C @ [0, 0, 1], [0, 0, 1], atol=1e-12)
    # nose north, pitched up 30 deg: the nose points north and up
    C = frames.quat_to_dcm(px4_quat_to_ours(_px4_quat(0, 30, 0)))
    np.testing.assert_allclose(C @ [1, 0, 0], [0, np.cos(np.radians(30)), 0.5], atol=1e-12)
    # right wing down 20 deg: the left wing (body +y) rises
    C = frames.quat_to_dcm(px4_quat_to_ours(_px4_quat(0, 0, 20)))
    assert (C @ [0, 1, 0])[2] == pytest.approx(np.sin(np.radians(20)), abs=1e-12)


@settings(max_examples=200, deadline=None)
@given(pitch=st.floats(-80, 80), roll=st.floats(-170, 170))
def test_frd_specific_force_levels_in_flu(pitch, roll):
    """At rest an FRD accelerometer reads g [sin(theta), -sin(phi)cos(theta), -cos(phi)cos(theta)]; in FLU
    our static leveling gives back theta and phi."""
    th, ph = np.radians([pitch, roll])
    f_frd = G * np.array([np.sin(th), -np.sin(ph) * np.cos(th), -np.cos(ph) * np.cos(th)])
    p, r = frames.level_from_specific_force(frd_to_flu(f_frd))
    assert np.degrees(p) == pytest.approx(pitch, abs=1e-9)
    assert np.degrees(r) == pytest.approx(roll, abs=1e-9)


def test_frd_rates_and_ned_vectors():
    # turning right (yaw rate + about FRD z, down) is a negative rate about FLU z (up)
    np.testing.assert_allclose(frd_to_flu([0.1, 0.2, 0.3]), [0.1, -0.2, -0.3])
    np.testing.assert_allclose(frd_to_flu(np.array([[0, 0, 1.0]] * 2)), [[0, 0, -1.0]] * 2)
    np.testing.assert_allclose(ned_to_enu([1.0, 2.0, 3.0]), [2.0, 1.0, -3.0])
    # a roll rate about the nose is the same in both frames; a pitch-up rate is + about FRD y, - about FLU y
    np.testing.assert_allclose(frd_to_flu([0.0, 0.5, 0.0]), [0.0, -0.5, 0.0])


def _real(name: str) -> Path:
    p = REAL / name
    if not p.exists():
        pytest.skip(f"real data not present: {p}")
    return p


@pytest.fixture(scope="module")
def sample():
    return read_ulog(_real("sample.ulg"))


class _FakeULog:
    """What read_ulog reads of pyulog's ULog, built by hand: a level vehicle at PX4 yaw 94 deg for
    10 s, a GPS whose first 3D fix comes at 5 s (UTC known), and the parameters given."""

    def __init__(self, params: dict, info: dict | None = None, origin_us: float | None = None,
                 eph_before_3s: float = 2.0):
        n = 1000
        t = 1_000_000 + np.arange(n) * 10_000.0          # us since boot, 100 Hz
        q = _px4_quat(94.0, 0.0, 0.0)
        sc = {"timestamp": t, "gyro_integral_dt": np.full(n, 10_000.0)}
        for i, v in enumerate((0.0, 0.0, 0.0)):
            sc[f"gyro_rad[{i}]"] = np.full(n, v)
        for i, v in enumerate((0.0, 0.0, -G)):
            sc[f"accelerometer_m_s2[{i}]"] = np.full(n, v)
        att = {"timestamp": t, **{f"q[{i}]": np.full(n, q[i]) for i in range(4)}}
        tg = t[::20]
        k = len(tg)
        gps = {"timestamp": tg, "time_utc_usec": tg + 1.6e15, "latitude_deg": np.full(k, 63.4),
               "longitude_deg": np.full(k, 10.4), "altitude_msl_m": np.full(k, 100.0),
               "fix_type": np.where(tg < 6_000_000, 0, 3), "eph": np.where(tg < 3_000_000, eph_before_3s, 2.0),
               "epv": np.full(k, 4.0)}
        mk = lambda name, d: type("D", (), {"name": name, "multi_id": 0, "data": d})()  # noqa: E731
        self.data_list = [mk("sensor_combined", sc), mk("vehicle_attitude", att), mk("vehicle_gps_position", gps)]
        if origin_us is not None:   # ekf2's origin set at origin_us (nan: never), as vehicle_local_position says
            on = tg >= origin_us
            self.data_list.append(mk("vehicle_local_position", {
                "timestamp": tg, "xy_global": on.astype(np.uint8),
                "ref_timestamp": np.where(on, origin_us if np.isfinite(origin_us) else 0, 0).astype(np.uint64)}))
        self.initial_parameters = params
        self.msg_info_dict = info or {}
        self.has_data_appended = True
        self.file_corruption = False


def _fake_read(tmp_path, monkeypatch, params, **kw):
    from gins.io.importers import ulog

    monkeypatch.setattr(ulog, "_open", lambda path: _FakeULog(params, **kw))
    p = tmp_path / "fake.ulg"
    p.write_bytes(b"ULog")
    return read_ulog(p)


def test_declination_fixed_by_the_parameter_is_taken_out(tmp_path, monkeypatch):
    """EKF2_DECL_TYPE bit 0 clear: ekf2 applied EKF2_MAG_DECL = 4 throughout; the yaw 94 is magnetic 90,
    so that the report adds our own declination (like for like with our heading)."""
    lg = _fake_read(tmp_path, monkeypatch, {"EKF2_DECL_TYPE": 6, "EKF2_MAG_DECL": 4.0})
    a = lg["ahrs"]
    assert lg.stream_meta["ahrs"]["heading_reference"] == "magnetic"
    np.testing.assert_allclose(a["heading"], 90.0, atol=1e-9)
    np.testing.assert_allclose(a[["pitch", "roll"]].to_numpy(), 0.0, atol=1e-9)
    h, _, _ = frames.quat_to_euler(a[["qw", "qx", "qy", "qz"]].to_numpy())    # the quaternion turned too
    np.testing.assert_allclose(np.degrees(h), 90.0, atol=1e-9)
    assert float(lg.meta["declination_deg"]) == 4.0 and lg.meta["declination_source"] == "EKF2_MAG_DECL"
    # the Q estimator without ATT_MAG_DECL_A: the same with ATT_MAG_DECL
    lg = _fake_read(tmp_path, monkeypatch, {"SYS_MC_EST_GROUP": 1, "ATT_MAG_DECL": -2.5, "ATT_MAG_DECL_A": 0,
                                            "EKF2_MAG_DECL": 4.0, "EKF2_DECL_TYPE": 7})
    assert lg.stream_meta["ahrs"]["heading_reference"] == "magnetic"
    np.testing.assert_allclose(lg["ahrs"]["heading"], 96.5, atol=1e-9)


def test_declination_from_the_field_model_after_the_first_fix(tmp_path, monkeypatch):
    """EKF2_DECL_TYPE bit 0 set: before the first 3D fix (6 s) ekf2 applied EKF2_MAG_DECL = 4, from it
    the field model's at its position: the stream is true throughout, the samples before the fix moved
    to IGRF's declination at 63.4 N 10.4 E (2020-09-13: 4.03 deg, from ppigrf directly below)."""
    import ppigrf

    lg = _fake_read(tmp_path, monkeypatch, {"EKF2_DECL_TYPE": 7, "EKF2_MAG_DECL": 4.0})
    a = lg["ahrs"]
    assert lg.stream_meta["ahrs"]["heading_reference"] == "true"
    when = dt.datetime.fromtimestamp(lg["gps"]["t"].iloc[0] / NS, dt.UTC).replace(tzinfo=None)
    be, bn, _ = ppigrf.igrf(10.4, 63.4, 0.0, when)
    igrf = float(np.degrees(np.arctan2(np.ravel(be)[0], np.ravel(bn)[0])))
    assert igrf == pytest.approx(4.03, abs=0.01)
    assert float(lg.meta["declination_deg"]) == pytest.approx(igrf, abs=0.01)
    before = a["t"] < lg["gps"].loc[lg["gps"]["fix"] >= 0, "t"].iloc[0]   # the first 3D fix (none: fix -1)
    assert before.sum() == 500
    np.testing.assert_allclose(a.loc[before, "heading"], 94.0 - 4.0 + igrf, atol=0.01)
    np.testing.assert_allclose(a.loc[~before, "heading"], 94.0, atol=1e-9)
    # eph (2 m) is the per-axis std, as PX4 fuses it: h_std 2 m, the sigma per axis of gins.nav.measurements.gps
    assert (lg["gps"].loc[lg["gps"]["fix"] >= 0, "h_std"] == 2.0).all()
    # without a GPS fix the parameter stays what was applied: magnetic
    from gins.io.importers.ulog import autopilot_declination

    assert autopilot_declination({"EKF2_DECL_TYPE": 7, "EKF2_MAG_DECL": 4.0})[1:] == (4.0, "EKF2_MAG_DECL", True)
    assert autopilot_declination({"EKF2_DECL_TYPE": 2})[3] is False
    assert autopilot_declination({})[0] == "unknown"


def test_sample_ulg_streams_and_metadata(sample):
    lg = sample
    assert sorted(lg.streams) == ["ahrs", "imu", "mag"]  # no GPS, no barometer sample, no airspeed
    assert len(lg["imu"]) == 17070 and len(lg["ahrs"]) == 6461
    assert len(lg["mag"]) == 5997  # each magnetometer sample once (sensor_combined repeats them)
    assert lg.meta["declination_deg"] == "0.0" and lg.meta["declination_source"] == "ATT_MAG_DECL"
    assert lg.stream_meta["ahrs"]["heading_reference"] == "magnetic"
    assert lg.meta["time_base"].startswith("boot")
    assert json.loads(lg.stream_meta["imu"]["mount"]) == [[1, 0, 0], [0, -1, 0], [0, 0, -1]]
    span = (lg["imu"]["t"].iloc[-1] - lg["imu"]["t"].iloc[0]) / NS
    assert span == pytest.approx(68.88, abs=0.01)
    assert np.median(np.diff(lg["imu"]["t"])) == 4_000_000  # 250 Hz
    b = np.linalg.norm(lg["mag"][["mag_x", "mag_y", "mag_z"]].to_numpy(), axis=1)
    assert 4.6e-5 < np.median(b) < 5.0e-5  # 0.48 gauss in tesla
    for df in lg.streams.values():
        assert df["t"].is_monotonic_increasing and df["t"].dtype == np.int64


def _gyro_vs_attitude(lg, lag_ns: int = 0):
    """Body rates [rad/s] from the autopilot's attitude differences (its stamps moved by ``lag_ns``)
    beside the gyro at the same times."""
    a, imu = lg["ahrs"], lg["imu"]
    C = frames.quat_to_dcm(a[["qw", "qx", "qy", "qz"]].to_numpy())
    t = (a["t"].to_numpy() + lag_ns) / NS
    D = np.einsum("kji,kjl->kil", C[:-1], C[1:])  # C_k^T C_k+1 = I + [w dt x]
    dt_ = np.diff(t)
    w = np.stack([D[:, 2, 1] - D[:, 1, 2], D[:, 0, 2] - D[:, 2, 0], D[:, 1, 0] - D[:, 0, 1]], -1) / 2 / dt_[:, None]
    tm = (t[:-1] + t[1:]) / 2
    ti = imu["t"].to_numpy() / NS
    g = np.stack([np.interp(tm, ti, imu[c]) for c in ("gyro_x", "gyro_y", "gyro_z")], -1)
    ok = (dt_ > 0.005) & (dt_ < 0.03)
    return w[ok], g[ok]


def test_sample_ulg_gyro_agrees_with_the_autopilots_attitude(sample):
    """The converted gyro against the rates implied by the converted attitude: a sign or axis error in
    either shows as a slope of -1 or a correlation near 0. The attitude is stamped about 7 ms after the
    gyro (the estimator's latency; gins align measures -7.3 ms): at the best lag of a 1 ms search the
    correlations are 0.999, 0.997, 0.999 and the slopes 1.00, 0.99, 0.99."""
    lags = np.arange(-20, 21) * 1_000_000
    score = []
    for lag in lags:
        w, g = _gyro_vs_attitude(sample, lag)
        score.append(min(np.corrcoef(g[:, k], w[:, k])[0, 1] for k in range(3)))
    best = int(lags[int(np.argmax(score))])
    assert -15_000_000 <= best <= 0
    w, g = _gyro_vs_attitude(sample, best)
    for k in range(3):
        slope = np.polyfit(g[:, k], w[:, k], 1)[0]
        assert np.corrcoef(g[:, k], w[:, k])[0, 1] > 0.99
        assert slope == pytest.approx(1.0, abs=0.03)


def test_sample_ulg_accel_and_mag_agree_with_the_autopilot(sample):
    """Static leveling of the converted accelerometer and the tilt-compensated heading of the converted
    magnetometer against the autopilot (declination 0): a frame error is tens of degrees; measured
    0.11/0.01 deg (pitch/roll, first 2 s at rest) and a median heading difference of -0.16 deg."""
    lg = sample
    imu, a, mag = lg["imu"], lg["ahrs"], lg["mag"]
    t0 = imu["t"].iloc[0]
    still = imu[(imu["t"] > t0 + NS // 10) & (imu["t"] < t0 + 2 * NS)]
    p, r = frames.level_from_specific_force(still[["accel_x", "accel_y", "accel_z"]].to_numpy().mean(0))
    ref = a[(a["t"] > t0 + NS // 10) & (a["t"] < t0 + 2 * NS)]
    assert np.degrees(p) - ref["pitch"].mean() == pytest.approx(0, abs=0.25)
    assert np.degrees(r) - ref["roll"].mean() == pytest.approx(0, abs=0.1)
    ta, tm = a["t"].to_numpy(), mag["t"].to_numpy()
    P = np.interp(tm, ta, np.radians(a["pitch"]))
    R = np.interp(tm, ta, np.radians(a["roll"]))
    h = np.degrees(frames.tilt_compensated_heading(mag[["mag_x", "mag_y", "mag_z"]].to_numpy(), P, R))
    ref_h = np.interp(tm, ta, np.degrees(np.unwrap(np.radians(a["heading"]))))
    assert np.median(frames.wrap_180(h - ref_h)) == pytest.approx(0, abs=0.35)


PX4_1_11_2 = {"ver_sw_release": 0x010B02FF}   # 1.11.2, the release of sample_log_small.ulg
PX4_1_13_0 = {"ver_sw_release": 0x010D00FF}


def _turned_before(lg) -> int:
    """How many ahrs samples the importer turned from the parameter (4 deg) onto IGRF's declination:
    the fake's yaw is 94 throughout; a sample left alone stays 94."""
    return int((np.abs(lg["ahrs"]["heading"].to_numpy() - 94.0) > 1e-6).sum())


def test_ekf2_up_to_1_11_takes_the_field_model_at_its_origin(tmp_path, monkeypatch):
    """PX4 1.11's ekf2 (PX4-ECL Release_v1.11, Ekf::getMagDeclination) applies its field model's declination
    only once _NED_origin_initialised (its GPS checks passed), not at the first fix: here the origin at 8 s
    (vehicle_local_position.xy_global, ref_timestamp), the first 3D fix at 6 s: 700 samples (1-8 s) were on
    EKF2_MAG_DECL, not 500."""
    params = {"EKF2_DECL_TYPE": 7, "EKF2_MAG_DECL": 4.0}
    lg = _fake_read(tmp_path, monkeypatch, params, info=PX4_1_11_2, origin_us=8_000_000.0)
    assert lg.stream_meta["ahrs"]["heading_reference"] == "true"
    assert _turned_before(lg) == 700
    # the origin never set in the log: the parameter applied throughout, taken out (magnetic)
    lg = _fake_read(tmp_path, monkeypatch, params, info=PX4_1_11_2, origin_us=float("nan"))
    assert lg.stream_meta["ahrs"]["heading_reference"] == "magnetic"
    np.testing.assert_allclose(lg["ahrs"]["heading"], 90.0, atol=1e-9)
    assert float(lg.meta["declination_deg"]) == 4.0 and lg.meta["declination_source"] == "EKF2_MAG_DECL"
    # from 1.12 (ECL 4c2355a: 'a rough 2D fix is still sufficient to lookup declination') the first fix
    # with fix_type >= 2 counts even before the origin: 500 samples, the origin never set or not
    for origin in (float("nan"), 8_000_000.0):
        lg = _fake_read(tmp_path, monkeypatch, params, info=PX4_1_13_0, origin_us=origin)
        assert lg.stream_meta["ahrs"]["heading_reference"] == "true"
        assert _turned_before(lg) == 500


def test_q_estimator_takes_the_field_model_at_the_first_gps_under_20_m(tmp_path, monkeypatch):
    """AttitudeEstimatorQ with ATT_MAG_DECL_A: every GPS message with eph < 20 m sets the declination,
    fix_type not looked at: eph 50 m before 3 s, 2 m after (the 3D fix only at 6 s): 200 samples turned."""
    params = {"SYS_MC_EST_GROUP": 1, "ATT_MAG_DECL": 4.0, "ATT_MAG_DECL_A": 1}
    lg = _fake_read(tmp_path, monkeypatch, params, eph_before_3s=50.0)
    assert lg.stream_meta["ahrs"]["heading_reference"] == "true"
    assert _turned_before(lg) == 200


def test_sample_log_small_streams_gps_utc():
    lg = read_ulog(_real("sample_log_small.ulg"))
    assert sorted(lg.streams) == ["ahrs", "baro", "gps", "imu", "mag", "speed"]
    assert lg.meta["time_base"].startswith("utc")
    start = dt.datetime.fromtimestamp(lg.t0() / NS, dt.UTC)
    assert start.strftime("%Y-%m-%d %H:%M") == "2021-04-21 06:30"  # from vehicle_gps_position.time_utc_usec
    # EKF2_DECL_TYPE 7 (bit 0) on PX4 1.11.2: ekf2 takes its field model's declination once its origin
    # is set, which it never was in these 6.5 s (vehicle_local_position.xy_global 0 throughout; the GPS's
    # eph 3.2 m above EKF2_REQ_EPH 3 m): EKF2_MAG_DECL (3.9908, saved at an earlier place) applied
    # throughout, taken out: the stream is magnetic
    assert float(lg.meta["px4.EKF2_MAG_DECL"]) == pytest.approx(3.9908, abs=1e-4)
    assert float(lg.meta["px4.EKF2_DECL_TYPE"]) == 7
    assert float(lg.meta["declination_deg"]) == pytest.approx(3.9908, abs=1e-4)
    assert lg.meta["declination_source"] == "EKF2_MAG_DECL"
    assert lg.stream_meta["ahrs"]["heading_reference"] == "magnetic"
    g = lg["gps"]
    assert len(g) == 32
    first = g.iloc[0]
    # lat/lon 1e-7 deg, alt_ellipsoid mm (106766), eph/epv m (3.26, 6.984) in the file
    assert first["lat"] == pytest.approx(63.4170622, abs=1e-9) and first["lon"] == pytest.approx(10.4082151, abs=1e-9)
    assert first["alt"] == pytest.approx(106.766, abs=1e-6)
    assert first["h_std"] == pytest.approx(3.26, abs=1e-5) and first["v_std"] == pytest.approx(6.984, abs=1e-5)
    assert (g["fix"] == 0).all()  # 3D fixes
    assert json.loads(lg.stream_meta["baro"]["units"]) == {"alt": "m", "pressure": "Pa"}
    assert lg["baro"]["pressure"].iloc[0] == pytest.approx(100294.49, abs=0.01)
    assert len(lg["speed"]) == 595
    # at rest on the ground: the accelerometer levels to the autopilot's pitch/roll (measured 0.02/0.07 deg)
    p, r = frames.level_from_specific_force(lg["imu"][["accel_x", "accel_y", "accel_z"]].to_numpy().mean(0))
    assert np.degrees(p) == pytest.approx(lg["ahrs"]["pitch"].mean(), abs=0.1)
    assert np.degrees(r) == pytest.approx(lg["ahrs"]["roll"].mean(), abs=0.15)


def test_instance_and_raw_imu():
    path = _real("sample_log_small.ulg")
    lg = read_ulog(path, raw_imu=True, instance=1)
    assert "px4_board" == lg.stream_meta["imu"]["frame_id"] and "instance 1/1" in lg.stream_meta["imu"]["topic_px4"]
    assert len(lg["imu"]) >= 5
    with pytest.raises(InputError, match=r"sensor_gyro has instance\(s\) 0, 1, 2, not 5"):
        read_ulog(path, raw_imu=True, instance=5)


def test_an_instance_no_topic_has_is_said(realdata):
    """--instance N on a log whose topics have one instance each: the warning says N was not used."""
    lg = read_ulog(realdata / "px4-ulog" / "sample.ulg", instance=5)
    assert any("--instance 5 not used" in p for p in lg.problems)
    assert not any("--instance" in p for p in read_ulog(realdata / "px4-ulog" / "sample.ulg").problems)


def test_cli_import_ulog(tmp_path, run):
    src = _real("sample.ulg")
    out = tmp_path / "s.mcap"
    code, text, err = run("import", "ulog", src, "-o", out)
    assert code == 0, err
    assert "streams ahrs, imu, mag" in text and "declination 0 deg (ATT_MAG_DECL)" in text
    lg = read_log(out)
    assert lg.meta["declination_deg"] == "0.0"
    assert lg.stream_meta["ahrs"]["heading_reference"] == "magnetic"
    direct = read_ulog(src)
    pd.testing.assert_frame_equal(lg["imu"], direct["imu"], check_exact=False, rtol=1e-6)


def _cli_error(run, args, root) -> str:
    code, _, err = run(*args)
    lines = err.strip().splitlines()
    assert code == 2, err
    assert "Traceback" not in err and "internal error" not in err, err
    assert lines[-1].startswith(f"gins: error: {root}"), err
    assert all(ln.startswith("gins: warning: ") for ln in lines[:-1]), err
    return lines[-1]


@pytest.mark.parametrize("content", [b"", b"ULog", b"ULog\x01\x12\x35\x01" + bytes(100),
                                     b"ULog\x01\x12\x35\x01" + bytes(8) + random.Random(3).randbytes(4000),
                                     random.Random(4).randbytes(5000)])
def test_garbage_with_ulg_extension(tmp_path, run, content):
    p = tmp_path / "x.ulg"
    p.write_bytes(content)
    with pytest.raises(InputError, match=str(p)):
        read_ulog(p)
    _cli_error(run, ["import", "ulog", p, "-o", tmp_path / "o.mcap"], tmp_path)


def test_missing_file_and_no_imu(tmp_path, run):
    line = _cli_error(run, ["import", "ulog", tmp_path / "none.ulg", "-o", tmp_path / "o.mcap"], tmp_path)
    assert "no such file" in line
    src = _real("sample_log_small.ulg")
    # a log whose IMU topic is missing: the file cut just after its definitions (no data messages)
    data = src.read_bytes()
    p = tmp_path / "defs.ulg"
    p.write_bytes(data[:4000])
    line = _cli_error(run, ["import", "ulog", p, "-o", tmp_path / "o.mcap"], tmp_path)
    # the importers' one rule (gins.io.importers.require_navigable), as the ROS bag importer's
    assert line.startswith(f"gins: error: {p}: nothing gins can navigate with: no IMU"), line
    assert not (tmp_path / "o.mcap").exists()


def test_the_importers_rule_of_what_can_be_navigated():
    from gins.io.importers import navigable

    assert navigable(["imu"]) and navigable(["ahrs", "depth", "gps"]) and navigable(["imu", "gps", "mag"])
    assert not navigable(["gps", "speed", "mag", "baro", "ahrs"]) and not navigable(["depth"])


@settings(max_examples=20, deadline=None, database=None,
          suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow])
@given(cut=st.floats(0, 1), flips=st.lists(st.tuples(st.floats(0, 1), st.integers(0, 7)), max_size=8))
def test_damaged_real_ulog(tmp_path_factory, run, cut, flips):
    src = _real("sample_log_small.ulg")
    data = bytearray(src.read_bytes())
    for pos, bit in flips:
        data[int(pos * (len(data) - 1))] ^= 1 << bit
    root = tmp_path_factory.mktemp("ulg")
    p = root / "x.ulg"
    p.write_bytes(bytes(data[: int(cut * len(data))]) if cut < 0.999 else bytes(data))
    code, _, err = run("import", "ulog", p, "-o", root / "o.mcap")
    assert code in (0, 2), err
    assert "Traceback" not in err and "internal error" not in err, err
    lines = err.strip().splitlines()
    if code == 2:
        assert lines[-1].startswith(f"gins: error: {root}"), err
    else:
        lg = read_log(root / "o.mcap")
        for df in lg.streams.values():
            assert df["t"].is_monotonic_increasing


def test_first_of_repeats_known_case():
    v = np.array([[1, 2, 3], [1, 2, 3], [1, 2, 4], [1, 2, 4], [1, 2, 3], [np.nan, 0, 0], [np.nan, 0, 0]], float)
    assert first_of_repeats(v).tolist() == [True, False, True, False, True, True, False]
    assert first_of_repeats(np.zeros((0, 3))).tolist() == []


def test_sample_ulg_against_pyulog_fields(sample):
    """Every converted stream against the ULog's own fields read here with pyulog, converted by other
    routes: FRD -> FLU by negating y and z, PX4's q through scipy's aerospace Z-Y-X Euler angles (the
    same numbers as our marine heading/pitch/roll), the magnetometer each distinct sample once."""
    from pyulog import ULog
    from scipy.spatial.transform import Rotation

    u = ULog(str(_real("sample.ulg")))
    d = {x.name: x.data for x in u.data_list}
    sc, va = d["sensor_combined"], d["vehicle_attitude"]
    sign = np.array([1.0, -1.0, -1.0])
    gyro = np.stack([sc[f"gyro_rad[{i}]"] for i in range(3)], -1) * sign
    acc = np.stack([sc[f"accelerometer_m_s2[{i}]"] for i in range(3)], -1) * sign
    imu = sample["imu"]
    np.testing.assert_array_equal(imu[["gyro_x", "gyro_y", "gyro_z"]].to_numpy(), gyro)
    np.testing.assert_array_equal(imu[["accel_x", "accel_y", "accel_z"]].to_numpy(), acc)
    # the middle of the integration interval (gyro_integral_dt [s] in this old log, mostly 4 ms) ending at the stamp
    mid_us = sc["timestamp"].astype(float) - sc["gyro_integral_dt"].astype(float) * 1e6 / 2
    assert np.abs(imu["t"].to_numpy() - mid_us * 1000).max() <= 1.0
    q = np.stack([va[f"q[{i}]"] for i in (1, 2, 3, 0)], -1)
    yaw, pitch, roll = Rotation.from_quat(q).as_euler("ZYX", degrees=True).T
    a = sample["ahrs"]
    np.testing.assert_array_equal(a["t"].to_numpy(), va["timestamp"].astype(np.int64) * 1000)
    assert np.abs(frames.wrap_180(a["heading"].to_numpy() - yaw)).max() < 1e-9
    assert np.abs(a["pitch"].to_numpy() - pitch).max() < 1e-9
    assert np.abs(frames.wrap_180(a["roll"].to_numpy() - roll)).max() < 1e-9
    ga = np.stack([sc[f"magnetometer_ga[{i}]"] for i in range(3)], -1)
    t_mag = sc["timestamp"].astype(np.int64) + sc["magnetometer_timestamp_relative"].astype(np.int64)
    distinct = np.r_[True, np.any(ga[1:] != ga[:-1], axis=1)]
    assert distinct.sum() == 5997 and len(np.unique(t_mag)) == 6759  # the issue's count, not the stamps'
    m = sample["mag"]
    np.testing.assert_allclose(m[["mag_x", "mag_y", "mag_z"]].to_numpy(), ga[distinct] * sign * 1e-4, rtol=1e-15)
    np.testing.assert_array_equal(m["t"].to_numpy(), t_mag[distinct] * 1000)


def _attitude_rms(nav: pd.DataFrame, ahrs: pd.DataFrame) -> dict[str, float]:
    """RMS [deg] of the solution's heading/pitch/roll minus the reference's, interpolated to its
    stamps (the heading unwrapped first, the difference wrapped)."""
    t, ta = nav["t"].to_numpy(), ahrs["t"].to_numpy()
    out = {}
    for c in ("heading", "pitch", "roll"):
        ref = np.interp(t, ta, np.degrees(np.unwrap(np.radians(ahrs[c].to_numpy()))))
        out[c] = float(np.sqrt(np.mean(frames.wrap_180(nav[c].to_numpy() - ref) ** 2)))
    return out


def test_sample_ulg_ekf_rk4_follows_the_autopilot(sample):
    """The issue's goal on the real flight: ekf-rk4 (forward) with calibration/px4-auav-x21.toml
    against PX4's vehicle_attitude, pitch/roll <= 1 deg and heading <= 3 deg RMS with at most 10%
    of any sensor's updates gated. Measured: heading 0.34, pitch 0.075, roll 0.076 deg; 1 of 5,997
    heading and 1 of 5,609 tilt updates gated. Without the tilt's rotation gate (the same profile
    with tilt_max_rate_deg_s beyond the log's rates) the in-motion tilt updates are rejected, the
    gating recovery lets the rotation into the accelerometer bias (measured 49 deg of pitch with
    default-mems before the fix; 15.4 deg while a recovery inflated every state its sensor touches,
    0.28 deg since it inflates along what the measurement sees). With default-mems (its magnetometer
    noise a seventh of the real one: about half the heading updates gated) the heading recoveries
    pulled pitch and roll 8.7 and 7.6 deg off through the inflated attitude; now 0.20 and 0.17."""
    from gins import profile
    from gins.align import align
    from gins.nav.filters import Options, run_filter

    prof = profile.load(Path(__file__).resolve().parents[2] / "calibration" / "px4-auav-x21.toml")
    al = align(sample, estimate=True).log
    opts = Options(init_lat=47.4, init_lon=8.5, declination_deg=float(sample.meta["declination_deg"]))
    res = run_filter(al, prof, "ekf-rk4", opts)
    rms = _attitude_rms(res.nav, al["ahrs"])
    assert rms["pitch"] < 0.15 and rms["roll"] < 0.15 and rms["heading"] < 0.7, rms
    for name in ("heading", "tilt"):
        c = res.counts[name]
        assert c["rejected"] <= 0.01 * c["total"], (name, c)
    assert res.counts["tilt"]["total"] >= 0.9 * res.counts["heading"]["total"]  # the rotation gate: 6.5%
    # without --declination: the log has no date, so the autopilot's declination, not IGRF in 1970
    lg = read_ulog(_real("sample.ulg"))
    lg.meta["declination_deg"] = "2.5"
    one_s = align(lg, estimate=True).log
    one_s.streams = {k: v[v["t"] < v["t"].iloc[0] + NS] for k, v in one_s.streams.items()}
    r = run_filter(one_s, prof, "ekf-rk4", Options(init_lat=47.4, init_lon=8.5))
    assert r.meta["declination_deg"] == 2.5 and any("no date" in w for w in r.warnings)
    loose = {**prof, "aiding": {**prof.get("aiding", {}), "tilt_max_rate_deg_s": 1e4}}
    bad = _attitude_rms(run_filter(al, loose, "ekf-rk4", opts).nav, al["ahrs"])
    assert 2 * rms["pitch"] < bad["pitch"] < 0.6, bad      # measured 0.28 against 0.075
    dm = profile.load(Path(__file__).resolve().parents[2] / "calibration" / "default-mems.toml")
    mems = _attitude_rms(run_filter(al, dm, "ekf-rk4", opts).nav, al["ahrs"])
    assert mems["pitch"] < 0.4 and mems["roll"] < 0.35 and mems["heading"] < 1.8, mems   # 0.20, 0.17, 0.91


def test_raw_imu_missing_says_what_is_missing(tmp_path, run):
    """--raw-imu on a log with sensor_combined but no sensor_gyro/sensor_accel: the error names what the
    log lacks, not 'no sensor_combined' (review of issue 16: the message said the log had none)."""
    src = _real("sample.ulg")
    line = _cli_error(run, ["import", "ulog", src, "-o", tmp_path / "o.mcap", "--raw-imu"], src.parent)
    assert "no sensor_gyro and sensor_accel" in line and "without --raw-imu" in line, line
    assert "has no sensor_combined" not in line, line
    assert not (tmp_path / "o.mcap").exists()


def test_damaged_definitions_print_nothing_on_stdout(tmp_path, run):
    """A ULog cut inside its definitions: pyulog prints 'File corruption detected ...' on stdout; the
    command's output is only its one error line on stderr (review of issue 16)."""
    p = tmp_path / "cut.ulg"
    p.write_bytes(_real("sample.ulg").read_bytes()[:2000])
    code, out, err = run("import", "ulog", p, "-o", tmp_path / "o.mcap")
    assert code == 2, err
    assert out == "", out
    assert len(err.strip().splitlines()) == 1 and err.startswith(f"gins: error: {p}: "), err
    assert not (tmp_path / "o.mcap").exists()


def test_cut_short_log_is_said(tmp_path, run):
    """A ULog cut inside a message (logging stopped abruptly) imports what precedes with a warning that
    says so; pyulog stops there silently (review of issue 16: sample.ulg cut at 300,000 bytes imported
    1,934 samples with no word). The whole file has no such warning."""
    from gins.io.importers.ulog import cut_short

    assert not cut_short(b"ULog" + bytes(12) + b"\x02\x00B\x01\x02")   # one 2-byte message, complete
    assert cut_short(b"ULog" + bytes(12) + b"\x02\x00B\x01")           # its payload cut
    assert cut_short(b"ULog" + bytes(12) + b"\x02")                       # its header cut
    src = _real("sample.ulg")
    p = tmp_path / "cut.ulg"
    p.write_bytes(src.read_bytes()[:300_000])
    code, _, err = run("import", "ulog", p, "-o", tmp_path / "o.mcap")
    assert code == 0, err
    assert f"gins: warning: {p}: the file ends inside a message" in err, err
    assert len(read_log(tmp_path / "o.mcap")["imu"]) > 100
    assert not any("ends inside a message" in w for w in read_ulog(src).problems)
