"""PX4 flight logs (ULog, ``.ulg``) through pyulog -> gins streams.

PX4's body frame is FRD (x forward, y right, z down) and its navigation frame
NED; ours are FLU and ENU (docs/conventions.md#frames). What is read, in order of
preference, and what it becomes:

- ``imu``: ``sensor_combined`` (gyro and accelerometer, calibrated and rotated
  into the vehicle's body frame onboard), or with ``raw_imu`` the
  per-sensor ``sensor_gyro`` + ``sensor_accel`` (one instance: uncalibrated, in
  the sensor board's frame before ``SENS_BOARD_ROT``). FRD -> FLU. The rates and
  specific forces are means over the sampling interval ending at the stamp
  (``gyro_integral_dt``), so ``t`` is the middle of that interval;
- ``mag``: ``vehicle_magnetometer``, else the magnetometer inside old-format
  ``sensor_combined`` (each sample once: a repeated value is not a new sample),
  else ``sensor_mag`` (raw). Gauss -> tesla, FRD -> FLU;
- ``ahrs``: ``vehicle_attitude``, the autopilot's attitude q (FRD body -> NED),
  made our q_b^n (FLU -> ENU) and marine Euler angles. Its yaw is the magnetic
  heading plus the declination the autopilot applied (``autopilot_declination``):
  with ``EKF2_DECL_TYPE`` bit 0 (EKF2) or ``ATT_MAG_DECL_A`` (the Q estimator) set
  and a GPS fix, its field model's (WMM) at its position from when it took it
  (``field_model_from_us``: ekf2 up to PX4 1.11 only once its origin is set; before
  it, the parameter): the stream is then ``true``, the samples before moved from
  the parameter to our IGRF declination; otherwise (or never taken) the
  parameter (``EKF2_MAG_DECL``, ``ATT_MAG_DECL``) throughout, a value a user set
  or the one saved (bit 1) at another place: it is taken out and the stream is
  ``magnetic``, so that the report adds the declination our own solution used.
  Either way the comparison is like for like. The log's ``declination_deg`` is
  what the autopilot applied;
- ``gps``: ``vehicle_gps_position`` (or ``sensor_gps``): lat/lon, the ellipsoidal
  altitude (MSL when the log has no ellipsoidal one), eph/epv as h_std/v_std;
- ``baro``: ``vehicle_air_data`` (or old ``sensor_combined``): ``alt`` [m, up], the
  autopilot's barometric altitude (the standard atmosphere from 1013.25 hPa: not
  the ellipsoidal height the filter carries, so no filter reads it), and
  ``pressure`` [Pa] when logged;
- ``speed``: ``airspeed`` (or ``airspeed_validated``) true airspeed, the speed
  through the air along body x (the air is to an aircraft what the water is to
  a glider: the wind is its current).

Times: PX4 stamps are microseconds since the autopilot booted. With a GPS that
gives UTC (``time_utc_usec``) every stream is put on UTC; without, ``t`` is the
time since boot counted from the Unix epoch, and the log's ``time_base`` says so.
"""

from __future__ import annotations

import contextlib
import io
import json
import logging
import mmap
import os

import numpy as np
import pandas as pd

from gins import frames
from gins.errors import InputError
from gins.io.importers import require_navigable
from gins.io.streams import Log
from gins.units import TESLA_PER_GAUSS

log = logging.getLogger(__name__)

RELATIVE_INVALID = 2**31 - 1      # PX4's RELATIVE_TIMESTAMP_INVALID in *_timestamp_relative fields
MAX_TIME_US = 4e15                # stamps beyond 2096 (as UTC) are damage, and would overflow int64 ns
C_ENU_NED = frames.C_ENU_NED   # NED vector -> ENU; its own inverse
C_FRD_FLU = frames.C_FLU_FRD   # FRD vector -> FLU (= C_s^b of an FRD sensor); its own inverse

TOPICS = ["sensor_combined", "sensor_gyro", "sensor_accel", "vehicle_magnetometer", "sensor_mag",
          "vehicle_attitude", "vehicle_gps_position", "sensor_gps", "vehicle_air_data", "airspeed",
          "airspeed_validated", "home_position", "vehicle_local_position"]


# --- conversions (kernels: arrays in, arrays out)

def frd_to_flu(v: np.ndarray) -> np.ndarray:
    """Vectors (..., 3) in PX4's FRD body frame -> our FLU body frame (y and z negated)."""
    return np.asarray(v, dtype=float) @ C_FRD_FLU.T


def ned_to_enu(v: np.ndarray) -> np.ndarray:
    """Vectors (..., 3) in NED -> ENU (x and y swapped, z negated)."""
    return np.asarray(v, dtype=float) @ C_ENU_NED.T


def px4_quat_to_ours(q: np.ndarray) -> np.ndarray:
    """PX4's attitude quaternion [w, x, y, z] (FRD body -> NED, Hamilton) -> our q_b^n (FLU -> ENU).

    ``C_flu^enu = C_ned^enu · C_frd^ned · C_flu^frd``; returns (..., 4) unit quaternions, w >= 0.
    """
    C = C_ENU_NED @ frames.quat_to_dcm(q) @ C_FRD_FLU
    return frames.dcm_to_quat(C)


def first_of_repeats(v: np.ndarray) -> np.ndarray:
    """Mask (n,) of the rows of ``v`` (n, 3) that differ from the row before in any component.

    Old-format ``sensor_combined`` repeats the last magnetometer sample in every IMU row, and about
    one sample in nine again 10 ms later under a new ``magnetometer_timestamp_relative`` (sample.ulg:
    6,759 distinct stamps, 5,997 distinct samples): a repeat is the same measurement, not a new one
    (its noise would count twice), so each sample is kept once, at its first stamp."""
    v = np.asarray(v, dtype=float)
    keep = np.ones(len(v), dtype=bool)
    if len(v) > 1:
        same = (v[1:] == v[:-1]) | (np.isnan(v[1:]) & np.isnan(v[:-1]))
        keep[1:] = ~same.all(axis=1)
    return keep


def cut_short(data) -> bool:
    """Whether ULog bytes end inside a message: the 16-byte file header, then messages of a 3-byte
    header (uint16 payload size, uint8 type) and their payload, walked to the end. pyulog stops
    silently at a cut message (a log whose writing stopped, e.g. at a power loss)."""
    pos, n = 16, len(data)
    while pos + 3 <= n:
        pos += 3 + (data[pos] | data[pos + 1] << 8)
    return pos != n


# --- reading

class _Topics:
    """The ULog's topics by name and instance, with the path for errors."""

    def __init__(self, path: str, ulog, instance: int | None):
        self.path, self.instance, self.ulog = path, instance, ulog
        self.instance_used = False   # a multi-instance topic was read at ``instance``
        self.by_name: dict[str, dict[int, dict]] = {}
        for d in ulog.data_list:
            self.by_name.setdefault(d.name, {})[int(d.multi_id)] = d.data

    def __contains__(self, name: str) -> bool:
        return name in self.by_name

    def get(self, name: str) -> tuple[dict, int] | None:
        """(the topic's columns, its instance): ``instance`` if given (an error if a multi-instance
        topic lacks it), else the lowest one."""
        inst = self.by_name.get(name)
        if not inst:
            return None
        if self.instance is not None and len(inst) > 1:
            if self.instance not in inst:
                raise InputError(f"{self.path}: topic {name} has instance(s) {', '.join(map(str, sorted(inst)))}, "
                                 f"not {self.instance}")
            self.instance_used = True
            return inst[self.instance], self.instance
        k = min(inst)
        return inst[k], k


def _col(d: dict, name: str, path: str, topic: str) -> np.ndarray:
    if name not in d:
        raise InputError(f"{path}: topic {topic} has no field {name}")
    return np.asarray(d[name], dtype=float)


def _vec(d: dict, fmt: str, path: str, topic: str) -> np.ndarray:
    return np.stack([_col(d, fmt.format(i), path, topic) for i in range(3)], -1)


def _stamp_us(d: dict) -> np.ndarray:
    """The sample time [us since boot]: ``timestamp_sample`` when the topic has it, else ``timestamp``."""
    t = d.get("timestamp_sample", d["timestamp"])
    return np.asarray(t, dtype=float)


def _param(ulog, name: str):
    v = ulog.initial_parameters.get(name)
    return float(v) if v is not None and np.isfinite(v) else None


class _Builder:
    """Collects the streams, dropping samples whose time or values are unusable (with a warning)."""

    def __init__(self, path: str, offset_us: float):
        self.path, self.offset_us = path, offset_us
        self.lg = Log(source=path)
        self.problems: list[str] = []

    def add(self, name: str, t_us: np.ndarray, cols: dict[str, np.ndarray], topic: str, *,
            dedupe: bool = False, keep_nan: tuple[str, ...] = (), **meta: str) -> None:
        t_us = np.asarray(t_us, dtype=float)
        t_abs = t_us + self.offset_us
        vals = np.stack([np.asarray(c, dtype=float) for k, c in cols.items() if k not in keep_nan], -1) \
            if len(cols) > len(keep_nan) else np.zeros((len(t_abs), 0))
        ok = np.isfinite(t_abs) & (t_abs > 0) & (t_abs < MAX_TIME_US) & np.isfinite(vals).all(axis=1)
        n = len(t_abs)
        if (~ok).sum():
            self.problems.append(f"{self.path}: {topic}: {int((~ok).sum())} of {n} samples with no valid time "
                                 "or values; dropped")
        # boot time (< 2^53 ns, exact in float64) and the whole-microsecond UTC offset added as integers
        t = np.round(t_us[ok] * 1000.0).astype(np.int64) + np.int64(round(self.offset_us)) * 1000
        df = pd.DataFrame({"t": t, **{k: np.asarray(c, dtype=float)[ok] for k, c in cols.items()}})
        df = df.sort_values("t", kind="stable")
        if dedupe:
            df = df.drop_duplicates("t")
        if len(df) == 0:
            self.problems.append(f"{self.path}: {topic}: no usable sample; stream {name} not written")
            return
        if name in ("imu", "mag"):  # what was applied to the sensor's vectors: C_s^b of PX4's FRD body axes
            meta.setdefault("mount", json.dumps(C_FRD_FLU.tolist()))
            meta.setdefault("mount_source", "PX4 body axes FRD -> FLU")
        self.lg.add(name, df.reset_index(drop=True), topic_px4=topic, **meta)


def _utc_offset_us(path: str, top: _Topics) -> tuple[float, str]:
    """(UTC - boot time [us], how it was found) from the GPS's UTC time; (0, 'boot') without one."""
    for name in ("vehicle_gps_position", "sensor_gps"):
        got = top.get(name)
        if got is None or "time_utc_usec" not in got[0]:
            continue
        d = got[0]
        utc = np.asarray(d["time_utc_usec"], dtype=float)
        boot = np.asarray(d["timestamp"], dtype=float) + np.asarray(d.get("timestamp_time_relative", 0.0), float)
        ok = (utc > 1e15) & (utc < MAX_TIME_US) & np.isfinite(boot)  # after 2001: a real UTC time
        if ok.any():
            return float(np.median(utc[ok] - boot[ok])), f"utc (from {name}.time_utc_usec)"
    return 0.0, "boot (no UTC in the log: t is the time since the autopilot booted, from the Unix epoch)"


def autopilot_declination(params: dict) -> tuple[str, float, str, bool]:
    """How the autopilot's yaw was referenced, from its parameters (PX4's source: ekf2's
    ``Ekf::getMagDeclination`` and the Q estimator's ``ATT_MAG_DECL_A``).

    Returns (the estimator, the declination parameter [deg] (0 when not logged), its name, whether
    the estimator replaced it by its field model's (WMM) declination at the GPS position once it had
    a fix). EKF2's ``EKF2_DECL_TYPE`` bits: 0 use the field model's declination when the GPS
    position is known, 1 save it into ``EKF2_MAG_DECL`` (so the parameter holds the last place's
    value), 2 fuse it as an observation; with bit 0 clear, ``EKF2_MAG_DECL`` always. The yaw is
    relative to true north either way, as good as the declination applied. ``SYS_MC_EST_GROUP``
    other than 2 (multicopters, older PX4) runs the Q attitude estimator (``ATT_MAG_DECL``, made
    automatic by ``ATT_MAG_DECL_A``); PX4's defaults (bit 0 set, ``ATT_MAG_DECL_A`` 1) apply when
    a parameter is not logged."""
    group = params.get("SYS_MC_EST_GROUP")
    ekf2 = "EKF2_MAG_DECL" in params or "EKF2_DECL_TYPE" in params
    q = "ATT_MAG_DECL" in params or "ATT_MAG_DECL_A" in params
    if q and (group is not None and int(group) != 2 or not ekf2):
        auto = bool(int(params.get("ATT_MAG_DECL_A", 1)))
        return "attitude_estimator_q", float(params.get("ATT_MAG_DECL", 0.0)), "ATT_MAG_DECL", auto
    if ekf2:
        auto = bool(int(params.get("EKF2_DECL_TYPE", 7)) & 1)
        return "ekf2", float(params.get("EKF2_MAG_DECL", 0.0)), "EKF2_MAG_DECL", auto
    return "unknown", 0.0, "none in the log (0 assumed)", False


def px4_release(info: dict) -> tuple[int, int] | None:
    """PX4's (major, minor) version from the log's ``ver_sw_release`` (0xMMmmpptt), or None."""
    v = info.get("ver_sw_release")
    try:
        v = int(v)
    except (TypeError, ValueError):
        return None
    return ((v >> 24) & 0xFF, (v >> 16) & 0xFF) if v > 0 else None


def _gps_columns(top: _Topics) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray] | None:
    """(stamps [us since boot], fix_type, eph [m], lat [deg]) of the GPS topic, or None."""
    for name in ("vehicle_gps_position", "sensor_gps"):
        got = top.get(name)
        if got is None or "fix_type" not in got[0]:
            continue
        d = got[0]
        lat = np.asarray(d["latitude_deg"], float) if "latitude_deg" in d else np.asarray(d["lat"], float) * 1e-7
        eph = np.asarray(d["eph"], float) if "eph" in d else np.full(len(lat), np.nan)
        return _stamp_us(d), np.asarray(d["fix_type"], dtype=float), eph, lat
    return None


def ekf2_origin_us(top: _Topics) -> float | None:
    """The boot time [us] ekf2 set its origin (its GPS checks passed), from ``vehicle_local_position``
    (``xy_global``, ``ref_timestamp``); nan when the topic says it was never set, None when not logged."""
    got = top.get("vehicle_local_position")
    if got is None or "xy_global" not in got[0]:
        return None
    d = got[0]
    on = np.asarray(d["xy_global"]).astype(bool)
    if not on.any():
        return float("nan")
    i = int(np.argmax(on))
    ref = float(d["ref_timestamp"][i]) if "ref_timestamp" in d else 0.0
    return ref if 0 < ref <= float(_stamp_us(d)[i]) else float(_stamp_us(d)[i])


def field_model_from_us(top: _Topics, estimator: str, release: tuple[int, int] | None) -> float | None:
    """The boot time [us] from which the autopilot's yaw carries its field model's declination, or None.

    PX4's source: the Q estimator takes it from every GPS message with ``eph`` < 20 m
    (``AttitudeEstimatorQ``, ``ATT_MAG_DECL_A``). ekf2's ``getMagDeclination`` takes it once its origin
    is set (its GPS checks passed: ``vehicle_local_position.xy_global``), and from PX4 1.12 on (PX4-ECL
    4c2355a, 2020-09) already at the first rough fix (``fix_type`` >= 2, ``eph`` < 1000 m); up to 1.11
    (ECL's ``Release_v1.11``) the parameter stays until the origin, which a log can end without. A log
    without ``vehicle_local_position`` and before 1.12: the first 3D fix (the checks' earliest pass)."""
    gps = _gps_columns(top)
    good = None
    if gps is not None:
        t, ft, eph, lat = gps
        good = np.isfinite(lat) & (np.abs(lat) <= 90) & (lat != 0)
    if estimator == "attitude_estimator_q":
        if good is None:
            return None
        ok = good & (eph < 20)
        return float(t[ok].min()) if ok.any() else None
    origin = ekf2_origin_us(top)
    rough = None
    if good is not None:
        ok = good & (ft >= 2) & (eph < 1000)
        rough = float(t[ok].min()) if ok.any() else None
    if release is None or release >= (1, 12):
        times = [x for x in (origin, rough) if x is not None and np.isfinite(x)]
        return min(times) if times else None
    if origin is not None:
        return origin if np.isfinite(origin) else None
    if good is None:
        return None
    ok = good & (ft >= 3)
    return float(t[ok].min()) if ok.any() else None


def rotate_heading(q: np.ndarray, delta_rad: np.ndarray) -> np.ndarray:
    """Our attitudes q_b^n (n, 4) with the heading turned by ``delta_rad`` (clockwise +), pitch and roll
    kept: C' = R_z(-delta) C, the rotation about the up axis."""
    C = frames.rot_z(-np.asarray(delta_rad, dtype=float)) @ frames.quat_to_dcm(q)
    return frames.dcm_to_quat(C)


def _field_declination(lg_gps: pd.DataFrame | None, offset_us: float, base: str) -> float | None:
    """Our model's (IGRF) declination [deg] at the first valid fix and the log's date; None without
    a fix or a date."""
    if lg_gps is None or not base.startswith("utc"):
        return None
    ok = np.isfinite(lg_gps["lat"].to_numpy()) & (lg_gps["fix"].to_numpy() >= 0)
    if not ok.any():
        return None
    import datetime as dt

    from gins import geomag

    r = lg_gps[ok].iloc[0]
    when = dt.datetime.fromtimestamp(int(r["t"]) / 1e9, dt.UTC).replace(tzinfo=None)
    try:
        return float(geomag.declination_deg(geomag.field_enu(float(r["lat"]), float(r["lon"]), 0.0, when)))
    except InputError:   # a date outside the model's span
        return None


def _imu(b: _Builder, top: _Topics, raw: bool) -> None:
    path = b.path
    if not raw and "sensor_combined" in top:
        d, _ = top.get("sensor_combined")
        t = _col(d, "timestamp", path, "sensor_combined")
        gyro = frd_to_flu(_vec(d, "gyro_rad[{}]", path, "sensor_combined"))
        acc = frd_to_flu(_vec(d, "accelerometer_m_s2[{}]", path, "sensor_combined"))
        dt = np.asarray(d.get("gyro_integral_dt", np.zeros(len(t))), dtype=float)
        dt_us = dt * 1e6 if np.nanmedian(dt) < 1.0 else dt  # old logs: float seconds; newer: uint32 us
        dt_us = np.where(np.isfinite(dt_us) & (dt_us >= 0) & (dt_us < 1e6), dt_us, 0.0)
        b.add("imu", t - dt_us / 2, {"gyro_x": gyro[:, 0], "gyro_y": gyro[:, 1], "gyro_z": gyro[:, 2],
                                      "accel_x": acc[:, 0], "accel_y": acc[:, 1], "accel_z": acc[:, 2]},
              "sensor_combined", dedupe=True, frame_id="base_link",
              source="PX4 sensor_combined (calibrated onboard), FRD -> FLU; t mid-interval")
        return
    g, a = top.get("sensor_gyro"), top.get("sensor_accel")
    if g is None or a is None:
        lacks = " and ".join(n for n, v in (("sensor_gyro", g), ("sensor_accel", a)) if v is None)
        if raw:
            also = " (without --raw-imu, its sensor_combined is read)" if "sensor_combined" in top else ""
            raise InputError(f"{path}: no raw IMU data for --raw-imu: the log has no {lacks}{also}")
        return   # no IMU: require_navigable says what the log lacks
    (dg, ig), (da, ia) = g, a
    tg = _stamp_us(dg)
    gyro = frd_to_flu(np.stack([_col(dg, k, path, "sensor_gyro") for k in "xyz"], -1))
    acc = np.stack([_col(da, k, path, "sensor_accel") for k in "xyz"], -1)
    ta = _stamp_us(da)
    order = np.argsort(ta, kind="stable")
    ta, acc = ta[order], acc[order]
    if len(ta) < 2:
        raise InputError(f"{path}: sensor_accel instance {ia} has {len(ta)} sample(s); too few for an IMU")
    acc_at = frd_to_flu(np.stack([np.interp(tg, ta, acc[:, k], left=np.nan, right=np.nan) for k in range(3)], -1))
    b.add("imu", tg, {"gyro_x": gyro[:, 0], "gyro_y": gyro[:, 1], "gyro_z": gyro[:, 2],
                      "accel_x": acc_at[:, 0], "accel_y": acc_at[:, 1], "accel_z": acc_at[:, 2]},
          f"sensor_gyro/sensor_accel instance {ig}/{ia}", dedupe=True, frame_id="px4_board",
          source=f"PX4 sensor_gyro {ig} + sensor_accel {ia} (raw: uncalibrated, the board's frame before "
                 "SENS_BOARD_ROT), FRD -> FLU; accel interpolated to the gyro stamps")
    rot = _param(top.ulog, "SENS_BOARD_ROT")
    if rot:
        b.problems.append(f"{path}: SENS_BOARD_ROT = {rot:.0f}: the raw IMU is in the board's frame, not rotated "
                          "into the vehicle's; give its mount in the calibration profile")


def _mag(b: _Builder, top: _Topics) -> None:
    path = b.path
    if "vehicle_magnetometer" in top:
        d, k = top.get("vehicle_magnetometer")
        m = frd_to_flu(_vec(d, "magnetometer_ga[{}]", path, "vehicle_magnetometer")) * TESLA_PER_GAUSS
        b.add("mag", _stamp_us(d), {"mag_x": m[:, 0], "mag_y": m[:, 1], "mag_z": m[:, 2]},
              f"vehicle_magnetometer {k}", dedupe=True, frame_id="base_link",
              source="PX4 vehicle_magnetometer (calibrated onboard), gauss -> T, FRD -> FLU")
        return
    sc = top.get("sensor_combined")
    if sc is not None and "magnetometer_ga[0]" in sc[0]:
        d = sc[0]
        rel = _col(d, "magnetometer_timestamp_relative", path, "sensor_combined")
        t = _col(d, "timestamp", path, "sensor_combined") + np.where(rel == RELATIVE_INVALID, np.nan, rel)
        ga = _vec(d, "magnetometer_ga[{}]", path, "sensor_combined")
        new = first_of_repeats(ga)
        m = frd_to_flu(ga[new]) * TESLA_PER_GAUSS
        b.add("mag", t[new], {"mag_x": m[:, 0], "mag_y": m[:, 1], "mag_z": m[:, 2]}, "sensor_combined (magnetometer)",
              dedupe=True, frame_id="base_link",
              source="PX4 sensor_combined magnetometer_ga (calibrated onboard; each sample once, at the "
                     "timestamp + magnetometer_timestamp_relative of its first row), gauss -> T, FRD -> FLU")
        return
    if "sensor_mag" in top:
        d, k = top.get("sensor_mag")
        m = frd_to_flu(np.stack([_col(d, c, path, "sensor_mag") for c in "xyz"], -1)) * TESLA_PER_GAUSS
        b.add("mag", _stamp_us(d), {"mag_x": m[:, 0], "mag_y": m[:, 1], "mag_z": m[:, 2]}, f"sensor_mag {k}",
              dedupe=True, frame_id="px4_mag",
              source=f"PX4 sensor_mag {k} (raw: uncalibrated, the sensor's frame), gauss -> T, FRD -> FLU")


def _ahrs(b: _Builder, top: _Topics, ref: dict) -> None:
    """The autopilot's attitude; ``ref`` (from ``_heading_reference``): its heading reference, the
    parameter's declination and, for a true stream, the time of the fix and our declination."""
    got = top.get("vehicle_attitude")
    if got is None:
        return
    d, k = got
    q_px4 = np.stack([_col(d, f"q[{i}]", b.path, "vehicle_attitude") for i in range(4)], -1)
    norm = np.linalg.norm(q_px4, axis=1)
    good = np.isfinite(norm) & (np.abs(norm - 1) < 0.01)
    q = np.full_like(q_px4, np.nan)
    q[good] = px4_quat_to_ours(q_px4[good])
    t = _stamp_us(d)
    # the declination to take out of each sample [deg]: the parameter's (a magnetic stream), or before
    # the first fix the parameter's less ours (a true stream: every sample on our declination)
    if ref["reference"] == "magnetic":
        delta = np.full(len(t), -ref["param_deg"])
    else:
        delta = np.where(t < ref["fix_us"], ref["true_deg"] - ref["param_deg"], 0.0)
    turn = good & (delta != 0)
    if turn.any():
        q[turn] = rotate_heading(q[turn], np.radians(delta[turn]))
    head, pitch, roll = frames.quat_to_euler(np.where(good[:, None], q, [1.0, 0, 0, 0]))
    nan = np.where(good, 1.0, np.nan)
    b.add("ahrs", t, {"heading": np.degrees(head) * nan, "pitch": np.degrees(pitch) * nan,
                      "roll": np.degrees(roll) * nan,
                      "qw": q[:, 0], "qx": q[:, 1], "qy": q[:, 2], "qz": q[:, 3]},
          f"vehicle_attitude {k}", dedupe=True, heading_reference=ref["reference"],
          source=f"PX4 vehicle_attitude (the autopilot's estimate), FRD/NED -> FLU/ENU; {ref['why']}")


def _heading_reference(b: _Builder, top: _Topics, base: str) -> dict:
    """What the autopilot's yaw is relative to, and what the importer makes of it (module docstring)."""
    params = {k: v for k, v in top.ulog.initial_parameters.items() if v is not None and np.isfinite(v)}
    est, param_deg, name, auto = autopilot_declination(params)
    fix_us = field_model_from_us(top, est, px4_release(top.ulog.msg_info_dict)) if auto else None
    if fix_us is None:
        never = ", its field model's never applied in the log: no usable fix, or ekf2's origin not set"
        why = (f"heading = magnetic + {param_deg:g} deg ({name}, {est}" + (never if auto else "")
               + f"): {param_deg:g} deg taken out, magnetic")
        return {"reference": "magnetic", "param_deg": param_deg, "decl_deg": param_deg, "source": name, "why": why}
    ours = _field_declination(b.lg.streams.get("gps"), b.offset_us, base)
    true_deg = param_deg if ours is None else ours
    src = (f"{est}: the field model's (WMM) declination at its GPS position"
           + (f" (IGRF here: {ours:.2f} deg)" if ours is not None else f" (no date: {name} assumed)"))
    why = (f"heading true from {fix_us / 1e6:.2f} s after boot on ({src}); before it {name} = {param_deg:g} deg, "
           f"replaced by {true_deg:.2f} deg")
    return {"reference": "true", "param_deg": param_deg, "true_deg": true_deg, "fix_us": fix_us,
            "decl_deg": true_deg, "source": src, "why": why}


def _gps(b: _Builder, top: _Topics) -> None:
    for name in ("vehicle_gps_position", "sensor_gps"):
        got = top.get(name)
        if got is not None:
            break
    else:
        return
    d, k = got
    path = b.path
    if "latitude_deg" in d:  # PX4 1.14 on
        lat, lon = _col(d, "latitude_deg", path, name), _col(d, "longitude_deg", path, name)
    else:
        lat, lon = _col(d, "lat", path, name) * 1e-7, _col(d, "lon", path, name) * 1e-7
    if "altitude_ellipsoid_m" in d:
        alt, which = _col(d, "altitude_ellipsoid_m", path, name), "ellipsoidal"
    elif "alt_ellipsoid" in d and np.any(np.asarray(d["alt_ellipsoid"]) != 0):
        alt, which = _col(d, "alt_ellipsoid", path, name) * 1e-3, "ellipsoidal"
    elif "altitude_msl_m" in d:
        alt, which = _col(d, "altitude_msl_m", path, name), "MSL (the log has no ellipsoidal altitude)"
    else:
        alt, which = _col(d, "alt", path, name) * 1e-3, "MSL (the log has no ellipsoidal altitude)"
    ft = _col(d, "fix_type", path, name)
    # PX4 fix_type: 0-1 none, 2 2D, 3 3D, 4 DGPS/SBAS, 5 RTK float, 6 RTK fixed -> NavSatStatus
    fix = np.select([ft < 2, ft < 4, ft < 5], [-1.0, 0.0, 1.0], 2.0)
    valid = (np.abs(lat) <= 90) & (np.abs(lon) <= 180) & (fix >= 0)
    # eph is the 1-sigma of each horizontal axis, as PX4 uses it: ekf2 fuses north and east each with the
    # variance max(eph, EKF2_GPS_P_NOISE)^2 (gps_control.cpp, pos_obs_var(pos_var, pos_var)), not a radial
    # error shared by the two axes; our h_std is the same per-axis std (docs/data-model.md, Imported logs)
    h_std = np.where(valid, _col(d, "eph", path, name), np.nan)
    v_std = np.where(valid, _col(d, "epv", path, name), np.nan)
    b.add("gps", _stamp_us(d), {"lat": np.where(valid, lat, np.nan), "lon": np.where(valid, lon, np.nan),
                                "alt": np.where(valid, alt, np.nan), "fix": fix, "h_std": h_std, "v_std": v_std},
          f"{name} {k}", dedupe=True, keep_nan=("lat", "lon", "alt", "h_std", "v_std"),
          source=f"PX4 {name}: altitude {which}; eph/epv as h_std/v_std")


def _baro(b: _Builder, top: _Topics) -> None:
    path = b.path
    units = json.dumps({"alt": "m", "pressure": "Pa"})
    what = "the autopilot's barometric altitude (standard atmosphere), positive up; not read by the filters"
    if "vehicle_air_data" in top:
        d, k = top.get("vehicle_air_data")
        p = np.asarray(d.get("baro_pressure_pa", np.full(len(d["timestamp"]), np.nan)), dtype=float)
        b.add("baro", _stamp_us(d), {"alt": _col(d, "baro_alt_meter", path, "vehicle_air_data"), "pressure": p},
              f"vehicle_air_data {k}", dedupe=True, keep_nan=("pressure",), units=units,
              source=f"PX4 vehicle_air_data: {what}")
        return
    sc = top.get("sensor_combined")
    if sc is not None and "baro_alt_meter" in sc[0]:
        d = sc[0]
        rel = _col(d, "baro_timestamp_relative", path, "sensor_combined")
        if np.all(rel == RELATIVE_INVALID):
            return  # no barometer sample in the whole log (sample.ulg)
        t = _col(d, "timestamp", path, "sensor_combined") + np.where(rel == RELATIVE_INVALID, np.nan, rel)
        alt = _col(d, "baro_alt_meter", path, "sensor_combined")
        b.add("baro", t, {"alt": alt, "pressure": np.full(len(t), np.nan)}, "sensor_combined (barometer)",
              dedupe=True, keep_nan=("pressure",), units=units, source=f"PX4 sensor_combined baro_alt_meter: {what}")


def _speed(b: _Builder, top: _Topics) -> None:
    for name in ("airspeed", "airspeed_validated"):
        got = top.get(name)
        if got is not None and "true_airspeed_m_s" in got[0]:
            d, k = got
            b.add("speed", _stamp_us(d), {"speed": _col(d, "true_airspeed_m_s", b.path, name)}, f"{name} {k}",
                  dedupe=True, frame_id="base_link",
                  source=f"PX4 {name}.true_airspeed_m_s: speed through the air along body x (the wind is "
                         "its current)")
            return


def _home(lg: Log, top: _Topics) -> None:
    """The home position, when the log has one, as the log's ``home_lat``/``home_lon``/``home_alt``."""
    got = top.get("home_position")
    if got is not None and {"lat", "lon"} <= set(got[0]):
        d = got[0]
        lat, lon = np.asarray(d["lat"], float), np.asarray(d["lon"], float)
        alt = np.asarray(d.get("alt", np.full(len(lat), np.nan)), float)
        ok = (np.isfinite(lat) & np.isfinite(lon) & (np.abs(lat) <= 90) & (np.abs(lon) <= 180)
              & ((lat != 0) | (lon != 0)))
        if ok.any():
            i = int(np.flatnonzero(ok)[-1])
            lg.meta.update(home_lat=repr(float(lat[i])), home_lon=repr(float(lon[i])), home_alt=repr(float(alt[i])),
                           home_source="home_position")
            return
    got = top.get("vehicle_local_position")
    if got is not None and {"ref_lat", "ref_lon", "xy_global"} <= set(got[0]):
        d = got[0]
        ok = (np.asarray(d["xy_global"]) != 0) & np.isfinite(np.asarray(d["ref_lat"], float))
        if ok.any():
            i = int(np.flatnonzero(ok)[-1])
            lg.meta.update(home_lat=repr(float(d["ref_lat"][i])), home_lon=repr(float(d["ref_lon"][i])),
                           home_alt=repr(float(d.get("ref_alt", [np.nan] * len(ok))[i])),
                           home_source="vehicle_local_position.ref_lat/ref_lon (the EKF's origin)")


def _open(path: str):
    try:
        from pyulog import ULog
    except ImportError:
        raise InputError("reading PX4 ULog files needs pyulog: pip install 'gins[px4]'") from None
    said = io.StringIO()  # pyulog prints its findings on stdout: kept off the command's output
    try:
        with open(path, "rb") as fh, contextlib.redirect_stdout(said):
            return ULog(fh, message_name_filter_list=TOPICS, disable_str_exceptions=True)
    except MemoryError:
        raise InputError(f"{path}: not a readable ULog file (it asks for more memory than there is)") from None
    except (OSError, IsADirectoryError) as exc:
        raise InputError(f"{path}: cannot be read ({exc.strerror or exc})") from None
    except Exception as exc:  # pyulog raises many types on damaged bytes
        raise InputError(f"{path}: not a readable PX4 ULog file ({type(exc).__name__}: {str(exc)[:100]})") from None
    finally:
        for line in said.getvalue().splitlines():
            log.debug("%s: pyulog: %s", path, line)


def _cut_short_file(path: str) -> bool:
    with open(path, "rb") as fh:
        if os.fstat(fh.fileno()).st_size == 0:
            return True
        with mmap.mmap(fh.fileno(), 0, access=mmap.ACCESS_READ) as data:
            return cut_short(data)


def read_ulog(path: str | os.PathLike, instance: int | None = None, raw_imu: bool = False) -> Log:
    """A PX4 ULog file as a Log (module docstring: what is read and how it is converted).

    Parameters
    ----------
    path : the ``.ulg`` file
    instance : which instance of multi-instance topics (default: the first)
    raw_imu : read ``sensor_gyro``/``sensor_accel`` instead of ``sensor_combined``
    """
    path = os.fspath(path)
    if not os.path.isfile(path):
        raise InputError(f"{path}: no such file")
    ulog = _open(path)
    top = _Topics(path, ulog, instance)
    with np.errstate(all="ignore"):
        offset, base = _utc_offset_us(path, top)
        b = _Builder(path, offset)
        try:
            _imu(b, top, raw_imu)
            _mag(b, top)
            _gps(b, top)
            ref = _heading_reference(b, top, base)
            _ahrs(b, top, ref)
            _baro(b, top)
            _speed(b, top)
        except (KeyError, ValueError, TypeError, IndexError) as exc:  # a field of an unexpected shape or type
            raise InputError(f"{path}: unexpected ULog content ({type(exc).__name__}: {str(exc)[:100]})") from None
        lg = b.lg
        require_navigable(lg, path)
        _home(lg, top)
    info = ulog.msg_info_dict
    lg.meta.update({
        "declination_deg": repr(float(ref["decl_deg"])),
        "declination_source": ref["source"],
        "time_base": base,
        "import.source": "PX4 ULog",
        "import.files": json.dumps([os.path.basename(path)]),
        "px4.hardware": str(info.get("ver_hw", ""))[:100],
        "px4.software": str(info.get("ver_sw", ""))[:100],
    })
    for p in ("SENS_BOARD_ROT", "CAL_MAG0_ROT", "SYS_AUTOSTART", "SYS_MC_EST_GROUP", "EKF2_DECL_TYPE", "EKF2_MAG_DECL",
              "ATT_MAG_DECL", "ATT_MAG_DECL_A"):
        v = _param(ulog, p)
        if v is not None:
            lg.meta[f"px4.{p}"] = repr(v)
    if getattr(ulog, "file_corruption", False):
        b.problems.append(f"{path}: pyulog found corrupt data in the file; what could be parsed was read")
    elif not ulog.has_data_appended and _cut_short_file(path):
        b.problems.append(f"{path}: the file ends inside a message (cut short, as when the logging stopped "
                          "abruptly); what precedes was read")
    if instance is not None and not top.instance_used:
        b.problems.append(f"{path}: --instance {instance} not used: no topic read has more than one instance "
                          "(instance 0 of each was read)")
    for p in b.problems:
        log.warning(p)
    lg.problems.extend(b.problems)
    return lg
