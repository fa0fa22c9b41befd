"""The log as the filter reads it, in bounded memory.

The valid IMU samples and the magnetometer are column tables read a block at a time (in memory
for a log already in memory, raw scratch files for a log streamed from a file: see
``gins.io.spill``); the small aiding streams (GPS, speed, depth: about 1 Hz) are held whole, with
only the columns the filter reads; every other stream is known by its name and row count.
``LogConstants`` is what the filter must know of the whole log before it starts (the median
sample intervals, the first and last valid IMU stamps): one pass over the tables, and a second
for the exact medians.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass, replace
from typing import TYPE_CHECKING

import numpy as np

from gins.errors import InputError
from gins.io.frame import Frame
from gins.io.parquet import stream_readers
from gins.io.spill import MemoryTable, Scratch, SpillTable
from gins.io.streams import Log
from gins.nav.aiding import field_body
from gins.nav.measurements.ahrs_heading import thin_rows
from gins.nav.median import StreamMedian
from gins.units import NS

if TYPE_CHECKING:
    import pandas as pd

IMU_COLUMNS = ["gyro_x", "gyro_y", "gyro_z", "accel_x", "accel_y", "accel_z"]
IMU_SPEC = {"t": np.int64, "gyro": (np.float64, (3,)), "accel": (np.float64, (3,))}
MAG_COLUMNS = ["mag_x", "mag_y", "mag_z"]
#: the small streams held whole, with the columns the filter reads (None: all)
SMALL_STREAMS: dict[str, list[str] | None] = {"gps": ["lat", "lon", "alt", "fix", "h_std", "v_std"],
                                              "speed": ["speed"], "depth": ["depth"]}
#: the AHRS heading, held at one row a second (what its measurement reads: ``ahrs_heading.thin_rows``)
AHRS = "ahrs"
BLOCK = 1 << 18   # rows per block of a scan

log = logging.getLogger(__name__)


class ImuCleaner:
    """Which IMU samples the filter uses, a block at a time: finite, physically possible values
    (|rate| < 50 rad/s, |specific force| < 500 m/s^2), and a stamp after every earlier one (a
    backward clock jump drops the samples until time catches up)."""

    def __init__(self) -> None:
        self.latest: int | None = None
        self.dropped = 0

    def keep(self, t: np.ndarray, x: np.ndarray) -> np.ndarray:
        """The mask of the samples kept, for stamps t (k,) [ns] and values x (k, 6)."""
        if not len(t):
            return np.zeros(0, dtype=bool)
        ok = np.isfinite(x).all(axis=1) & (np.abs(x[:, :3]) < 50).all(axis=1) & (np.abs(x[:, 3:]) < 500).all(axis=1)
        run = np.maximum.accumulate(t)
        if self.latest is not None:
            run = np.maximum(run, self.latest)
        before = np.concatenate([[self.latest if self.latest is not None else t[0]], run[:-1]])
        order_ok = t > before
        if self.latest is None:
            order_ok[0] = True
        self.latest = int(run[-1])
        keep = ok & order_ok
        self.dropped += int((~keep).sum())
        return keep


class LogView(Log):
    """The log as the filter's setup sees it: the small streams whole; the IMU and the
    magnetometer (read through ``FilterInput``) and any other stream by name and row count."""

    def __init__(self, small: dict[str, pd.DataFrame | Frame], counts: dict[str, int], meta: dict, stream_meta: dict,
                 source: str | None, t0: int | None):
        super().__init__(meta=dict(meta), stream_meta={k: dict(v) for k, v in stream_meta.items()}, source=source)
        for name, df in small.items():
            self.add(name, df)
        self.counts = dict(counts)
        self._t0 = t0

    def __contains__(self, name: str) -> bool:
        return name in self.streams or name in self.counts

    def require(self, names, purpose: str) -> None:
        missing = [n for n in names if self.counts.get(n, 0) == 0]
        if missing:
            have = ", ".join(sorted(self.counts)) or "none"
            raise InputError(f"{self.source + ': ' if self.source else ''}{purpose} needs stream(s) "
                             f"{', '.join(missing)}, not in the log (streams present: {have})")

    def t0(self) -> int:
        if self._t0 is None:
            raise InputError(f"{self.source or 'log'}: no samples")
        return self._t0


@dataclass
class FilterInput:
    """What the filter reads: the valid IMU samples (``imu``: t [ns], gyro, accel), the
    magnetometer rows (``mag``: t and the mag_* columns, or None), the rest in ``view``.

    ``windowed``: the magnetometer and the small streams are in time order, so that the log can
    be prepared a window at a time (else, and for a log with fewer than two valid IMU samples,
    the aiding is prepared over the whole log at once, as it always gives the same numbers)."""

    view: LogView
    imu: MemoryTable | SpillTable | MountedImu
    imu_dropped: int
    mag: MemoryTable | SpillTable | None
    windowed: bool
    log: Log | None = None   # the log itself when it was read whole (``from_log``)

    def close(self) -> None:
        self.imu.close()
        if self.mag is not None:
            self.mag.close()

    def mag_frame(self, i0: int, i1: int) -> Frame:
        """Magnetometer rows i0..i1-1 as the stream's columns."""
        return Frame(self.mag.read(i0, i1))


class MountedImu:
    """The IMU table read in the body frame: rates and specific forces turned by the mount
    ``C_s^b`` (``v^b = C_s^b v^s``) as they are read; stamps as they are. The one place where the
    profile's ``[imu] mount`` is applied (``with_imu_mount``)."""

    def __init__(self, table: MemoryTable | SpillTable, mount: np.ndarray):
        self.table = table
        self.mount = np.array(mount, dtype=np.float64)
        self.spec = table.spec

    @property
    def n(self) -> int:
        return self.table.n

    def read(self, i0: int, i1: int, columns=None) -> dict[str, np.ndarray]:
        d = self.table.read(i0, i1, columns)
        for c in ("gyro", "accel"):
            if c in d:
                d[c] = np.ascontiguousarray(d[c] @ self.mount.T)
        return d

    def search(self, column: str, value, side: str = "left") -> int:
        return self.table.search(column, value, side)

    def close(self) -> None:
        self.table.close()


def with_imu_mount(inp: FilterInput, mount: np.ndarray) -> FilterInput:
    """``inp`` with its IMU read in the body frame through ``mount`` (3x3 ``C_s^b``); ``inp``
    itself unchanged (the same input may serve several filters). The identity leaves it as it is."""
    mount = np.asarray(mount, dtype=np.float64)
    if np.array_equal(mount, np.eye(3)):
        return inp
    if isinstance(inp.imu, MountedImu):
        raise ValueError("the IMU mount is already applied")
    return replace(inp, imu=MountedImu(inp.imu, mount))


def _sorted(t: np.ndarray) -> bool:
    return bool(len(t) < 2 or (np.diff(t) >= 0).all())


def imu_values(source: str, df: pd.DataFrame | Frame) -> tuple[np.ndarray, np.ndarray]:
    """(t [ns], values (k, 6): gyro then accel) of an imu block; an error naming what is missing."""
    miss = [c for c in IMU_COLUMNS if c not in df.columns]
    if miss:
        raise InputError(f"{source}: imu stream lacks {', '.join(miss)}")
    return df["t"].to_numpy(), df[IMU_COLUMNS].to_numpy(dtype=float)


def mag_columns(source: str | None, columns) -> None:
    """An error naming the magnetometer columns a mag stream lacks."""
    miss = [c for c in MAG_COLUMNS if c not in columns]
    if miss:
        raise InputError(f"{source}: mag stream lacks {', '.join(miss)}")


def from_log(lg: Log) -> FilterInput:
    """The filter's input from a log in memory (the tables are in memory too)."""
    counts = {name: len(df) for name, df in lg.streams.items()}
    imu = MemoryTable(IMU_SPEC)
    dropped = 0
    if "imu" in lg.streams and len(lg["imu"]):
        t, x = imu_values(lg.source, lg["imu"])
        cl = ImuCleaner()
        keep = cl.keep(t, x)
        imu.append({"t": t[keep], "gyro": x[keep, :3], "accel": x[keep, 3:]})
        dropped = cl.dropped
    mag = None
    windowed = True
    if "mag" in lg.streams:
        mg = lg["mag"]
        if len(mg):
            mag_columns(lg.source, mg.columns)
        cols = ["t", *MAG_COLUMNS]
        mag = MemoryTable({c: (np.int64 if c == "t" else np.float64) for c in cols},
                          {c: (mg[c].to_numpy(dtype=np.int64 if c == "t" else np.float64) if len(mg) else
                               np.zeros(0)) for c in cols})
        windowed &= _sorted(mg["t"].to_numpy())
    small = {}
    for name, cols in SMALL_STREAMS.items():
        if name in lg.streams:
            df = lg[name]
            small[name] = df if cols is None else df[["t"] + [c for c in cols if c in df.columns]]
            windowed &= _sorted(df["t"].to_numpy())
    if AHRS in lg.streams:
        small[AHRS] = thin_rows(lg[AHRS].sort_values("t", kind="stable"))[0]
    t0 = min((int(df["t"].min()) for df in lg.streams.values() if len(df)), default=None)
    view = LogView(small, counts, lg.meta, lg.stream_meta, lg.source, t0)
    return FilterInput(view, imu, dropped, mag, windowed, log=lg)


def from_parquet(folder, scratch: Scratch) -> FilterInput:
    """The filter's input from a Parquet folder (or file), read a batch of rows at a time: the IMU
    and the magnetometer go into ``scratch``'s tables, the small streams are read whole (their
    columns the filter reads), any other stream only for its first stamp."""
    readers, meta, problems = stream_readers(folder)
    for p in problems:
        log.warning(p)
    source = str(folder)
    counts = {name: r.rows for name, r in readers.items()}
    firsts: list[int] = []
    imu = scratch.table("imu", IMU_SPEC, index=("t",))
    dropped, mag, windowed = 0, None, True
    small: dict[str, Frame] = {}
    for name, r in readers.items():   # numpy columns (``column_batches``): no DataFrame on this path
        if name == "imu" and r.rows:
            cl = ImuCleaner()
            for df in r.column_batches(IMU_COLUMNS):
                t, x = imu_values(source, df)
                keep = cl.keep(t, x)
                imu.append({"t": t[keep], "gyro": x[keep, :3], "accel": x[keep, 3:]})
                firsts.append(int(t.min()))
            dropped = cl.dropped
        elif name == "mag":
            if r.rows:
                mag_columns(source, r.columns)
            mag = scratch.table("mag", {"t": np.int64, **{c: np.float64 for c in MAG_COLUMNS}}, index=("t",))
            prev = None
            for df in r.column_batches(MAG_COLUMNS):
                t = df["t"].to_numpy()
                windowed &= _sorted(t) and (prev is None or t[0] >= prev)   # else the whole log is one window
                prev = t[-1]
                firsts.append(int(t.min()))
                mag.append({c: df[c].to_numpy(dtype=np.int64 if c == "t" else np.float64) for c in mag.spec})
        elif name in SMALL_STREAMS:
            cols = SMALL_STREAMS[name]
            df = Frame.concat(list(r.column_batches(cols)))
            small[name] = df
            windowed &= _sorted(df["t"].to_numpy())
            if len(df):
                firsts.append(int(df["t"].min()))
        elif name == AHRS:
            parts, last = [], None
            for df in r.column_batches([c for c in ("heading",) if c in r.columns]):
                firsts.append(int(df["t"].min()))
                windowed &= _sorted(df["t"].to_numpy())
                kept, last = thin_rows(df, last)
                parts.append(kept)
            small[name] = Frame.concat(parts)
        else:
            for df in r.column_batches([]):
                firsts.append(int(df["t"].min()))
    view = LogView(small, counts, meta, {name: r.meta for name, r in readers.items()}, source,
                   min(firsts) if firsts else None)
    return FilterInput(view, imu, dropped, mag, windowed)


def from_mcap(path, scratch: Scratch, topics: dict[str, str] | None = None) -> FilterInput | None:
    """The filter's input from an MCAP file, read a chunk at a time (``gins.io.mcap_log.stream_mcap_columns``:
    numpy columns, each chunk's rows of a stream as a ``Frame``, no pandas): the IMU and the
    magnetometer go into ``scratch``'s tables, the small streams are kept whole (their columns the
    filter reads), any other stream only for its first stamp.

    None for a damaged file whose messages did not come in file order (a chunk that declared
    their channel was lost, the summary declared it): read it whole instead (``from_log``)."""
    source = str(path)
    imu = scratch.table("imu", IMU_SPEC, index=("t",))
    mag = scratch.table("mag", {"t": np.int64, **{c: np.float64 for c in MAG_COLUMNS}}, index=("t",))
    cl = ImuCleaner()
    small: dict[str, list[Frame]] = {}
    firsts: list[int] = []
    state = {"windowed": True, "mag_last": None, "ahrs_last": None}

    def on_piece(stream: str, cols: dict[str, np.ndarray]) -> None:
        cols.pop("_log_time")
        df = Frame(cols)
        t = df["t"].to_numpy()
        firsts.append(int(t.min()))
        if stream == "imu":
            tt, x = imu_values(source, df)
            keep = cl.keep(tt, x)
            imu.append({"t": tt[keep], "gyro": x[keep, :3], "accel": x[keep, 3:]})
        elif stream == "mag":
            mag_columns(source, df.columns)
            last = state["mag_last"]
            state["windowed"] &= _sorted(t) and (last is None or t[0] >= last)
            state["mag_last"] = t[-1]
            mag.append({c: df[c].to_numpy(dtype=np.int64 if c == "t" else np.float64) for c in mag.spec})
        elif stream in SMALL_STREAMS:
            cols = SMALL_STREAMS[stream]
            keep_cols = list(df.columns) if cols is None else ["t"] + [c for c in cols if c in df.columns]
            small.setdefault(stream, []).append(Frame({c: df[c].to_numpy() for c in keep_cols}))
        elif stream == AHRS:
            state["windowed"] &= _sorted(t)
            kept, state["ahrs_last"] = thin_rows(df, state["ahrs_last"])
            small.setdefault(stream, []).append(Frame({c: kept[c].to_numpy() for c in kept.columns}))

    import gins.io
    from gins.io.mcap_log import stream_mcap_columns

    lg = stream_mcap_columns(path, on_piece, topics, ignore_crc=gins.io.IGNORE_CRC)   # as read_log: --ignore-crc
    if lg.late:
        imu.close()
        mag.close()
        return None
    for p in lg.problems:
        log.warning(p)
    for topic, sk in lg.skipped.items():
        log.info("%s: topic %s skipped: %s", path, topic, sk["reason"])
    frames = {name: Frame.concat(parts) for name, parts in small.items()}
    windowed = state["windowed"] and all(_sorted(df["t"].to_numpy()) for df in frames.values())
    view = LogView(frames, lg.counts, lg.meta, lg.stream_meta, source, min(firsts) if firsts else None)
    return FilterInput(view, imu, cl.dropped, mag if "mag" in lg.counts else None, windowed)


@dataclass(frozen=True)
class LogConstants:
    """What the filter needs of the whole log before it starts.

    IMU (valid samples): count, first and last stamps [ns]; ``imu_interval_ns`` the median
    interval [ns] (``aiding.interval_ns``); ``imu_dt_median_s`` the median of the intervals in
    seconds (the gap warnings'); ``imu_rate_hz`` one over the median interval of the stamps in
    seconds from the first. Magnetometer: rows; ``mag_window_ns`` the median interval of all its
    stamps; ``mag_ok`` the rows with a finite calibrated field, ``mag_ok_interval_ns`` their
    median interval (1 s for fewer than two) and ``mag_first_ok`` the first of them (or -1).
    """

    n_imu: int
    t_first: int
    t_last: int
    imu_interval_ns: float
    imu_dt_median_s: float
    imu_rate_hz: float
    mag_rows: int
    mag_window_ns: float
    mag_ok: int
    mag_ok_interval_ns: float
    mag_first_ok: int

    @property
    def tilt_window_ns(self) -> float:
        """The tilt measurements' window: the magnetometer's interval, else 1 s (``AidingData``)."""
        return self.mag_ok_interval_ns if self.mag_ok > 1 else float(NS)


def _blocks(table, column: str | None = None, block: int = BLOCK):
    for i0 in range(0, table.n, block):
        yield table.read(i0, i0 + block, [column] if column else None)


class _Diffs:
    """Consecutive differences of a stream seen in blocks, into medians (two passes)."""

    def __init__(self, *transforms):
        self.transforms = transforms
        self.medians = [StreamMedian() for _ in transforms]
        self.count = 0

    def feed(self, t: np.ndarray, prev, refine: bool):
        if not len(t):
            return prev
        if prev is not None:
            t = np.concatenate([[prev], t])
        if len(t) > 1:
            d = np.diff(t)
            for f, m in zip(self.transforms, self.medians, strict=True):
                (m.refine if refine else m.add)(f(d))
        return t[-1]


def scan(inp: FilterInput, prof: dict) -> LogConstants:
    """The constants of ``inp``'s whole log (two passes over the IMU stamps and the magnetometer)."""
    n = inp.imu.n
    if n == 0:
        return LogConstants(0, 0, 0, float(NS), np.nan, np.nan, 0, float(NS), 0, float(NS), -1)
    t_first = int(inp.imu.read(0, 1, ["t"])["t"][0])
    t_last = int(inp.imu.read(n - 1, n, ["t"])["t"][0])
    imu = _Diffs(lambda d: d, lambda d: d / NS)
    sec = _Diffs(lambda d: d)
    mag_all = _Diffs(lambda d: d)
    mag_ok = _Diffs(lambda d: d)
    ok_rows, first_ok = 0, -1
    for refine in (False, True):
        if refine and all(m.complete for d in (imu, sec, mag_all, mag_ok) for m in d.medians):
            break   # every median known from the first pass (a log of up to median.HELD samples)
        prev = prev_s = None
        for b in _blocks(inp.imu, "t"):
            prev = imu.feed(b["t"], prev, refine)
            prev_s = sec.feed((b["t"] - t_first) / NS, prev_s, refine)
        if inp.mag is None:
            continue
        prev_a = prev_o = None
        i0 = 0
        for b in _blocks(inp.mag):
            t = b["t"]
            prev_a = mag_all.feed(t, prev_a, refine)
            ok = np.isfinite(field_body(Frame(b), inp.view.stream_meta.get("mag"), prof)).all(axis=1)
            prev_o = mag_ok.feed(t[ok], prev_o, refine)
            if not refine:
                if first_ok < 0 and ok.any():
                    first_ok = i0 + int(np.argmax(ok))
                ok_rows += int(ok.sum())
            i0 += len(t)
    m_rows = inp.mag.n if inp.mag is not None else 0

    def interval(d: _Diffs, rows: int) -> float:   # aiding.interval_ns
        return d.medians[0].value if rows > 1 else float(NS)

    return LogConstants(n, t_first, t_last, interval(imu, n), imu.medians[1].value if n > 1 else np.nan,
                        1.0 / sec.medians[0].value if n > 1 else np.nan, m_rows, interval(mag_all, m_rows), ok_rows,
                        interval(mag_ok, ok_rows), first_ok)


def imu_gaps(inp: FilterInput, c: LogConstants, most: int = 5) -> list[tuple[float, float]]:
    """The first ``most`` IMU intervals longer than 5 times the median: (length [s], start [s from
    the first sample])."""
    out: list[tuple[float, float]] = []
    prev = None
    for b in _blocks(inp.imu, "t"):
        t = b["t"] if prev is None else np.concatenate([[prev], b["t"]])
        d = np.diff(t) / NS
        for i in np.flatnonzero(d > 5 * c.imu_dt_median_s)[: most - len(out)]:
            out.append((float(d[i]), (int(t[i]) - c.t_first) / NS))
        if len(out) >= most:
            break
        prev = t[-1]
    return out
