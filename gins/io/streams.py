"""The log data model (docs/data-model.md#logs-and-streams): named streams of time-sorted columns.

A stream is a pandas DataFrame with an int64 ``t`` column (ns since the Unix
epoch, the sample time) and SI-unit columns, except angles in degrees in the
``ahrs``, ``gps``, ``truth`` and ``nav`` streams as docs/data-model.md#the-streams has them.
"""

from __future__ import annotations

import re
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np

from gins.errors import InputError

if TYPE_CHECKING:  # pandas is imported where a DataFrame is made (``gins info`` reads without it)
    import pandas as pd


@dataclass(frozen=True)
class StreamSpec:
    """A known stream: its columns with units, default MCAP topic and message type."""

    name: str
    columns: dict[str, str]
    topic: str
    msg_type: str
    description: str


_IMU_COLS = {"gyro_x": "rad/s", "gyro_y": "rad/s", "gyro_z": "rad/s",
             "accel_x": "m/s^2", "accel_y": "m/s^2", "accel_z": "m/s^2"}

STREAMS: dict[str, StreamSpec] = {s.name: s for s in [
    StreamSpec("imu", _IMU_COLS, "/imu", "sensor_msgs/msg/Imu",
               "angular rate and specific force, body frame FLU"),
    StreamSpec("imu_clean", _IMU_COLS, "/imu_clean", "sensor_msgs/msg/Imu",
               "error-free IMU (simulated logs only)"),
    StreamSpec("mag", {"mag_x": "T", "mag_y": "T", "mag_z": "T"}, "/mag",
               "sensor_msgs/msg/MagneticField", "magnetic field, sensor frame"),
    StreamSpec("speed", {"speed": "m/s"}, "/speed", "geometry_msgs/msg/TwistStamped",
               "speed through water (or DR speed) along body x"),
    StreamSpec("depth", {"depth": "m", "pressure": "Pa"}, "/pressure",
               "sensor_msgs/msg/FluidPressure", "depth (positive down) and absolute pressure"),
    StreamSpec("baro", {"alt": "m", "pressure": "Pa"}, "/baro", "gins_msgs/msg/Baro",
               "barometric altitude (standard atmosphere, positive up; not an ellipsoidal height) and static "
               "pressure; not read by the filters"),
    StreamSpec("gps", {"lat": "deg", "lon": "deg", "alt": "m", "fix": "NavSatStatus",
                       "h_std": "m", "v_std": "m"}, "/gps", "sensor_msgs/msg/NavSatFix",
               "GNSS fixes; fix < 0 means no fix"),
    StreamSpec("nav_fix", {"lat": "deg", "lon": "deg", "alt": "m", "fix": "NavSatStatus",
                           "h_std": "m", "v_std": "m"}, "/nav/fix", "sensor_msgs/msg/NavSatFix",
               "the navigation solution as fixes (for Foxglove / ROS 2 tools)"),
    StreamSpec("nav_odom", {"x": "m", "y": "m", "z": "m", "qw": "1", "qx": "1", "qy": "1", "qz": "1",
                            "vx": "m/s", "vy": "m/s", "vz": "m/s"}, "/nav/odom", "nav_msgs/msg/Odometry",
               "the solution as odometry: position ENU from the first epoch, attitude FLU to ENU, body velocity"),
    StreamSpec("ahrs", {"heading": "deg", "pitch": "deg", "roll": "deg",
                        "qw": "1", "qx": "1", "qy": "1", "qz": "1"}, "/ahrs",
               "sensor_msgs/msg/Imu", "reference attitude, body FLU to ENU"),
]}

TIME = "t"
_NAME = re.compile(r"[A-Za-z0-9_]+")


def safe_stream_name(text: str) -> str:
    """A stream name made from untrusted text (a topic, file metadata): letters, digits and
    ``_`` only, so that ``<stream>.parquet`` can never leave its folder."""
    return re.sub(r"[^A-Za-z0-9_]+", "_", text).strip("_")[:100] or "stream"


def default_topic(stream: str) -> str:
    spec = STREAMS.get(stream)
    return spec.topic if spec else f"/{stream}"


def stream_units(stream: str, columns, meta: dict | None = None) -> dict[str, str]:
    """Units of a stream's columns: the data model's, overridden by the stream's own
    ``units`` metadata (JSON {column: unit}, e.g. raw magnetometer ``counts``)."""
    import json

    spec = STREAMS.get(stream)
    known = spec.columns if spec else {}
    units = {"t": "ns"}
    units.update({c: known[c] for c in columns if c in known})
    raw = (meta or {}).get("units")
    if raw:
        try:
            given = json.loads(raw) if isinstance(raw, str) else dict(raw)
        except (ValueError, TypeError):
            given = {}
        if isinstance(given, dict):
            units.update({c: u for c, u in given.items() if c in columns})
    return units


def missing_streams_error(source: str | None, missing, purpose: str, present) -> InputError:
    """The error of a log (read from ``source``) that lacks the streams ``missing`` that ``purpose``
    needs; ``present``: the names of its streams."""
    have = ", ".join(sorted(present)) or "none"
    return InputError(f"{source + ': ' if source else ''}{purpose} needs stream(s) "
                      f"{', '.join(missing)}, not in the log (streams present: {have})")


@dataclass
class Log:
    """A navigation log: streams by name, with metadata.

    Attributes
    ----------
    streams : {name: DataFrame with an int64 ``t`` column [ns] and SI columns}
    meta : log-level metadata (str -> str; structured values as JSON text)
    stream_meta : per stream, str -> str (topic, type, frame_id, units, source, ...)
    skipped : topics not read: {topic: {"type": .., "count": .., "reason": ..}}
    source : the file or folder the log was read from
    problems : warnings raised while reading (truncation, ...)
    """

    streams: dict[str, pd.DataFrame] = field(default_factory=dict)
    meta: dict[str, str] = field(default_factory=dict)
    stream_meta: dict[str, dict[str, str]] = field(default_factory=dict)
    skipped: dict[str, dict] = field(default_factory=dict)
    source: str | None = None
    problems: list[str] = field(default_factory=list)

    def __contains__(self, name: str) -> bool:
        return name in self.streams

    def __getitem__(self, name: str) -> pd.DataFrame:
        return self.streams[name]

    def add(self, name: str, table: pd.DataFrame | dict, **meta: str) -> None:
        """Add (or replace) a stream (a DataFrame, a ``gins.io.frame.Frame`` as it is, or a mapping
        of columns made a DataFrame); ``t`` must be int64 nanoseconds."""
        from gins.io.frame import Frame

        if isinstance(table, Frame):
            df = table
        else:
            import pandas as pd

            df = table if isinstance(table, pd.DataFrame) else pd.DataFrame(table)
        if not isinstance(name, str) or not _NAME.fullmatch(name):
            raise ValueError(f"stream name {name!r}: use letters, digits and _ (see safe_stream_name)")
        if TIME not in df.columns:
            raise ValueError(f"stream {name!r} has no 't' column")
        if df[TIME].dtype != np.int64:
            raise ValueError(f"stream {name!r}: 't' must be int64 nanoseconds, got {df[TIME].dtype}")
        self.streams[name] = df.reset_index(drop=True)
        self.stream_meta.setdefault(name, {}).update(meta)

    def require(self, names, purpose: str) -> None:
        """Raise a clear error naming the streams that ``purpose`` needs and the log lacks."""
        missing = [n for n in names if n not in self.streams or len(self.streams[n]) == 0]
        if missing:
            raise missing_streams_error(self.source, missing, purpose, self.streams)

    def t0(self) -> int:
        """Earliest sample time over all streams [ns]."""
        starts = [int(df[TIME].min()) for df in self.streams.values() if len(df)]
        if not starts:
            raise InputError(f"{self.source or 'log'}: no samples")
        return min(starts)
