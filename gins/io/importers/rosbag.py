"""ROS 1 bags (``.bag``) and ROS 2 bags (a folder) through the ``rosbags`` library -> gins streams.

Topics are chosen by message type (the one with the most messages when several
have it; ``topics`` overrides, ``{stream: topic}``):

- ``imu``: ``sensor_msgs/Imu`` angular_velocity, linear_acceleration, rotated
  from the IMU's frame into the body frame FLU by the IMU's mount;
- ``ahrs``: the same messages' orientation, when filled (covariance[0] != -1,
  a unit quaternion): the IMU frame's attitude in the world frame (REP-103:
  ENU; ``orientation_frame`` says otherwise), made the body's (q_b^n =
  q_s^n q_b^s) and marine Euler angles; its ``heading_reference`` is given
  (magnetic by default: what an IMU with a magnetometer measures);
- ``mag``: ``sensor_msgs/MagneticField`` [T], through the IMU's mount when it
  shares the IMU's frame, else as logged (the profile's mag mount applies);
- ``gps``: ``sensor_msgs/NavSatFix``: the status as ``fix``, h_std = sqrt of
  the mean of the east and north variances, v_std = sqrt of the up variance
  (NaN when the covariance type is unknown);
- ``speed``: ``nav_msgs/Odometry`` twist.linear.x (in its child frame, the
  body) or ``geometry_msgs/TwistStamped`` twist.linear.x;
- ``depth``: ``sensor_msgs/FluidPressure`` [Pa] -> pressure and depth (sea water).

The IMU's mount C_s^b (sensor to body): ``imu_mount`` if given, else the
``/tf_static`` transform whose child is the IMU's frame_id, else identity. It
is checked against gravity: at the start the mean specific force must come
out along +z (up) in the body frame, else a warning says where it points.
The sample time is the header stamp (the bag's receive time when the stamp is 0).
"""

from __future__ import annotations

import json
import logging
import os
from pathlib import Path

import numpy as np
import pandas as pd

from gins import frames
from gins.errors import InputError
from gins.io.importers import require_navigable
from gins.io.streams import Log
from gins.units import NS, pressure_to_depth

log = logging.getLogger(__name__)

STREAM_TYPES: dict[str, tuple[str, ...]] = {
    "imu": ("sensor_msgs/msg/Imu",),
    "ahrs": ("sensor_msgs/msg/Imu",),
    "mag": ("sensor_msgs/msg/MagneticField",),
    "gps": ("sensor_msgs/msg/NavSatFix",),
    "speed": ("nav_msgs/msg/Odometry", "geometry_msgs/msg/TwistStamped"),
    "depth": ("sensor_msgs/msg/FluidPressure",),
}
TF_STATIC = ("/tf_static", "tf_static")
BODY_FRAMES = ("base_link", "base_footprint", "body")
GRAVITY_TOLERANCE_DEG = 30.0  # the start need not be level: a mount error is 90 or 180 deg
C_ENU_WORLD = {  # world-frame vector -> ENU
    "enu": np.eye(3),
    "ned": frames.C_ENU_NED,
    "nwu": frames.C_ENU_NWU,
}


# --- kernels

def rpy_to_matrix(roll_deg: float, pitch_deg: float, yaw_deg: float) -> np.ndarray:
    """ROS/URDF fixed-axis roll-pitch-yaw [deg] of a child frame in its parent -> C_child^parent
    = Rz(yaw) Ry(pitch) Rx(roll) (what ``static_transform_publisher x y z yaw pitch roll`` sets)."""
    r, p, y = np.radians([roll_deg, pitch_deg, yaw_deg])
    return frames.rot_z(y) @ frames.rot_y(p) @ frames.rot_x(r)


def parse_mount(spec: str) -> np.ndarray:
    """``--imu-mount``: a preset (flu, frd, rfu) or ``ROLL,PITCH,YAW`` [deg] of the IMU in base_link."""
    parts = spec.split(",")
    if len(parts) == 1:
        try:
            return frames.mount_matrix(spec)
        except ValueError as exc:
            raise InputError(f"--imu-mount {spec!r}: {exc}, or ROLL,PITCH,YAW in degrees") from None
    try:
        r, p, y = (float(x) for x in parts)
    except ValueError:
        raise InputError(f"--imu-mount {spec!r}: expected a preset or ROLL,PITCH,YAW in degrees") from None
    if not all(np.isfinite([r, p, y])):
        raise InputError(f"--imu-mount {spec!r}: angles must be finite")
    return rpy_to_matrix(r, p, y)


def body_attitude(q_sensor_world: np.ndarray, mount: np.ndarray, world: str = "enu") -> np.ndarray:
    """q_b^n [w, x, y, z] (FLU body -> ENU) from the IMU frame's orientation in its world frame
    (ROS [x, y, z, w] order already made [w, x, y, z]) and the mount C_s^b: C_b^n = C_w^n C_s^w (C_s^b)^T."""
    C = C_ENU_WORLD[world] @ frames.quat_to_dcm(q_sensor_world) @ mount.T
    return frames.dcm_to_quat(C)


def navsat_std(cov: np.ndarray, cov_type: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(h_std, v_std) [m] from NavSatFix position_covariance (k, 9) (ENU, m^2); NaN where the type is 0."""
    cov = np.asarray(cov, dtype=float)
    known = np.asarray(cov_type) > 0
    h = np.sqrt(np.clip((cov[:, 0] + cov[:, 4]) / 2, 0, None))
    v = np.sqrt(np.clip(cov[:, 8], 0, None))
    return np.where(known, h, np.nan), np.where(known, v, np.nan)


def gravity_angle_deg(f_body: np.ndarray) -> float:
    """Angle [deg] between the mean specific force (k, 3) and body +z (up)."""
    m = np.nanmean(np.asarray(f_body, dtype=float), axis=0)
    n = np.linalg.norm(m)
    return float(np.degrees(np.arccos(np.clip(m[2] / n, -1, 1)))) if n > 0 else float("nan")


# --- reading

def _stamp(msg, t_bag: int) -> int:
    h = getattr(msg, "header", None)
    if h is None:
        return t_bag
    t = int(h.stamp.sec) * NS + int(h.stamp.nanosec)
    return t if t > 0 else t_bag


def _frame(msg) -> str:
    h = getattr(msg, "header", None)
    return (h.frame_id if h is not None else "").lstrip("/")


def _choose(path: str, conns, overrides: dict[str, str]) -> dict[str, list]:
    """{stream: [connections of the chosen topic]}."""
    by_topic: dict[str, list] = {}
    for c in conns:
        by_topic.setdefault(c.topic, []).append(c)
    unknown = sorted(set(overrides) - set(STREAM_TYPES))
    if unknown:
        raise InputError(f"{path}: --topic {unknown[0]}=...: unknown stream (known: {', '.join(STREAM_TYPES)})")
    out = {}
    for stream, types in STREAM_TYPES.items():
        if stream in overrides:
            topic = overrides[stream]
            if topic not in by_topic:
                raise InputError(f"{path}: no topic {topic} (for {stream}) in the bag (topics: "
                                 f"{', '.join(sorted(by_topic)) or 'none'})")
            got = by_topic[topic][0].msgtype
            if got not in types:
                raise InputError(f"{path}: topic {topic} is {got}; {stream} needs {' or '.join(types)}")
            out[stream] = by_topic[topic]
            continue
        cands = [(sum(c.msgcount for c in cs), t) for t, cs in by_topic.items() if cs[0].msgtype in types]
        if cands:
            cands.sort(key=lambda x: (-x[0], x[1]))
            out[stream] = by_topic[cands[0][1]]
            if len(cands) > 1:
                log.info("%s: %s from %s (also of its type: %s)", path, stream, cands[0][1],
                         ", ".join(t for _, t in cands[1:]))
    return out


def _tf_static(reader, conns) -> dict[str, tuple[str, np.ndarray]]:
    """{child frame: (parent frame, C_child^parent)} from the bag's /tf_static."""
    out = {}
    tf = [c for c in conns if c.topic in TF_STATIC]
    for _, _, raw in reader.messages(connections=tf) if tf else ():
        msg = reader.deserialize(raw, tf[0].msgtype)
        for tr in msg.transforms:
            q = tr.transform.rotation
            out[tr.child_frame_id.lstrip("/")] = (tr.header.frame_id.lstrip("/"),
                                                  frames.quat_to_dcm([q.w, q.x, q.y, q.z]))
    return out


def _messages(reader, conns):
    for conn, t_bag, raw in reader.messages(connections=conns):
        yield reader.deserialize(raw, conn.msgtype), int(t_bag), conn.msgtype


def _frame_df(rows: list, cols: list[str]) -> pd.DataFrame:
    df = pd.DataFrame(rows, columns=["t", *cols])
    df["t"] = df["t"].astype(np.int64)
    return df.sort_values("t", kind="stable").drop_duplicates("t").reset_index(drop=True)


def _finite(df: pd.DataFrame, keep_nan=()) -> pd.DataFrame:
    cols = [c for c in df.columns if c != "t" and c not in keep_nan]
    return df[np.isfinite(df[cols].to_numpy(dtype=float)).all(axis=1)].reset_index(drop=True)


def read_bag(path: str | os.PathLike, topics: dict[str, str] | None = None, imu_mount: str | None = None,
             orientation_frame: str = "enu", heading_reference: str = "magnetic") -> Log:
    """A ROS 1 bag file or ROS 2 bag folder as a Log (module docstring: what is read and how)."""
    path = os.fspath(path)
    if not os.path.exists(path):
        raise InputError(f"{path}: no such file or folder")
    if orientation_frame not in C_ENU_WORLD:
        raise InputError(f"orientation frame {orientation_frame!r}: one of {', '.join(C_ENU_WORLD)}")
    try:
        from rosbags.highlevel import AnyReader
    except ImportError:
        raise InputError("reading ROS bags needs rosbags: pip install 'gins[ros]'") from None
    mount_given = parse_mount(imu_mount) if imu_mount else None
    problems: list[str] = []
    try:
        with AnyReader([Path(path)]) as reader, np.errstate(all="ignore"):
            lg = _read(path, reader, topics or {}, mount_given, imu_mount, orientation_frame, heading_reference,
                       problems)
    except InputError:
        raise
    except MemoryError:
        raise InputError(f"{path}: not a readable ROS bag (it asks for more memory than there is)") from None
    except Exception as exc:  # rosbags raises many types on damaged bytes
        raise InputError(f"{path}: not a readable ROS bag ({type(exc).__name__}: {str(exc)[:120]})") from None
    for p in problems:
        log.warning(p)
    lg.problems.extend(problems)
    return lg


def _read(path, reader, overrides, mount_given, mount_spec, world, heading_ref, problems) -> Log:
    conns = list(reader.connections)
    chosen = _choose(path, conns, overrides)
    if not chosen:
        have = ", ".join(sorted({f"{c.topic} ({c.msgtype})" for c in conns})) or "none"
        raise InputError(f"{path}: no topic of a type gins reads (Imu, MagneticField, NavSatFix, Odometry, "
                         f"TwistStamped, FluidPressure); topics: {have}")
    lg = Log(source=path)
    tf = _tf_static(reader, conns)
    imu_frame = None
    mount = np.eye(3)
    mount_src = "identity (no --imu-mount, no /tf_static for the IMU's frame)"
    if "imu" in chosen or "ahrs" in chosen:
        imu_conns = chosen.get("imu") or chosen["ahrs"]
        imu_rows, ahrs_rows = [], []
        for msg, t_bag, _ in _messages(reader, list({id(c): c for c in chosen.get("imu", []) +
                                                     chosen.get("ahrs", [])}.values())):
            imu_frame = imu_frame or _frame(msg)
            t = _stamp(msg, t_bag)
            w, a, q = msg.angular_velocity, msg.linear_acceleration, msg.orientation
            if msg.angular_velocity_covariance[0] != -1 and msg.linear_acceleration_covariance[0] != -1:
                imu_rows.append((t, w.x, w.y, w.z, a.x, a.y, a.z))
            if msg.orientation_covariance[0] != -1:
                ahrs_rows.append((t, q.w, q.x, q.y, q.z))
        if mount_given is not None:
            mount, mount_src = mount_given, f"--imu-mount {mount_spec}"
        elif imu_frame and imu_frame in tf and tf[imu_frame][0] in BODY_FRAMES:
            mount = tf[imu_frame][1]
            mount_src = f"/tf_static {tf[imu_frame][0]} -> {imu_frame}"
        meta = {"frame_id": "base_link", "mount": json.dumps(np.round(mount, 12).tolist()), "mount_source": mount_src,
                "topic_ros": imu_conns[0].topic, "sensor_frame": imu_frame or ""}
        if imu_rows and "imu" in chosen:
            df = _frame_df(imu_rows, ["wx", "wy", "wz", "ax", "ay", "az"])
            w = df[["wx", "wy", "wz"]].to_numpy(dtype=float) @ mount.T
            f = df[["ax", "ay", "az"]].to_numpy(dtype=float) @ mount.T
            imu = _finite(pd.DataFrame({"t": df["t"], "gyro_x": w[:, 0], "gyro_y": w[:, 1], "gyro_z": w[:, 2],
                                        "accel_x": f[:, 0], "accel_y": f[:, 1], "accel_z": f[:, 2]}))
            if len(imu):
                ang = gravity_angle_deg(imu[["accel_x", "accel_y", "accel_z"]].to_numpy()[:200])
                meta["gravity_angle_deg"] = f"{ang:.1f}"
                if not ang <= GRAVITY_TOLERANCE_DEG:
                    m = imu[["accel_x", "accel_y", "accel_z"]].to_numpy()[:200].mean(0)
                    problems.append(f"{path}: with the IMU mount ({mount_src}) gravity comes out at "
                                    f"({m[0]:.2f}, {m[1]:.2f}, {m[2]:.2f}) m/s^2 in the body frame, {ang:.0f} deg "
                                    "from up (+z): the mount is wrong; give --imu-mount")
                lg.add("imu", imu, source="sensor_msgs/Imu angular_velocity, linear_acceleration through the mount",
                       **meta)
        if ahrs_rows and "ahrs" in chosen:
            df = _frame_df(ahrs_rows, ["qw", "qx", "qy", "qz"])
            q = df[["qw", "qx", "qy", "qz"]].to_numpy(dtype=float)
            n = np.linalg.norm(q, axis=1)
            good = np.isfinite(n) & (np.abs(n - 1) < 0.01)
            if good.any():
                qb = body_attitude(q[good], mount, world)
                h, p, r = frames.quat_to_euler(qb)
                lg.add("ahrs", pd.DataFrame({"t": df["t"][good].to_numpy(), "heading": np.degrees(h),
                                             "pitch": np.degrees(p), "roll": np.degrees(r), "qw": qb[:, 0],
                                             "qx": qb[:, 1], "qy": qb[:, 2], "qz": qb[:, 3]}),
                       heading_reference=heading_ref, orientation_frame=world,
                       source=f"sensor_msgs/Imu orientation (world frame {world.upper()}) through the mount", **meta)
    if "mag" in chosen:
        rows, mframe = [], None
        for msg, t_bag, _ in _messages(reader, chosen["mag"]):
            mframe = mframe or _frame(msg)
            b = msg.magnetic_field
            rows.append((_stamp(msg, t_bag), b.x, b.y, b.z))
        df = _frame_df(rows, ["x", "y", "z"])
        same = mframe and mframe == imu_frame
        R = mount if same else (tf[mframe][1] if mframe in tf and tf[mframe][0] in BODY_FRAMES else np.eye(3))
        m = df[["x", "y", "z"]].to_numpy(dtype=float) @ R.T
        lg.add("mag", _finite(pd.DataFrame({"t": df["t"], "mag_x": m[:, 0], "mag_y": m[:, 1], "mag_z": m[:, 2]})),
               frame_id="base_link" if same or mframe in tf else (mframe or ""), topic_ros=chosen["mag"][0].topic,
               source="sensor_msgs/MagneticField" + (" through the IMU's mount" if same else ""))
    if "gps" in chosen:
        rows, covs, ctype = [], [], []
        for msg, t_bag, _ in _messages(reader, chosen["gps"]):
            rows.append((_stamp(msg, t_bag), msg.latitude, msg.longitude, msg.altitude, msg.status.status))
            covs.append(np.asarray(msg.position_covariance, dtype=float))
            ctype.append(msg.position_covariance_type)
        df = pd.DataFrame(rows, columns=["t", "lat", "lon", "alt", "fix"])
        df["h_std"], df["v_std"] = navsat_std(np.array(covs).reshape(-1, 9), np.array(ctype))
        df["t"] = df["t"].astype(np.int64)
        df = df.sort_values("t", kind="stable").drop_duplicates("t").reset_index(drop=True)
        df = df[np.isfinite(df["t"]) & np.isfinite(df["fix"])].reset_index(drop=True)
        lg.add("gps", df, topic_ros=chosen["gps"][0].topic, source="sensor_msgs/NavSatFix; covariance as std")
    if "speed" in chosen:
        rows = []
        for msg, t_bag, typ in _messages(reader, chosen["speed"]):
            tw = msg.twist.twist if typ.endswith("Odometry") else msg.twist
            rows.append((_stamp(msg, t_bag), tw.linear.x))
        lg.add("speed", _finite(_frame_df(rows, ["speed"])), topic_ros=chosen["speed"][0].topic,
               source=f"{chosen['speed'][0].msgtype} twist.linear.x (body forward)")
    if "depth" in chosen:
        rows = [(_stamp(msg, t_bag), msg.fluid_pressure) for msg, t_bag, _ in _messages(reader, chosen["depth"])]
        df = _finite(_frame_df(rows, ["pressure"]))
        df["depth"] = pressure_to_depth(df["pressure"].to_numpy())
        lg.add("depth", df[["t", "depth", "pressure"]], topic_ros=chosen["depth"][0].topic,
               source="sensor_msgs/FluidPressure, depth hydrostatic in sea water")
    for name in [n for n, df in lg.streams.items() if len(df) == 0]:
        problems.append(f"{path}: stream {name}: no usable message; not written")
        del lg.streams[name]
        lg.stream_meta.pop(name, None)
    if not lg.streams:
        raise InputError(f"{path}: no usable message on the chosen topics")
    require_navigable(lg, path)
    lg.meta.update({"import.source": "ROS bag (rosbags)", "import.files": json.dumps([os.path.basename(path)]),
                    "ros.topics": json.dumps({k: v[0].topic for k, v in chosen.items()})})
    return lg
