"""ROS bag import: the mount and orientation conversions on known cases, a synthetic ROS 2 bag with a
static transform, the Husky bag of robot_localization (mount checked against the data, a naive odometry
dead reckoning against its GPS), and hostile bags."""

from __future__ import annotations

import json
import random
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from gins import frames
from gins.errors import InputError
from gins.io import read_log
from gins.io.importers.rosbag import body_attitude, gravity_angle_deg, navsat_std, parse_mount, read_bag, rpy_to_matrix
from gins.nav.baseline import odometry_dead_reckoning
from gins.units import NS

pytest.importorskip("rosbags")
ROOT = Path(__file__).resolve().parents[2]
REAL = ROOT.parent / "shared" / "realdata" / "ros1-husky" / "test1.bag"
T0 = 1_700_000_000 * NS
G = 9.80665
# the Husky's IMU as the data shows it (test_husky_mount_from_the_data): sensor x to the right, y up, z back
HUSKY_MOUNT = np.array([[0.0, 0.0, -1.0], [-1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])


def test_rpy_mount_known_matrices():
    # roll +90 then yaw -90 (fixed axes): sensor x -> body -y (right), y -> +z (up), z -> -x (back)
    np.testing.assert_allclose(rpy_to_matrix(90, 0, -90), HUSKY_MOUNT, atol=1e-12)
    # the test script's angles read in the wrong order (roll -90, yaw +90): y -> down
    np.testing.assert_allclose(rpy_to_matrix(-90, 0, 90) @ [0, 1, 0], [0, 0, -1], atol=1e-12)
    np.testing.assert_allclose(parse_mount("frd"), np.diag([1.0, -1.0, -1.0]))
    np.testing.assert_allclose(parse_mount("0,0,90") @ [1, 0, 0], [0, 1, 0], atol=1e-12)  # yaw 90: x -> left
    for bad in ("xyz", "1,2", "a,b,c", "nan,0,0"):
        with pytest.raises(InputError, match="--imu-mount"):
            parse_mount(bad)


@settings(max_examples=100, deadline=None)
@given(h=st.floats(0, 359.9), p=st.floats(-80, 80), r=st.floats(-170, 170),
       mr=st.sampled_from([0, 90, -90, 180]), my=st.sampled_from([0, 90, -90, 180]))
def test_body_attitude_through_any_mount(h, p, r, mr, my):
    """A body attitude seen by an IMU mounted C_s^b reports C_s^n = C_b^n C_s^b; the importer gives C_b^n back."""
    M = rpy_to_matrix(mr, 0, my)
    Cb = frames.euler_to_dcm(*np.radians([h, p, r]))
    qb = body_attitude(frames.dcm_to_quat(Cb @ M), M)
    hh, pp, rr = np.degrees(frames.quat_to_euler(qb))
    assert frames.wrap_180(hh - h) == pytest.approx(0, abs=1e-6)
    assert pp == pytest.approx(p, abs=1e-6) and frames.wrap_180(rr - r) == pytest.approx(0, abs=1e-6)


def test_orientation_world_frames():
    ident = np.array([1.0, 0, 0, 0])
    # an FLU body aligned with the world axes: ENU x is east (heading 90), NWU x is north (0), and
    # in NED (z down) an identity attitude is the body upside down (roll 180) pointing north
    h = lambda q: np.degrees(frames.quat_to_euler(q))  # noqa: E731
    assert h(body_attitude(ident, np.eye(3), "enu"))[0] == pytest.approx(90)
    assert h(body_attitude(ident, np.eye(3), "nwu"))[0] == pytest.approx(0, abs=1e-9)
    hh, pp, rr = h(body_attitude(ident, np.eye(3), "ned"))
    assert hh == pytest.approx(0, abs=1e-9) and abs(rr) == pytest.approx(180)


def test_navsat_std_and_gravity_angle():
    cov = np.array([[0.81, 0, 0, 0, 0.81, 0, 0, 0, 3.24], [1.0, 0, 0, 0, 9.0, 0, 0, 0, 4.0], [1.0] * 9])
    h, v = navsat_std(cov, np.array([1, 2, 0]))
    np.testing.assert_allclose(h[:2], [0.9, np.sqrt(5.0)])
    np.testing.assert_allclose(v[:2], [1.8, 2.0])
    assert np.isnan(h[2]) and np.isnan(v[2])  # COVARIANCE_TYPE_UNKNOWN
    assert gravity_angle_deg([[0, 0, G]] * 3) == pytest.approx(0)
    assert gravity_angle_deg([[0, G, 0]]) == pytest.approx(90)


# --- a synthetic ROS 2 bag: known body-frame values, an IMU mounted like the Husky's, /tf_static

def _write_ros2_bag(folder: Path, with_tf: bool = True, n: int = 50, skip: tuple[str, ...] = (),
                    raw_imu: bool = True) -> dict:
    """A ROS 2 bag of every message type gins reads (``skip``: topics left out; ``raw_imu`` False: the
    Imu messages carry only their orientation, their rates' and accelerations' covariances -1)."""
    from rosbags.rosbag2 import Writer
    from rosbags.typesys import Stores, get_typestore

    ts = get_typestore(Stores.ROS2_HUMBLE)
    T = ts.types
    rng = np.random.default_rng(5)
    w_b = rng.normal(0, 0.1, (n, 3))
    f_b = np.array([0.3, -0.2, G]) + rng.normal(0, 0.01, (n, 3))
    m_b = np.array([2e-5, 0.5e-5, -4e-5])
    C_bn = frames.euler_to_dcm(*np.radians([30.0, 5.0, -3.0]))
    q_s = frames.dcm_to_quat(C_bn @ HUSKY_MOUNT)   # the IMU frame's attitude in ENU
    M_T = HUSKY_MOUNT.T                             # body -> sensor
    stamp = lambda t: T["builtin_interfaces/msg/Time"](sec=int(t // NS), nanosec=int(t % NS))  # noqa: E731
    hdr = lambda t, f: T["std_msgs/msg/Header"](stamp=stamp(t), frame_id=f)  # noqa: E731
    v3 = lambda v: T["geometry_msgs/msg/Vector3"](x=float(v[0]), y=float(v[1]), z=float(v[2]))  # noqa: E731
    cov9 = np.zeros(9)
    with Writer(folder, version=8) as wr:
        conns = {k: wr.add_connection(k, typ, typestore=ts) for k, typ in [
            ("/imu/data", "sensor_msgs/msg/Imu"), ("/mag", "sensor_msgs/msg/MagneticField"),
            ("/fix", "sensor_msgs/msg/NavSatFix"), ("/odom", "nav_msgs/msg/Odometry"),
            ("/pressure", "sensor_msgs/msg/FluidPressure"), ("/tf_static", "tf2_msgs/msg/TFMessage")]}

        def put(topic, t, msg):
            if topic not in skip:
                wr.write(conns[topic], t, ts.serialize_cdr(msg, conns[topic].msgtype))

        if with_tf:
            q_m = frames.dcm_to_quat(HUSKY_MOUNT)
            tr = T["geometry_msgs/msg/TransformStamped"](
                header=hdr(T0, "base_link"), child_frame_id="imu_link",
                transform=T["geometry_msgs/msg/Transform"](
                    translation=v3([0, -0.3, 0.52]),
                    rotation=T["geometry_msgs/msg/Quaternion"](x=q_m[1], y=q_m[2], z=q_m[3], w=q_m[0])))
            put("/tf_static", T0, T["tf2_msgs/msg/TFMessage"](transforms=[tr]))
        for k in range(n):
            t = T0 + k * 20_000_000
            put("/imu/data", t + 1, T["sensor_msgs/msg/Imu"](
                header=hdr(t, "imu_link"),
                orientation=T["geometry_msgs/msg/Quaternion"](x=q_s[1], y=q_s[2], z=q_s[3], w=q_s[0]),
                orientation_covariance=cov9, angular_velocity=v3(M_T @ w_b[k]),
                angular_velocity_covariance=cov9 if raw_imu else -np.ones(9),
                linear_acceleration=v3(M_T @ f_b[k]), linear_acceleration_covariance=cov9 if raw_imu else -np.ones(9)))
            put("/mag", t + 2, T["sensor_msgs/msg/MagneticField"](header=hdr(t, "imu_link"),
                                                                  magnetic_field=v3(M_T @ m_b),
                                                                  magnetic_field_covariance=cov9))
            if k % 5 == 0:
                put("/fix", t + 3, T["sensor_msgs/msg/NavSatFix"](
                    header=hdr(t, "gps"), status=T["sensor_msgs/msg/NavSatStatus"](status=0, service=1),
                    latitude=42.0 + k * 1e-6, longitude=-71.0, altitude=10.0,
                    position_covariance=np.array([4.0, 0, 0, 0, 4.0, 0, 0, 0, 16.0]), position_covariance_type=2))
                put("/pressure", t + 4, T["sensor_msgs/msg/FluidPressure"](
                    header=hdr(t, "ctd"), fluid_pressure=101325.0 + 1025 * G * 10.0, variance=0.0))
            odom = T["nav_msgs/msg/Odometry"](
                header=hdr(t, "odom"), child_frame_id="base_link",
                pose=T["geometry_msgs/msg/PoseWithCovariance"](pose=T["geometry_msgs/msg/Pose"](
                    position=T["geometry_msgs/msg/Point"](x=0.0, y=0.0, z=0.0),
                    orientation=T["geometry_msgs/msg/Quaternion"](x=0.0, y=0.0, z=0.0, w=1.0)),
                    covariance=np.zeros(36)),
                twist=T["geometry_msgs/msg/TwistWithCovariance"](twist=T["geometry_msgs/msg/Twist"](
                    linear=v3([0.5 + 0.01 * k, 0, 0]), angular=v3([0, 0, 0])), covariance=np.zeros(36)))
            put("/odom", t + 5, odom)
    return {"w_b": w_b, "f_b": f_b, "m_b": m_b, "C_bn": C_bn}


def test_synthetic_ros2_bag_with_tf_static(tmp_path):
    truth = _write_ros2_bag(tmp_path / "bag")
    lg = read_bag(tmp_path / "bag")
    assert sorted(lg.streams) == ["ahrs", "depth", "gps", "imu", "mag", "speed"]
    assert lg.stream_meta["imu"]["mount_source"] == "/tf_static base_link -> imu_link"
    np.testing.assert_allclose(lg["imu"][["gyro_x", "gyro_y", "gyro_z"]].to_numpy(), truth["w_b"], atol=1e-12)
    np.testing.assert_allclose(lg["imu"][["accel_x", "accel_y", "accel_z"]].to_numpy(), truth["f_b"], atol=1e-12)
    np.testing.assert_allclose(lg["mag"][["mag_x", "mag_y", "mag_z"]].to_numpy()[0], truth["m_b"], atol=1e-18)
    a = lg["ahrs"].iloc[0]
    assert (a["heading"], a["pitch"], a["roll"]) == pytest.approx((30.0, 5.0, -3.0), abs=1e-9)
    assert lg.stream_meta["ahrs"]["heading_reference"] == "magnetic"
    assert (lg["imu"]["t"] == T0 + np.arange(50) * 20_000_000).all()  # header stamps, not the bag's times
    g = lg["gps"]
    assert len(g) == 10 and g["h_std"].iloc[0] == pytest.approx(2.0) and g["v_std"].iloc[0] == pytest.approx(4.0)
    assert lg["depth"]["depth"].iloc[0] == pytest.approx(10.0, abs=1e-9)
    assert lg["speed"]["speed"].iloc[3] == pytest.approx(0.53)


def test_synthetic_bag_without_tf_warns_and_takes_the_option(tmp_path, run):
    _write_ros2_bag(tmp_path / "bag", with_tf=False, n=10)
    lg = read_bag(tmp_path / "bag")
    assert any("gravity comes out at" in p and "92 deg from up" in p for p in lg.problems)
    lg = read_bag(tmp_path / "bag", imu_mount="90,0,-90")
    assert not lg.problems and float(lg.stream_meta["imu"]["gravity_angle_deg"]) < 3
    code, out, err = run("import", "rosbag", tmp_path / "bag", "-o", tmp_path / "o.mcap", "--imu-mount", "90,0,-90",
                         "--topic", "speed=/odom")
    assert code == 0, err
    assert "IMU mount: --imu-mount 90,0,-90" in out
    assert sorted(read_log(tmp_path / "o.mcap").streams) == ["ahrs", "depth", "gps", "imu", "mag", "speed"]


# --- the Husky bag (robot_localization's test1.bag)

def _real() -> Path:
    if not REAL.exists():
        pytest.skip(f"real data not present: {REAL}")
    return REAL


@pytest.fixture(scope="module")
def husky():
    return read_bag(_real(), imu_mount="90,0,-90", orientation_frame="nwu")


def test_husky_streams(husky):
    lg = husky
    assert sorted(lg.streams) == ["ahrs", "gps", "imu", "speed"]  # no magnetometer topic
    assert (len(lg["imu"]), len(lg["ahrs"]), len(lg["speed"]), len(lg["gps"])) == (11865, 11865, 3952, 989)
    g = lg["gps"]
    assert (g["fix"] == 1).all()  # SBAS
    assert g["h_std"].iloc[0] == pytest.approx(0.9) and g["v_std"].iloc[0] == pytest.approx(1.8)
    span = (lg["imu"]["t"].iloc[-1] - lg["imu"]["t"].iloc[0]) / NS
    assert span == pytest.approx(395.3, abs=0.1)


def test_husky_mount_from_the_data(husky):
    """Three independent looks at the IMU's mount: gravity (+y of the sensor is up), the yaw rate (the
    body z gyro against the heading rate of the IMU's own orientation: slope -0.99, heading clockwise) and
    the lateral acceleration in turns (sensor x is to the right): roll +90, yaw -90, what robot_localization's
    test script publishes (static_transform_publisher ... -1.570796327 0 1.570796327: yaw, pitch, roll).
    Its numbers read as roll -90, yaw +90 (the order swapped) put gravity down."""
    lg = husky
    assert float(lg.stream_meta["imu"]["gravity_angle_deg"]) < 1.0  # measured 0.3
    imu, a = lg["imu"], lg["ahrs"]
    t = a["t"].to_numpy() / NS
    psi = np.unwrap(np.radians(a["heading"].to_numpy()))
    k = 15  # 0.5 s differences
    rate = (psi[k:] - psi[:-k]) / (t[k:] - t[:-k])
    gz = np.convolve(imu["gyro_z"].to_numpy(), np.ones(k) / k, "valid")[: len(rate)]
    slope = np.polyfit(gz, rate, 1)[0]
    assert slope == pytest.approx(-1.0, abs=0.05)
    # centripetal: body-left specific force = speed x counter-clockwise yaw rate (measured slope 0.91)
    sp = lg["speed"]
    tm = (t[k:] + t[:-k]) / 2
    v = np.interp(tm, sp["t"].to_numpy() / NS, sp["speed"].to_numpy())
    fy = np.interp(tm, imu["t"].to_numpy() / NS, np.convolve(imu["accel_y"].to_numpy(), np.ones(k) / k, "same"))
    lat = v * -rate
    assert np.polyfit(lat, fy, 1)[0] == pytest.approx(0.91, abs=0.15)
    bad = read_bag(_real(), imu_mount="-90,0,90")
    assert any("180 deg from up" in p for p in bad.problems)


def test_husky_naive_dead_reckoning_against_gps(husky):
    """The IMU's orientation is referenced to magnetic north with x north, y west (NWU): read so, plus the
    IGRF declination (-14.76 deg), odometry dead reckoning (``gins.nav.baseline``, the README's baseline
    column, benchmarks/husky_bench.py) is within RMSE 51.64 m east, 7.90 m north of the fixes (measured;
    deterministic: 1% covers platform round-off); read as REP-103 ENU it is 93.1 m / 131.4 m off."""
    r = odometry_dead_reckoning(husky)
    assert r["declination_deg"] == pytest.approx(-14.764, abs=0.005) and r["fixes"] == 989
    assert r["east"] == pytest.approx(51.64, rel=0.01) and r["north"] == pytest.approx(7.90, rel=0.01)
    enu = odometry_dead_reckoning(read_bag(_real(), imu_mount="90,0,-90"))
    assert enu["east"] == pytest.approx(93.08, rel=0.01) and enu["north"] == pytest.approx(131.42, rel=0.01)


def test_naive_dead_reckoning_known_track():
    """A synthetic square driven at 1 m/s with the heading exact (magnetic, declination 10 deg): the
    track matches the fixes to the rectangle rule's error; without the declination it is rotated."""
    import pandas as pd

    from gins.io import Log

    t = np.arange(0, 400.0, 0.1)
    true = np.where(t < 100, 0.0, np.where(t < 200, 90.0, np.where(t < 300, 180.0, 270.0)))
    e = np.cumsum(np.r_[0, np.sin(np.radians(true[:-1])) * 0.1])
    n = np.cumsum(np.r_[0, np.cos(np.radians(true[:-1])) * 0.1])
    lat0, lon0 = 45.0, 7.0
    ns = (t * NS).astype(np.int64) + 1_700_000_000 * NS
    lg = Log(source="square")
    lg.add("speed", pd.DataFrame({"t": ns, "speed": np.ones_like(t)}))
    lg.add("ahrs", pd.DataFrame({"t": ns, "heading": true - 10.0}), heading_reference="magnetic")
    k = slice(None, None, 10)
    lg.add("gps", pd.DataFrame({"t": ns[k], "lat": lat0 + np.degrees(n[k] / 6378137.0),
                                "lon": lon0 + np.degrees(e[k] / (6378137.0 * np.cos(np.radians(lat0)))),
                                "alt": 0.0, "fix": np.int8(0)}))
    r = odometry_dead_reckoning(lg, declination_deg=10.0)
    assert r["east"] < 1e-6 and r["north"] < 1e-6
    off = odometry_dead_reckoning(lg, declination_deg=0.0)
    assert np.hypot(off["east"], off["north"]) > 5.0   # 10 deg off over a 100 m side


#: measured (the commands of husky_cli, then gins process ... --json and gins report ... --json): RMSE
#: east, north [m] against the SBAS fixes, and ahrs_heading updates gated of 396 (0550fb4: 56.59, 6.768,
#: 61 and 48.35, 7.346, 9; dba88ec, after the heading-bias state and tilt noise of issue 13: 56.61, 6.847,
#: 54 and 47.95, 7.417, 9; then the gating recovery made to inflate the covariance along what the
#: measurement sees, not every state it touches: 48.52, 7.456, 92 and 37.89, 7.363, 5; then the
#: curvature noise kept on its own body axis and the tilt's second w_ie x v (issue 13, session 9):
#: 48.90, 7.520, 88 and 38.00, 7.481, 9; then the AHRS clock-offset fit's 0.5 s bins and
#: per-component weights (the aligned bag's offsets move): these, benchmarks/husky_bench.py)
EAST_2, NORTH_2, GATED_2 = 48.70, 7.731, 86
EAST_10, NORTH_10, GATED_10 = 38.10, 7.481, 9


@pytest.fixture(scope="module")
def husky_cli(tmp_path_factory):
    """The README's commands on the bag (import, align), through the CLI in-process."""
    from click.testing import CliRunner

    from gins.cli.main import cli

    bag, work = _real(), tmp_path_factory.mktemp("husky")

    def run(*args):
        res = CliRunner().invoke(cli, [str(a) for a in args], catch_exceptions=False)
        assert res.exit_code == 0, res.stderr
        return res.stdout

    run("import", "rosbag", bag, "-o", work / "husky.mcap", "--imu-mount", "90,0,-90", "--orientation-frame", "nwu")
    run("align", work / "husky.mcap", "-o", work / "aligned", "--estimate-offsets")
    return run, work


@pytest.mark.parametrize("extra, east, north, gated", [
    ((), EAST_2, NORTH_2, GATED_2),                     # measured: the AHRS heading at its default 2 deg
    (("--heading-std", "10"), EAST_10, NORTH_10, GATED_10)])   # at the noise measured against the gyro
def test_husky_through_the_cli_with_the_ahrs_heading(husky_cli, extra, east, north, gated):
    """gins process on the bag with no hand-entered heading: auto takes the IMU orientation's heading as
    the aiding (no magnetometer) and as the initial heading; the track against the SBAS fixes (reference
    only) and the gated count as benchmarks/husky_bench.py measured them: the run is deterministic, so the
    bounds are tight (1% on the RMSE, 2 updates on the gated count: platform round-off), and a change of
    the filter's result fails them (re-measure with the benchmark and say why it changed)."""
    run, work = husky_cli
    out = work / ("nav" + "-".join(extra))
    s = json.loads(run("process", work / "aligned", "-p", ROOT / "calibration" / "default-mems.toml", "-o", out,
                       "--filter", "ekf-rk4", "--gps", "reference", *extra, "--json"))["ekf-rk4"]
    assert s["heading_aiding"]["used"] == "ahrs" and s["heading_aiding"]["heading_reference"] == "magnetic"
    assert s["initial"]["heading_from"] == "ahrs"
    c = s["counts"]["ahrs_heading"]
    assert c["total"] == 396 and s["counts"]["heading"]["total"] == 0   # one a second over 395.3 s
    assert abs(c["rejected"] - gated) <= 2
    m = json.loads(run("report", out, "--reference", work / "aligned", "--json"))["filters"]["ekf-rk4"]
    assert m["vs_gps"]["east"]["rmse"] == pytest.approx(east, rel=0.01)
    assert m["vs_gps"]["north"]["rmse"] == pytest.approx(north, rel=0.01)


# --- hostile input

def _cli_error(run, args, root) -> str:
    code, _, err = run(*args)
    lines = err.strip().splitlines()
    assert code == 2, err
    assert "Traceback" not in err and "internal error" not in err, err
    assert lines[-1].startswith(f"gins: error: {root}"), err
    assert all(ln.startswith("gins: warning: ") for ln in lines[:-1]), err
    return lines[-1]


@pytest.mark.parametrize("content", [b"", b"#ROSBAG V2.0\n", b"#ROSBAG V2.0\n" + bytes(4096),
                                     b"#ROSBAG V2.0\n" + random.Random(5).randbytes(4000),
                                     random.Random(6).randbytes(5000)])
def test_garbage_with_bag_extension(tmp_path, run, content):
    p = tmp_path / "x.bag"
    p.write_bytes(content)
    with pytest.raises(InputError, match=str(p)):
        read_bag(p)
    _cli_error(run, ["import", "rosbag", p, "-o", tmp_path / "o.mcap"], tmp_path)
    assert not (tmp_path / "o.mcap").exists()


def test_a_bag_with_nothing_to_navigate_with_is_refused(tmp_path, run):
    """The importers' one rule (gins.io.importers.require_navigable, as the ULog importer's): an IMU, or
    an attitude with depth; GPS, odometry, a magnetometer and depth alone are refused, nothing written
    (review: a bag without an IMU was imported)."""
    _write_ros2_bag(tmp_path / "noimu", n=10, skip=("/imu/data",))
    out = tmp_path / "o.mcap"
    line = _cli_error(run, ["import", "rosbag", tmp_path / "noimu", "-o", out], tmp_path)
    assert line.startswith(f"gins: error: {tmp_path / 'noimu'}: nothing gins can navigate with"), line
    assert "streams found: depth, gps, mag, speed" in line
    assert not out.exists()
    # the orientation alone (no rates) with depth: the dead reckoning can run on it
    _write_ros2_bag(tmp_path / "ahrs", n=10, raw_imu=False)
    lg = read_bag(tmp_path / "ahrs", imu_mount="90,0,-90")
    assert "imu" not in lg.streams and {"ahrs", "depth"} <= set(lg.streams)
    code, _, err = run("import", "rosbag", tmp_path / "ahrs", "-o", out, "--imu-mount", "90,0,-90")
    assert code == 0, err
    _write_ros2_bag(tmp_path / "ahrs-nodepth", n=10, raw_imu=False, skip=("/pressure",))
    with pytest.raises(InputError, match="nothing gins can navigate with"):
        read_bag(tmp_path / "ahrs-nodepth", imu_mount="90,0,-90")


def test_missing_and_wrong_topics(tmp_path, run):
    _write_ros2_bag(tmp_path / "bag", n=5)
    line = _cli_error(run, ["import", "rosbag", tmp_path / "bag", "-o", tmp_path / "o.mcap", "--topic",
                            "imu=/nope"], tmp_path)
    assert "no topic /nope (for imu)" in line
    line = _cli_error(run, ["import", "rosbag", tmp_path / "bag", "-o", tmp_path / "o.mcap", "--topic",
                            "gps=/odom"], tmp_path)
    assert "topic /odom is nav_msgs/msg/Odometry; gps needs sensor_msgs/msg/NavSatFix" in line
    line = _cli_error(run, ["import", "rosbag", tmp_path / "none.bag", "-o", tmp_path / "o.mcap"], tmp_path)
    assert "no such file" in line
    code, _, err = run("import", "rosbag", tmp_path / "bag", "-o", tmp_path / "o.mcap", "--imu-mount", "sideways")
    assert code == 2 and "--imu-mount" in err and "Traceback" not in err
    assert not (tmp_path / "o.mcap").exists()


def _small_real_bag(folder: Path, n: int = 400) -> Path:
    """The first n messages of the Husky bag, their bytes as recorded, in a new ROS 1 bag."""
    from rosbags.highlevel import AnyReader
    from rosbags.rosbag1 import Writer

    out = folder / "small.bag"
    with AnyReader([_real()]) as r, Writer(out) as w:
        conns = {c.id: w.add_connection(c.topic, c.msgtype, msgdef=c.msgdef.data, md5sum=c.digest)
                 for c in r.connections}
        for k, (c, t, raw) in enumerate(r.messages()):
            if k >= n:
                break
            w.write(conns[c.id], t, raw)
    return out


@pytest.fixture(scope="module")
def small_bag(tmp_path_factory):
    return _small_real_bag(tmp_path_factory.mktemp("small"))


@settings(max_examples=25, deadline=None, database=None,
          suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow])
@given(cut=st.floats(0, 1), flips=st.lists(st.tuples(st.floats(0, 1), st.integers(0, 7)), max_size=8))
def test_damaged_real_bag(tmp_path_factory, run, small_bag, cut, flips):
    data = bytearray(small_bag.read_bytes())
    for pos, bit in flips:
        data[int(pos * (len(data) - 1))] ^= 1 << bit
    root = tmp_path_factory.mktemp("bag")
    p = root / "x.bag"
    p.write_bytes(bytes(data[: int(cut * len(data))]) if cut < 0.999 else bytes(data))
    code, _, err = run("import", "rosbag", p, "-o", root / "o.mcap")
    assert code in (0, 2), err
    assert "Traceback" not in err and "internal error" not in err, err
    if code == 2:
        assert err.strip().splitlines()[-1].startswith(f"gins: error: {root}"), err
    else:
        for df in read_log(root / "o.mcap").streams.values():
            assert df["t"].is_monotonic_increasing
