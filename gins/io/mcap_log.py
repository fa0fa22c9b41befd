"""Logs <-> MCAP (ROS 2 profile, CDR): which stream is which message, field by field.

Known streams map to standard message types (docs/data-model.md#mcap); any other
stream of numeric columns is written as a flat ``gins_msgs/msg/<Name>``
message (a ``std_msgs/Header`` and one field per column), which ROS 2 tools
decode from its schema text, so that every stream round-trips bit-exactly.
"""

from __future__ import annotations

import contextlib
import json
import os
import re
from collections import defaultdict
from typing import TYPE_CHECKING

import numpy as np

from gins import __version__, frames
from gins.errors import InputError
from gins.io import cdr
from gins.io.mcap_file import (
    MAX_CHUNK_BYTES,
    MESSAGE_HEADER,
    MESSAGE_HEADER_SIZE,
    McapFormatError,
    McapReader,
    McapWriter,
)
from gins.io.ros2_msgs import DEFINITIONS, parse_schema_text, schema_text, short_name
from gins.io.streams import STREAMS, TIME, Log, default_topic, safe_stream_name, stream_units
from gins.units import NS, depth_to_pressure, pressure_to_depth

if TYPE_CHECKING:
    import pandas as pd

GENERIC_PACKAGE = "gins_msgs"
_DTYPE_TO_ROS = {"float64": "float64", "float32": "float32", "int64": "int64", "int32": "int32",
                 "int16": "int16", "int8": "int8", "uint8": "uint8", "uint16": "uint16",
                 "uint32": "uint32", "uint64": "uint64", "bool": "bool"}


def _stamp_fields(t: np.ndarray) -> dict[str, np.ndarray]:
    sec = np.floor_divide(t, NS)
    if sec.size and (sec.min() < -(2**31) or sec.max() >= 2**31):
        raise InputError("sample times do not fit a ROS 2 stamp (int32 seconds)")
    return {"header.stamp.sec": sec.astype(np.int32),
            "header.stamp.nanosec": (t - sec * NS).astype(np.uint32)}


def _stamp(values: dict[str, np.ndarray]) -> np.ndarray:
    return values["header.stamp.sec"].astype(np.int64) * NS + values["header.stamp.nanosec"].astype(np.int64)


def _col(df: pd.DataFrame, name: str, default=np.nan) -> np.ndarray:
    if name in df.columns:
        return df[name].to_numpy()
    return np.full(len(df), default)


# ------------------------------------------------------------------- codecs
class Codec:
    """Maps a stream's columns to one message type's fields and back."""

    msg_type: str
    fields_wanted: list[str]

    def __init__(self, msg_type: str, definitions: dict[str, str] | None = None):
        self.msg_type = msg_type
        self.definitions = definitions or DEFINITIONS
        self.fields = cdr.flatten(msg_type, self.definitions)

    def encode(self, df: pd.DataFrame) -> dict[str, np.ndarray]:
        raise NotImplementedError

    def decode(self, v: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
        raise NotImplementedError

    def schema(self) -> str:
        return schema_text(self.msg_type, self.definitions)


class ImuRatesCodec(Codec):
    fields_wanted = ["angular_velocity.x", "angular_velocity.y", "angular_velocity.z",
                     "linear_acceleration.x", "linear_acceleration.y", "linear_acceleration.z"]
    _cols = ["gyro_x", "gyro_y", "gyro_z", "accel_x", "accel_y", "accel_z"]

    def __init__(self):
        super().__init__("sensor_msgs/msg/Imu")

    def encode(self, df):
        v = {f: _col(df, c) for f, c in zip(self.fields_wanted, self._cols, strict=True)}
        cov = np.zeros((len(df), 9))
        cov[:, 0] = -1.0  # REP-145: orientation not provided
        v["orientation_covariance"] = cov
        v["orientation.w"] = np.zeros(len(df))
        return v

    def decode(self, v):
        return {c: v[f] for f, c in zip(self.fields_wanted, self._cols, strict=True)}


class OrientationCodec(Codec):
    fields_wanted = ["orientation.x", "orientation.y", "orientation.z", "orientation.w"]

    def __init__(self):
        super().__init__("sensor_msgs/msg/Imu")

    def encode(self, df):
        if all(c in df.columns for c in ("qw", "qx", "qy", "qz")):
            q = df[["qw", "qx", "qy", "qz"]].to_numpy()
        else:
            q = frames.euler_to_quat(*(np.radians(_col(df, c)) for c in ("heading", "pitch", "roll")))
        n = len(df)
        cov = np.zeros((n, 9))
        cov[:, 0] = -1.0
        return {"orientation.w": q[:, 0], "orientation.x": q[:, 1], "orientation.y": q[:, 2],
                "orientation.z": q[:, 3], "angular_velocity_covariance": cov,
                "linear_acceleration_covariance": cov}

    def decode(self, v):
        q = np.stack([v["orientation.w"], v["orientation.x"], v["orientation.y"], v["orientation.z"]], -1)
        h, p, r = frames.quat_to_euler(q) if len(q) else (np.zeros(0),) * 3
        return {"heading": np.degrees(h), "pitch": np.degrees(p), "roll": np.degrees(r),
                "qw": q[:, 0], "qx": q[:, 1], "qy": q[:, 2], "qz": q[:, 3]}


class MagCodec(Codec):
    fields_wanted = ["magnetic_field.x", "magnetic_field.y", "magnetic_field.z"]

    def __init__(self):
        super().__init__("sensor_msgs/msg/MagneticField")

    def encode(self, df):
        return {f: _col(df, c) for f, c in zip(self.fields_wanted, ("mag_x", "mag_y", "mag_z"), strict=True)}

    def decode(self, v):
        return {c: v[f] for f, c in zip(self.fields_wanted, ("mag_x", "mag_y", "mag_z"), strict=True)}


class SpeedCodec(Codec):
    fields_wanted = ["twist.linear.x"]

    def __init__(self):
        super().__init__("geometry_msgs/msg/TwistStamped")

    def encode(self, df):
        return {"twist.linear.x": _col(df, "speed")}

    def decode(self, v):
        return {"speed": v["twist.linear.x"]}


class PressureCodec(Codec):
    fields_wanted = ["fluid_pressure"]

    def __init__(self):
        super().__init__("sensor_msgs/msg/FluidPressure")

    def encode(self, df):
        p = _col(df, "pressure") if "pressure" in df.columns else depth_to_pressure(_col(df, "depth"))
        return {"fluid_pressure": p}

    def decode(self, v):
        p = v["fluid_pressure"]
        return {"depth": pressure_to_depth(p), "pressure": p}


class NavSatCodec(Codec):
    fields_wanted = ["latitude", "longitude", "altitude", "status.status", "position_covariance",
                     "position_covariance_type"]

    def __init__(self):
        super().__init__("sensor_msgs/msg/NavSatFix")

    def encode(self, df):
        n = len(df)
        hs, vs = _col(df, "h_std"), _col(df, "v_std")
        known = np.isfinite(hs) & np.isfinite(vs)
        cov = np.zeros((n, 9))
        cov[:, 0] = cov[:, 4] = np.where(known, hs * hs, 0.0)
        cov[:, 8] = np.where(known, vs * vs, 0.0)
        fix = _col(df, "fix", 0)
        return {"latitude": _col(df, "lat"), "longitude": _col(df, "lon"), "altitude": _col(df, "alt"),
                "status.status": fix.astype(np.int8), "status.service": np.ones(n, np.uint16),
                "position_covariance": cov,
                "position_covariance_type": np.where(known, 2, 0).astype(np.uint8)}

    def decode(self, v):
        cov = v["position_covariance"]
        known = v["position_covariance_type"] > 0
        return {"lat": v["latitude"], "lon": v["longitude"], "alt": v["altitude"],
                "fix": v["status.status"].astype(np.int8),
                "h_std": np.where(known, np.sqrt(np.abs(cov[:, 0])), np.nan),
                "v_std": np.where(known, np.sqrt(np.abs(cov[:, 8])), np.nan)}


class OdometryCodec(Codec):
    _map = {"x": "pose.pose.position.x", "y": "pose.pose.position.y", "z": "pose.pose.position.z",
            "qw": "pose.pose.orientation.w", "qx": "pose.pose.orientation.x", "qy": "pose.pose.orientation.y",
            "qz": "pose.pose.orientation.z", "vx": "twist.twist.linear.x", "vy": "twist.twist.linear.y",
            "vz": "twist.twist.linear.z"}
    fields_wanted = list(_map.values())

    def __init__(self):
        super().__init__("nav_msgs/msg/Odometry")

    def encode(self, df):
        return {f: _col(df, c) for c, f in self._map.items()}

    def decode(self, v):
        return {c: v[f] for c, f in self._map.items()}


def _camel(stream: str) -> str:
    return "".join(p[:1].upper() + p[1:] for p in re.split(r"[^A-Za-z0-9]+", stream) if p) or "Table"


class TableCodec(Codec):
    """A flat message of numeric columns: any stream without a standard type."""

    def __init__(self, stream: str | None = None, columns: dict[str, np.dtype] | None = None,
                 msg_type: str | None = None, definitions: dict[str, str] | None = None):
        if definitions is None:
            msg_type = f"{GENERIC_PACKAGE}/msg/{_camel(stream or 'table')}"
            lines = ["std_msgs/Header header"]
            for c, dt in columns.items():
                try:
                    ros = _DTYPE_TO_ROS.get(np.dtype(dt).name)
                except TypeError:
                    ros = None
                if ros is None or not re.fullmatch(r"[a-z][a-z0-9_]*", c):
                    raise InputError(f"column {c!r} ({dt}) cannot be written to MCAP")
                lines.append(f"{ros} {c}")
            definitions = dict(DEFINITIONS)
            definitions[short_name(msg_type)] = "\n".join(lines) + "\n"
        super().__init__(msg_type, definitions)
        self.fields_wanted = [f.name for f in self.fields if isinstance(f, cdr.Prim)
                              and not f.name.startswith("header.")]

    def encode(self, df):
        return {c: df[c].to_numpy() for c in self.fields_wanted}

    def decode(self, v):
        return {c: (v[c].astype(bool) if self._is_bool(c) else v[c]) for c in self.fields_wanted}

    def _is_bool(self, c: str) -> bool:
        text = self.definitions[short_name(self.msg_type)]
        return bool(re.search(rf"^bool {re.escape(c)}$", text, flags=re.M))


def _depth_is_hydrostatic(df) -> bool:
    """Whether the depth column is what the reader recomputes from the pressure (to 1 mm); ``df``:
    a DataFrame or a mapping of column to array. Holds for a whole stream iff it holds for each of
    its pieces."""
    if df is None or "depth" not in df or "pressure" not in df or not len(df[TIME] if TIME in df else df["depth"]):
        return True
    d = np.asarray(df["depth"], dtype=float)
    back = pressure_to_depth(np.asarray(df["pressure"], dtype=float))
    both = np.isfinite(d) & np.isfinite(back)
    return bool(np.array_equal(np.isfinite(d), np.isfinite(back)) and np.all(np.abs(d[both] - back[both]) < 1e-3))


def codec_for_stream(stream: str, df: pd.DataFrame | None = None, hydrostatic: bool | None = None) -> Codec:
    """The codec of a stream: its standard message type, else a table message of its columns
    (``df``: the stream, or a piece of it with its columns and types; ``hydrostatic``: whether a
    depth stream's depth is the nominal hydrostatic one, if known without ``df``'s rows)."""
    if stream in ("imu", "imu_clean"):
        return ImuRatesCodec()
    if stream == "ahrs":
        return OrientationCodec()
    if stream == "mag":
        return MagCodec()
    if stream == "speed" and df is not None and set(df.columns) - {TIME, "t_log", "speed"}:
        # more than the speed (a flight model's glide angle): TwistStamped would lose it
        cols = {c: df[c].dtype for c in df.columns if c not in (TIME, "t_log")}
        return TableCodec(stream, cols)
    if stream == "speed":
        return SpeedCodec()
    if stream == "depth" and not (_depth_is_hydrostatic(df) if hydrostatic is None else hydrostatic):
        # a depth not from the nominal hydrostatic law (a vendor's latitude- and density-corrected
        # depth): FluidPressure would lose it, so both columns go as a table message
        cols = {c: df[c].dtype for c in df.columns if c not in (TIME, "t_log")}
        return TableCodec(stream, cols)
    if stream == "depth":
        return PressureCodec()
    if stream in ("gps", "nav_fix"):
        return NavSatCodec()
    if stream == "nav_odom":
        return OdometryCodec()
    cols = {c: df[c].dtype for c in df.columns if c not in (TIME, "t_log")}
    return TableCodec(stream, cols)


_TYPE_TO_CODEC = {"sensor_msgs/Imu": ImuRatesCodec, "sensor_msgs/MagneticField": MagCodec,
                  "geometry_msgs/TwistStamped": SpeedCodec, "sensor_msgs/FluidPressure": PressureCodec,
                  "sensor_msgs/NavSatFix": NavSatCodec, "nav_msgs/Odometry": OdometryCodec}


def _stream_name(topic: str, channel_meta: dict[str, str], topics: dict[str, str]) -> str:
    for stream, t in topics.items():
        if t == topic:
            return stream
    if "gins.stream" in channel_meta:
        return safe_stream_name(channel_meta["gins.stream"])
    for stream, spec in STREAMS.items():
        if spec.topic == topic:
            return stream
    return safe_stream_name(topic)


def _codec_for_channel(stream: str, schema) -> Codec | None:
    name = short_name(schema.name)
    if name.startswith(GENERIC_PACKAGE + "/"):
        defs = dict(DEFINITIONS)
        defs.update(parse_schema_text(schema.name, schema.data.decode("utf-8", "replace")))
        try:
            return TableCodec(msg_type=schema.name, definitions=defs)
        except (ValueError, KeyError):
            return None
    if name == "sensor_msgs/Imu" and stream == "ahrs":
        return OrientationCodec()
    cls = _TYPE_TO_CODEC.get(name)
    return cls() if cls else None


# ---------------------------------------------------------------- reading
class _Decoder:
    """The sink of ``McapReader``: each channel's messages decoded into columns (``read_mcap``'s
    rules: topics to streams, the codec of each message type, what is skipped and why); the
    decoded pieces go to ``keep(cid, stream, cols)``."""

    def __init__(self, path: str, topics: dict[str, str], keep, streams=None, light: bool = False):
        self.path, self.topics, self.keep = path, topics, keep
        # light: after a channel's first piece, only the stamps of its messages are decoded (and
        # all of a depth stream, as whether its depth is hydrostatic needs them): a pre-pass's read
        self.light = light
        self.whole: set[int] = set()   # channels decoded whole in a chunk before (``stream_mcap_columns``)
        self.wanted = None if streams is None else set(streams)
        self.unwanted: set[int] = set()   # channels of streams not asked for
        self.codecs: dict[int, tuple[str, Codec | None]] = {}
        self.strings: dict[int, dict[str, str]] = {}
        self.skipped: dict[str, dict] = {}
        self.undecodable: dict[str, int] = defaultdict(int)

    def __call__(self, ch, schema, rec, lt, order):
        codecs, skipped = self.codecs, self.skipped
        if ch.id not in codecs:
            stream = _stream_name(ch.topic, ch.metadata, self.topics)
            codec = None
            reason = ""
            if self.wanted is not None and stream not in self.wanted:
                codecs[ch.id] = (stream, None)   # not asked for: neither decoded nor listed as skipped
                self.unwanted.add(ch.id)
                return
            if schema is None or ch.message_encoding != "cdr":
                reason = f"encoding {ch.message_encoding!r} is not CDR" if schema else "no schema"
            else:
                try:
                    codec = _codec_for_channel(stream, schema)
                except (ValueError, KeyError) as exc:
                    reason = f"its schema is unusable ({exc})"
                else:
                    if codec is None:
                        reason = f"message type {schema.name} is not one gins reads"
            codecs[ch.id] = (stream, codec)
            if codec is None:
                skipped[ch.topic] = {"type": schema.name if schema else "", "count": 0, "reason": reason}
        stream, codec = codecs[ch.id]
        if codec is None:
            if ch.id not in self.unwanted:
                skipped[ch.topic]["count"] += len(rec)
            return
        ok, sizes = cdr.checked_layout(rec, MESSAGE_HEADER_SIZE, codec.fields)
        if not ok.all():
            self.undecodable[ch.topic] += int((~ok).sum())
            rec, lt, order, sizes = rec[ok], lt[ok], order[ok], None
            if len(rec) == 0:
                return
        light = self.light and ch.id in self.whole and stream != "depth"
        v, strs = cdr.decode(rec, MESSAGE_HEADER_SIZE, codec.fields,
                             ["header.stamp.sec", "header.stamp.nanosec", *([] if light else codec.fields_wanted)],
                             sizes=sizes)
        cols = {TIME: _stamp(v)}
        if not light:
            with np.errstate(all="ignore"):  # values from a file may be anything (inf, NaN): data, not errors
                cols.update(codec.decode(v))
        cols["_log_time"] = lt
        cols["_order"] = order
        self.keep(ch.id, stream, cols)
        self.strings.setdefault(ch.id, strs)

    def stream_meta(self, reader, cid: int) -> dict[str, str]:
        ch = reader.channels[cid]
        meta = {k[5:]: v for k, v in ch.metadata.items() if k.startswith("gins.") and k != "gins.stream"}
        schema = reader.schemas.get(ch.schema_id)
        meta.update({"topic": ch.topic, "type": schema.name if schema else "",
                     "frame_id": self.strings.get(cid, {}).get("header.frame_id", "")})
        return meta

    def problems(self, report, n: int) -> list[str]:
        """The read's problems as ``Log.problems`` says them (``n`` messages read in all)."""
        for topic, k in self.undecodable.items():
            report.messages_lost += k
            report.problems.append(f"topic {topic}: {k} messages are not valid CDR of their type; skipped")
        if report.truncated:
            return [f"{self.path}: file is truncated ({'; '.join(report.problems)}); "
                    f"{report.bytes_lost} of {report.file_size} bytes lost, {n} messages recovered"]
        out = [f"{self.path}: {p}" for p in report.problems]
        if report.messages_lost:
            out.append(f"{self.path}: {report.messages_lost} messages lost in all, {n} read")
        return out


def _ordered(parts: list[dict[str, np.ndarray]]) -> dict[str, np.ndarray]:
    """One channel's pieces joined, in file order (records of different lengths come apart)."""
    cols = {k: np.concatenate([p[k] for p in parts]) for k in parts[0]}
    order = cols.pop("_order")
    if np.any(np.diff(order) < 0):
        idx = np.argsort(order, kind="stable")
        cols = {k: v[idx] for k, v in cols.items()}
    return cols


class _Columns:
    """One channel's decoded columns, each chunk's piece written at once into arrays sized from
    the summary's message count (``capacity``, a hint: the arrays grow by doubling past it and are
    cut to what was read), so a long log costs no joining pass and no second copy in memory."""

    MAX_HINT = 1 << 24   # rows preallocated at most from a count read from the file

    def __init__(self, capacity: int):
        self.capacity = max(1, min(int(capacity), self.MAX_HINT))
        self.n = 0
        self.cols: dict[str, np.ndarray] = {}

    def add(self, piece: dict[str, np.ndarray]) -> None:
        k = len(piece[TIME])
        if not self.cols:
            self.cols = {c: np.empty((self.capacity, *v.shape[1:]), v.dtype) for c, v in piece.items()}
        if self.n + k > self.capacity:
            self.capacity = max(2 * self.capacity, self.n + k)
            for c, v in self.cols.items():
                grown = np.empty((self.capacity, *v.shape[1:]), v.dtype)
                grown[: self.n] = v[: self.n]
                self.cols[c] = grown
        for c, v in piece.items():
            self.cols[c][self.n : self.n + k] = v
        self.n += k

    def result(self) -> dict[str, np.ndarray]:
        """The columns in file order (``_order`` dropped)."""
        n = self.n
        cols = {c: (v[:n].copy() if n < len(v) // 2 else v[:n]) for c, v in self.cols.items()}
        order = cols.pop("_order")
        if np.any(order[1:] < order[:-1]):
            idx = np.argsort(order, kind="stable")
            cols = {c: v[idx] for c, v in cols.items()}
        return cols


def read_mcap_columns(path: str | os.PathLike, topics: dict[str, str] | None = None, ignore_crc: bool = False,
                      streams=None) -> tuple[Log, dict[str, dict[str, np.ndarray]]]:
    """Read an MCAP log into numpy columns, without pandas: ``read_mcap``'s streams and rules.

    Parameters
    ----------
    path, topics, ignore_crc : as ``read_mcap``
    streams : names of the streams to decode (None: all); the others' messages are not decoded

    Returns
    -------
    log : a Log without rows: metadata, ``stream_meta``, ``skipped`` and ``problems`` of the read
    columns : {stream: {column: array}}, each stream's ``t`` [int64 ns], its decoded columns and
        ``t_log`` where the log times differ from the stamps, in file order
    """
    path = os.fspath(path)
    reader = McapReader(path, ignore_crc=ignore_crc)
    buffers: dict[int, _Columns] = {}

    def keep(cid, stream, piece):
        if cid not in buffers:
            buffers[cid] = _Columns(reader.message_counts.get(cid, 0) or len(piece[TIME]))
        buffers[cid].add(piece)

    dec = _Decoder(path, topics or {}, keep, streams)
    try:
        report = reader.read(dec)
    except McapFormatError as exc:
        raise InputError(f"{path}: {exc}") from None
    log = Log(source=path, skipped=dec.skipped)
    log.meta.update(report.metadata.get("gins", {}))
    columns: dict[str, dict[str, np.ndarray]] = {}
    for cid, (stream, codec) in dec.codecs.items():
        if codec is None or cid not in buffers:
            continue
        if stream in columns:  # same stream on two topics: keep the first, say so
            log.problems.append(f"{path}: topic {reader.channels[cid].topic} maps to stream {stream!r} already read; "
                                "skipped")
            continue
        cols = buffers.pop(cid).result()
        lt = cols.pop("_log_time")
        if not np.array_equal(lt, cols[TIME]):
            cols["t_log"] = lt
        columns[stream] = cols
        log.stream_meta[stream] = dec.stream_meta(reader, cid)
    log.problems.extend(dec.problems(report, sum(len(c[TIME]) for c in columns.values())))
    return log, columns


def read_mcap(path: str | os.PathLike, topics: dict[str, str] | None = None, ignore_crc: bool = False,
              streams=None) -> Log:
    """Read an MCAP log into streams.

    Parameters
    ----------
    path : the MCAP file
    topics : {stream: topic} overrides of the default topics (docs/data-model.md#mcap)
    ignore_crc : read chunks whose CRC fails instead of dropping them
    streams : names of the streams to read (None: all)

    Topics of types gins does not know are skipped and listed in ``Log.skipped``.
    A damaged file is read as far as it can be (a file cut short up to its last
    intact message); ``Log.problems`` names the file and says what was lost.
    Each stream's DataFrame holds the decoded arrays as they are (one block per
    column, not copied into one block).
    """
    import pandas as pd

    log, columns = read_mcap_columns(path, topics, ignore_crc, streams)
    for stream, cols in columns.items():
        log.add(stream, pd.DataFrame(cols, copy=False))
    return log


def mcap_metadata(path: str | os.PathLike) -> dict[str, dict[str, str]] | None:
    """The metadata records of an MCAP file ({name: {key: value}}) found by its summary's index,
    by the official ``mcap`` reader (speed does not matter here); None when the file has no
    summary or it cannot be read (a damaged file: only a full read, ``read_mcap``, can tell)."""
    from mcap.reader import SeekingReader

    try:
        with open(path, "rb") as f:
            reader = SeekingReader(f, record_size_limit=MAX_CHUNK_BYTES)
            if reader.get_summary() is None:
                return None
            return {m.name: dict(m.metadata) for m in reader.iter_metadata()}
    except MemoryError:
        raise
    except Exception:
        return None


def stream_mcap(path: str | os.PathLike, on_rows, topics: dict[str, str] | None = None,
                ignore_crc: bool = False) -> Log:
    """Read an MCAP log a chunk at a time: ``on_rows(stream, df)`` gets each chunk's rows of each
    stream (``t`` and the decoded columns, in file order), as ``read_mcap`` would give them; the
    file is read a chunk at a time (``McapReader``), so memory does not grow with it.

    Returns a Log without rows: the metadata, each stream's metadata, ``skipped`` and
    ``problems`` of the read, ``counts`` (the rows of each stream) and ``late`` (the messages of a
    damaged file handed on after later ones, as their channel was declared only by the summary:
    0 unless the file is damaged)."""
    import pandas as pd

    def on_piece(stream, cols):
        cols.pop("_log_time")
        on_rows(stream, pd.DataFrame(cols))

    return stream_mcap_columns(path, on_piece, topics, ignore_crc)


def stream_mcap_columns(path: str | os.PathLike, on_piece, topics: dict[str, str] | None = None,
                        ignore_crc: bool = False, on_chunk=None, light: bool = False) -> Log:
    """``stream_mcap`` with numpy columns: ``on_piece(stream, cols)`` gets each chunk's rows of
    each stream as {column: array}, ``t``, the decoded columns and ``_log_time`` (the messages'
    log times [int64 ns]); ``on_chunk()`` is called once all of a chunk's pieces are handed on (and
    once at the end). ``light``: after each stream's first piece, only ``t`` and ``_log_time`` are
    decoded (a depth stream's all), for a pre-pass that needs the stamps only. Returns what
    ``stream_mcap`` returns."""
    path = os.fspath(path)
    reader = McapReader(path, ignore_crc=ignore_crc)
    held: dict[int, list[dict[str, np.ndarray]]] = defaultdict(list)
    owner: dict[str, int] = {}
    counts: dict[str, int] = {}
    dup: list[int] = []
    dec = _Decoder(path, topics or {}, lambda cid, stream, cols: held[cid].append(cols), light=light)

    def chunk_done():
        for cid, parts in held.items():
            stream = dec.codecs[cid][0]
            if owner.setdefault(stream, cid) != cid:   # same stream on two topics: the first keeps it
                if cid not in dup:
                    dup.append(cid)
                continue
            cols = _ordered(parts)
            counts[stream] = counts.get(stream, 0) + len(cols[TIME])
            on_piece(stream, cols)
        dec.whole.update(held)   # a channel's first chunk is decoded whole, even when light
        held.clear()
        if on_chunk is not None:
            on_chunk()

    try:
        report = reader.read(dec, chunk_done)
    except McapFormatError as exc:
        raise InputError(f"{path}: {exc}") from None
    chunk_done()
    log = Log(source=path, skipped=dec.skipped)
    log.meta.update(report.metadata.get("gins", {}))
    for stream, cid in owner.items():
        log.stream_meta[stream] = dec.stream_meta(reader, cid)
    for cid in dup:
        log.problems.append(f"{path}: topic {reader.channels[cid].topic} maps to stream {dec.codecs[cid][0]!r} "
                            "already read; skipped")
    log.problems.extend(dec.problems(report, sum(counts.values())))
    log.counts = counts
    log.late = report.late   # messages handed on after later ones (their channel declared late)
    return log


# ---------------------------------------------------------------- writing
class StreamEncoder:
    """One stream as MCAP messages: its codec, its schema and channel, the CDR records of its rows
    (all at once, or a piece at a time for a long log); errors name the source and the stream.

    Parameters
    ----------
    stream : its name
    df : the stream, or a piece of it with all its columns (their types choose the codec)
    meta : the stream's metadata (topic, frame_id, units, ...)
    src : the log's source, for errors
    hydrostatic : whether a depth stream's depth is the nominal hydrostatic one over the whole
        stream (None: judged from ``df``)
    """

    def __init__(self, stream: str, df: pd.DataFrame, meta: dict[str, str] | None = None, src: str = "log",
                 hydrostatic: bool | None = None):
        self.stream, self.meta, self.src = stream, dict(meta or {}), src
        self.columns = list(df.columns)
        with self._named():
            self.codec = codec_for_stream(stream, df, hydrostatic)
        frame_id = self.meta.get("frame_id") or ("map" if stream in ("gps", "truth", "nav", "nav_fix", "nav_odom")
                                                 else "base_link")
        self.strings = {"header.frame_id": frame_id, "child_frame_id": "base_link"}

    @contextlib.contextmanager
    def _named(self):
        try:
            yield
        except InputError as exc:
            raise InputError(f"{self.src}: stream {self.stream!r}: {exc}") from None
        except (ValueError, TypeError, OverflowError) as exc:
            raise InputError(f"{self.src}: stream {self.stream!r} cannot be written to MCAP ({exc})") from None

    def encode(self, df: pd.DataFrame) -> tuple[np.ndarray, np.ndarray]:
        """(records with ``MESSAGE_HEADER`` room, log times [int64 ns]) of rows of the stream."""
        with self._named():
            t = df[TIME].to_numpy(dtype=np.int64)
            values = _stamp_fields(t)
            values.update(self.codec.encode(df))
            rec = cdr.encode(self.codec.fields, values, len(df), self.strings, prefix=MESSAGE_HEADER)
            lt = df["t_log"].to_numpy(dtype=np.int64) if "t_log" in df.columns else t
            if len(lt) and lt.min() < 0:
                raise InputError("log times before 1970 do not fit MCAP")
        return rec, lt

    def open(self, w: McapWriter, topics: dict[str, str]) -> int:
        """Write the stream's schema and channel; its channel id."""
        sid = w.add_schema(self.codec.msg_type, "ros2msg", self.codec.schema().encode())
        chan_meta = {"gins.stream": self.stream,
                     "gins.units": json.dumps(stream_units(self.stream, self.columns, self.meta))}
        chan_meta.update({f"gins.{k}": str(v) for k, v in self.meta.items()
                          if k not in ("topic", "type", "frame_id", "units")})
        return w.add_channel(topics.get(self.stream, self.meta.get("topic") or default_topic(self.stream)), sid,
                             "cdr", chan_meta)


def mcap_writer(f, compression: str = "zstd", level: int = 1, chunk_bytes: int = 1 << 20) -> McapWriter:
    """The writer of a gins MCAP log (ROS 2 profile, this version of gins as its library)."""
    return McapWriter(f, profile="ros2", library=f"gins {__version__}", compression=compression, level=level,
                      chunk_bytes=chunk_bytes)


def write_mcap(log: Log, f, topics: dict[str, str] | None = None, compression: str = "zstd",
               level: int = 1, chunk_bytes: int = 1 << 20) -> None:
    """Write a log's streams as ROS 2 CDR messages to an open binary file ``f``.

    ``level`` (zstd) trades writing time for size, ``chunk_bytes`` is the
    uncompressed chunk size (see ``McapWriter``). Messages are in log-time order,
    with message indexes, statistics and the summary.
    """
    topics = topics or {}
    w = mcap_writer(f, compression, level, chunk_bytes)
    src = log.source or "log"
    for stream, df in log.streams.items():
        enc = StreamEncoder(stream, df, log.stream_meta.get(stream, {}), src)
        rec, lt = enc.encode(df)
        w.add_messages(enc.open(w, topics), rec, lt)
    if log.meta:
        w.add_metadata("gins", {k: str(v) for k, v in log.meta.items()})
    w.finish()
