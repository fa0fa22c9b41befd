"""The filter over a log a window at a time, with the numbers of one pass over the whole log.

A window is a run of IMU intervals; its aiding measurements are those stamped inside it (the first
window takes everything before, the last everything after), prepared by the measurement models
from the window's rows of the aiding streams and the IMU samples around them, with the whole
log's constants (median intervals, heading noise; ``WindowAiding``). The IMU window means of the
tilt and heading measurements are differences of the running sums over the whole log, as
``aiding.window_mean`` computes them: the window's arrays start one sample early, with the running
sum up to the window in place of that sample, so that the sums are the same to the bit.

The engine then runs each window in chunks of at most ``max_epochs`` aiding epochs (the smoother's
records of a chunk are held in memory until written), carrying its state from chunk to chunk.
"""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from gins import kernels
from gins.io.frame import Frame
from gins.io.streams import Log
from gins.nav import engine
from gins.nav.aiding import AidingData, speed_fit_half_ns
from gins.nav.inputs import FilterInput, LogConstants
from gins.nav.measurements import REGISTRY, Measurements
from gins.nav.measurements.base import Z_WIDTH
from gins.nav.measurements.gps import CODE as GPS_CODE
from gins.units import NS

if TYPE_CHECKING:
    import pandas as pd

WINDOW = 1 << 14        # IMU intervals per window
MAX_EPOCHS = 1024       # aiding epochs per engine chunk
FIELD_BLOCK = 4096      # magnetometer rows calibrated together (see WindowAiding.field_body)


class WindowAiding(AidingData):
    """``AidingData`` of a window of a log (its rows of the aiding streams, the IMU samples around
    them), with the whole log's constants ``c`` and heading noise."""

    def __init__(self, lg: Log, prof: dict, opts, t_imu, gyro, accel, declination: float, lat, lon,
                 accel_white, fixes, c: LogConstants, heading_std: float, tilt_stamps: np.ndarray | None,
                 mag_rows: tuple | None = None):
        super().__init__(lg, prof, opts, t_imu, gyro, accel, declination, lat, lon, accel_white, fixes)
        self.imu_interval_ns = c.imu_interval_ns
        self._c = c
        self._heading_std = heading_std
        self._tilt_stamps = tilt_stamps
        # (table, i0, i1, blocks): where the window's magnetometer rows are, and the blocks of them
        # calibrated so far ({first row: field}; ``Windows._field_blocks``)
        self._mag_rows = mag_rows

    def field_body(self, mg) -> np.ndarray:
        """The window's rows calibrated in the blocks of ``FIELD_BLOCK`` rows of the whole log they
        fall in: a matrix product's last bit can depend on how many rows it is given (the BLAS
        kernel), so each row is always computed in the same product, whatever the window."""
        if self._mag_rows is None:
            return super().field_body(mg)
        table, i0, i1, blocks = self._mag_rows
        a0, a1 = (i0 // FIELD_BLOCK) * FIELD_BLOCK, min(-(-i1 // FIELD_BLOCK) * FIELD_BLOCK, table.n)
        parts = []
        for a in range(a0, a1, FIELD_BLOCK):   # a block's rows: a .. min(a + FIELD_BLOCK, table.n) - 1
            if a not in blocks:
                blocks[a] = super().field_body(Frame(table.read(a, min(a + FIELD_BLOCK, a1))))
            parts.append(blocks[a])
        h = np.concatenate(parts)[i0 - a0:i1 - a0] if parts else np.zeros((0, 3))
        if len(h) != len(mg):
            raise AssertionError("magnetometer rows out of step")
        return h

    @property
    def heading_std(self) -> float:
        return self._heading_std

    def mag_heading(self):
        # cached on the instance: ``AidingData``'s method cache would keep every window alive
        if not hasattr(self, "_mh"):
            self._mh = AidingData.mag_heading.__wrapped__(self)
        return self._mh

    def mag_window_ns(self, t: np.ndarray) -> float:
        return self._c.mag_window_ns

    def tilt_epochs(self) -> np.ndarray:
        if self._tilt_stamps is not None:
            return self._tilt_stamps
        mh = self.mag_heading()
        return mh.t if mh is not None else np.zeros(0, dtype=np.int64)

    @property
    def tilt_window_ns(self) -> float:
        return self._c.tilt_window_ns


class _RunningSum:
    """The running sums of the valid IMU samples (gyro, accel) up to a sample index, advanced in
    order (as ``np.cumsum`` over the whole log adds them)."""

    def __init__(self, imu):
        self.imu = imu
        self.i = 0
        self.g = np.zeros(3)
        self.a = np.zeros(3)

    def at(self, i: int) -> tuple[np.ndarray, np.ndarray]:
        if i < self.i:
            self.i, self.g, self.a = 0, np.zeros(3), np.zeros(3)
        while self.i < i:
            j = min(i, self.i + (1 << 16))
            b = self.imu.read(self.i, j, ["gyro", "accel"])
            self.g = np.cumsum(np.concatenate([self.g[None], b["gyro"]]), axis=0)[-1]
            self.a = np.cumsum(np.concatenate([self.a[None], b["accel"]]), axis=0)[-1]
            self.i = j
        return self.g.copy(), self.a.copy()


@dataclass
class Setting:
    """What a run has decided before the engine starts, as the windows need it."""

    prof: dict
    opts: object
    decl: float
    lat0: float
    lon0: float
    accel_white: np.ndarray
    fixes_aid: pd.DataFrame | Frame | None
    heading_std: float


class Windows:
    """The aiding of any window of ``inp``'s log, for the run's setting ``s``."""

    def __init__(self, inp: FilterInput, c: LogConstants, s: Setting):
        self.inp, self.c, self.s = inp, c, s
        self.view = inp.view
        self.sums = _RunningSum(inp.imu)
        self.models = [m for m in REGISTRY if m.name in s.opts.use]
        self._gps = None
        if any(m.code == GPS_CODE for m in self.models):   # a fix's R depends on its whole burst
            self._gps = next(m for m in self.models if m.code == GPS_CODE).prepare(self._aiding(Log(), None, None))
        self.fallback_tilt = c.mag_ok <= 1   # no magnetometer stamps: tilt once a second
        self._field_blocks: dict[int, np.ndarray] = {}   # WindowAiding.field_body's calibrated blocks

    # ------------------------------------------------------------------ one window
    def _rows(self, name: str, lo, hi, before: bool = False, margin_ns: float = 0.0) -> pd.DataFrame | Frame | None:
        """A small stream's rows stamped in (lo - margin, hi + margin] (and the one before, for a
        nearest-earlier lookup)."""
        if name not in self.view.streams:
            return None
        df = self.view[name]
        t = df["t"].to_numpy()
        i0 = 0 if lo is None else int(np.searchsorted(t, lo - margin_ns, side="right"))
        i1 = len(t) if hi is None else int(np.searchsorted(t, hi + margin_ns, side="right"))
        if before:
            i0 = max(i0 - 1, 0)
        return df.iloc[i0:i1]

    def _tilt_stamps(self, lo, hi) -> np.ndarray | None:
        """The 1 Hz tilt stamps in (lo, hi] of a log without magnetometer stamps (``AidingData.tilt_epochs``)."""
        if not self.fallback_tilt:
            return None
        t0 = self.c.t_first
        last = int((self.c.t_last - t0) / NS)
        i0 = 0 if lo is None else max(0, (lo - t0) // NS + 1)
        i1 = last + 1 if hi is None else min(last + 1, (hi - t0) // NS + 1)
        return t0 + np.arange(i0, max(i1, i0), dtype=np.int64) * NS

    def _aiding(self, lg: Log, imu, tilt, mag_rows=None) -> WindowAiding:
        s = self.s
        t_imu, gyro, accel = imu if imu is not None else (np.zeros(1, np.int64), np.zeros((1, 3)), np.zeros((1, 3)))
        return WindowAiding(lg, s.prof, s.opts, t_imu, gyro, accel, s.decl, s.lat0, s.lon0, s.accel_white,
                            s.fixes_aid, self.c, s.heading_std, tilt, mag_rows)

    def _imu_around(self, stamps: np.ndarray, width: float):
        """The IMU samples that window means of ``width`` [ns] at ``stamps`` read, the first replaced
        by the running sum before the second (see the module docstring)."""
        imu, n = self.inp.imu, self.inp.imu.n
        L = imu.search("t", stamps.min() - width / 2, "left")
        H = imu.search("t", stamps.max() + width / 2, "right")
        i0, i1 = max(L - 1, 0), min(H, n - 1) + 1
        b = imu.read(i0, i1)
        if i0 < L:
            g, a = self.sums.at(L)
            b["gyro"][0], b["accel"][0] = g, a
        return b["t"], b["gyro"], b["accel"]

    def aiding(self, lo, hi, mag_rows: tuple[int, int] | None = None) -> WindowAiding:
        """The aiding of the stamps in (lo, hi] [ns] (None: unbounded), or of the magnetometer
        rows ``mag_rows`` (i0, i1)."""
        lg = Log(stream_meta={k: dict(v) for k, v in self.view.stream_meta.items()})
        stamps = []
        width = 0.0
        mag = self.inp.mag
        where = None
        if mag is not None and mag.n:
            if mag_rows is None:
                i0 = 0 if lo is None else mag.search("t", lo, "right")
                i1 = mag.n if hi is None else mag.search("t", hi, "right")
            else:
                i0, i1 = mag_rows
            mg = self.inp.mag_frame(i0, i1)
            where = (mag, i0, i1, self._field_blocks)
            # the windows go forward: a block before this window's first is not asked for again
            # (the initial heading's rows, asked for before the first window, are the first blocks)
            for a in [a for a in self._field_blocks if a + FIELD_BLOCK <= i0]:
                del self._field_blocks[a]
            lg.add("mag", mg)
            if len(mg):   # heading at every row; tilt at the rows with a field, unless once a second
                stamps.append(mg["t"].to_numpy())
                width = max(self.c.mag_window_ns, 0.0 if self.fallback_tilt else self.c.tilt_window_ns)
        tilt = self._tilt_stamps(lo, hi) if mag_rows is None else None
        if tilt is not None and len(tilt):
            stamps.append(tilt)
            width = max(width, self.c.tilt_window_ns)
        if mag_rows is None:
            # the speed rows the tilt's speed fits reach (``AidingData.speed_fit``) on both sides: the
            # models' measurements are those in (lo, hi] (``measurements``)
            fit = speed_fit_half_ns(self.c.tilt_window_ns)
            for name, before, margin in (("speed", True, fit), ("depth", False, 0.0), ("ahrs", False, 0.0)):
                df = self._rows(name, lo, hi, before, margin)
                if df is not None:
                    lg.add(name, df)
        imu = self._imu_around(np.concatenate(stamps), width) if stamps and self.inp.imu.n else None
        return self._aiding(lg, imu, tilt, where)

    def measurements(self, lo, hi) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Every model's measurements stamped in (lo, hi] [ns], in time order (stable: at one time,
        in the registry's order): (t [ns], kind, z, R)."""
        aid = self.aiding(lo, hi)
        blocks = []
        for model in self.models:
            ms = self._gps if model.code == GPS_CODE else model.prepare(aid)
            if ms is None or not len(ms.t):
                continue
            sel = np.ones(len(ms.t), dtype=bool)
            if lo is not None:
                sel &= ms.t > lo
            if hi is not None:
                sel &= ms.t <= hi
            if sel.any():
                blocks.append((model.code, Measurements(ms.t[sel], ms.z[sel], ms.R[sel])))
        if not blocks:
            return np.zeros(0, np.int64), np.zeros(0, np.int64), np.zeros((0, Z_WIDTH)), np.zeros((0, 3, 3))
        t_all = np.concatenate([ms.t for _, ms in blocks])
        order = np.argsort(t_all, kind="stable")
        kind = np.concatenate([np.full(len(ms.t), code, dtype=np.int64) for code, ms in blocks])[order]
        z = np.ascontiguousarray(np.concatenate([ms.z for _, ms in blocks])[order])
        R = np.ascontiguousarray(np.concatenate([ms.R for _, ms in blocks])[order])
        return t_all[order], kind, z, R


@dataclass
class Chunk:
    """One engine chunk's results: output rows ``r0 .. r1 - 1`` (stamps ``t_ns``) and the
    measurements met (every measurement of the log comes in exactly one chunk, in time order,
    with ``row`` the output row it belongs to: the first at or after it)."""

    r0: int
    r1: int
    t_ns: np.ndarray
    out: np.ndarray
    cov: np.ndarray
    dx_out: np.ndarray
    covs: np.ndarray
    hist: tuple
    m_t_ns: np.ndarray
    m_t: np.ndarray
    m_kind: np.ndarray
    m_row: np.ndarray
    m_nis: np.ndarray
    m_acc: np.ndarray
    m_innov: np.ndarray
    m_z: np.ndarray | None = None   # the measurements' values and prepared covariances (``gins.nav.update_terms``)
    m_R: np.ndarray | None = None


def _chunks_of(k_ep: np.ndarray, a: int, b: int, max_epochs: int) -> list[tuple[int, int]]:
    """Cut the intervals a..b-1 into runs holding at most ``max_epochs`` epochs (at intervals
    ``k_ep``, sorted): [(a2, b2)] with intervals a2..b2-1."""
    cuts = [int(k) for k in k_ep[max_epochs::max_epochs]]
    edges = [a, *[c for c in cuts if a < c < b], b]
    return [(x, y) for x, y in zip(edges[:-1], edges[1:], strict=True) if y > x]


def forward(inp: FilterInput, win: Windows, model: engine.EngineModel, state: engine.EngineState, record: bool,
            keep_cov: bool, window: int = WINDOW, max_epochs: int = MAX_EPOCHS) -> Iterator[Chunk]:
    """The filter over the whole log, a chunk at a time (``state`` carried from one to the next)."""
    imu, n = inp.imu, inp.imu.n
    t0 = win.c.t_first
    if not inp.windowed:   # aiding streams out of time order: the whole log is one window
        window = n
    mt = model.as_tuple()
    st = state.as_tuple()
    bounds = []
    a = 0
    while a < n - 1:
        bounds.append((a, min(a + window, n - 1)))
        a = bounds[-1][1]

    def prepare(a: int, b: int):
        tw = imu.read(a, b + 1, ["t"])["t"]
        lo = None if a == 0 else int(tw[0])
        hi = None if b == n - 1 else int(tw[-1])
        return tw, win.measurements(lo, hi)

    # the next window's measurements are prepared by a thread of its own while the engine (which lets
    # go of the GIL) runs this window's chunks: one window ahead, every window in order (``win``
    # carries running sums and calibrated blocks from one to the next), the same numbers
    from concurrent.futures import ThreadPoolExecutor

    with ThreadPoolExecutor(1, thread_name_prefix="gins-windows") as ahead:
        prepare = kernels.carried(prepare)   # the job's mode (gins.kernels) in the helper thread
        nxt = ahead.submit(prepare, *bounds[0]) if bounds else None
        for w, (a, b) in enumerate(bounds):
            tw, (m_ns, kind, z, R) = nxt.result()
            nxt = ahead.submit(prepare, *bounds[w + 1]) if w + 1 < len(bounds) else None
            yield from _window_chunks(imu, n, t0, a, b, tw, m_ns, kind, z, R, model, mt, st, record, keep_cov,
                                      max_epochs)


def _window_chunks(imu, n: int, t0: int, a: int, b: int, tw, m_ns, kind, z, R, model: engine.EngineModel, mt, st,
                   record: bool, keep_cov: bool, max_epochs: int) -> Iterator[Chunk]:
    """The engine over the window of IMU intervals a..b-1 with its measurements, a chunk at a time."""
    tf = (tw - t0) / NS
    t_m = (m_ns - t0) / NS
    before = np.flatnonzero(t_m <= tf[0]) if a == 0 else np.zeros(0, np.int64)
    after = np.flatnonzero(t_m > tf[-1]) if b == n - 1 else np.zeros(0, np.int64)
    p0, p1 = len(before), len(t_m) - len(after)   # the measurements the engine meets
    k_m = a + np.searchsorted(tf, t_m[p0:p1], side="left") - 1
    new_ep = np.ones(p1 - p0, dtype=bool)
    new_ep[1:] = t_m[p0 + 1:p1] != t_m[p0:p1 - 1]
    parts = _chunks_of(k_m[new_ep], a, b, max_epochs)
    for i, (a2, b2) in enumerate(parts):
        j0 = p0 + int(np.searchsorted(k_m, a2, side="left"))
        j1 = p0 + int(np.searchsorted(k_m, b2, side="left"))
        g0 = a2 - 1 if a2 > 0 else 0
        blk = imu.read(g0, b2 + 1)
        t = (blk["t"] - t0) / NS
        res = kernels.impl(engine.run_chunk)(t, blk["gyro"], blk["accel"], g0, a2 - g0, t_m[j0:j1], kind[j0:j1],
                                             z[j0:j1], R[j0:j1], mt, st, int(new_ep[j0 - p0:j1 - p0].sum()), record,
                                             keep_cov, engine.kernels(model.mode, kind[j0:j1]))
        out, cov, nis, acc, innov, covs, hist, dx_out = res
        r0 = 0 if a2 == 0 else a2 + 1
        # the measurements before the first sample (first chunk) and after the last (last chunk)
        m0 = 0 if (a == 0 and i == 0) else j0
        m1 = len(t_m) if (b == n - 1 and i == len(parts) - 1) else j1
        k = m1 - m0
        m_nis, m_acc, m_innov = np.full(k, np.nan), np.full(k, -1, np.int8), np.full((k, 3), np.nan)
        m_row = np.empty(k, np.int64)
        m_row[:j0 - m0] = 0
        m_row[j1 - m0:] = n - 1
        m_row[j0 - m0:j1 - m0] = k_m[j0 - p0:j1 - p0] + 1
        m_nis[j0 - m0:j1 - m0], m_acc[j0 - m0:j1 - m0], m_innov[j0 - m0:j1 - m0] = nis, acc, innov
        yield Chunk(r0, b2 + 1, blk["t"][r0 - g0:], out, cov, dx_out, covs, hist, m_ns[m0:m1], t_m[m0:m1],
                    kind[m0:m1], m_row, m_nis, m_acc, m_innov, z[m0:m1], R[m0:m1])
