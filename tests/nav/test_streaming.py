"""The filter over a log in bounded memory gives the numbers of one pass over the whole log.

``filters.run`` cuts the log into windows (the aiding prepared per window), engine chunks (the
filter's state carried from one to the next), blocks of the smoother's backward pass and chunks of
smoothed rows; its tables can live on disk. Whatever the cuts, the solution must be that of one
window, one chunk and one block (measured: identical to the bit; asserted to 1e-12 as issue 14
asks), and the on-disk smoother that of the in-memory one.
"""

from __future__ import annotations

import gc
import weakref
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from gins import profile
from gins.align import align
from gins.io import Log, read_log, write_log
from gins.io.spill import MemoryTable, Scratch
from gins.nav import inputs, smoothing
from gins.nav.filters import Options, run, run_filter
from gins.nav.output import MemorySink
from gins.nav.smoother import rts_backward
from gins.nav.state import ins_layout

ROOT = Path(__file__).resolve().parents[2]
HUGE = 1 << 40


def _run(lg, prof, filt, opts, scratch=None, **cuts):
    sink = MemorySink()
    with Scratch(scratch) as sc:
        res = run(inputs.from_log(lg), prof, filt, opts, sink, sc, **cuts)
    if res.dives is not None:   # run's per-dive table is numpy columns (gins.io.frame.Frame)
        res.dives = res.dives.to_pandas()
    return res, sink.frames


def _same(a: pd.DataFrame, b: pd.DataFrame, tol: float = 1e-12) -> None:
    assert list(a.columns) == list(b.columns) and len(a) == len(b)
    for c in a.columns:
        x, y = a[c].to_numpy(), b[c].to_numpy()
        if x.dtype.kind in "iub":
            assert np.array_equal(x, y), c
        else:
            assert np.array_equal(np.isnan(x), np.isnan(y)), c
            ok = ~np.isnan(x)
            assert np.all(np.abs(x[ok] - y[ok]) <= tol * np.maximum(1.0, np.abs(x[ok]))), c


def _same_run(r1, f1, r2, f2) -> None:
    assert set(f1) == set(f2)
    for name in f1:
        _same(f1[name], f2[name])
    assert r1.counts == r2.counts and r1.warnings == r2.warnings and r1.meta == r2.meta


@pytest.fixture(scope="module")
def trolley():
    return align(read_log(ROOT / "sample_logs" / "trolley-rect.mcap"), estimate=True).log


@pytest.fixture(scope="module")
def glider():
    return align(read_log(ROOT / "sample_logs" / "glider-sawtooth.mcap"), estimate=True).log


@pytest.mark.parametrize("filt", ["ekf-rk4", "ekf", "kf-rk4"])
def test_tiny_chunks_equal_one_chunk(trolley, filt):
    """Windows of 7 IMU intervals, 2 epochs a chunk, backward blocks of 3 epochs, 5 smoothed rows a
    chunk, against everything at once (the trolley: IMU, mag, speed and GPS at 1 Hz)."""
    prof = profile.load(ROOT / "calibration" / "estimated.toml")
    opts = Options(smooth=True)
    one, f1 = _run(trolley, prof, filt, opts, window=HUGE, max_epochs=HUGE, rows=HUGE, block=HUGE)
    cut, f2 = _run(trolley, prof, filt, opts, window=7, max_epochs=2, rows=5, block=3)
    assert set(f1) == {"nav", "forward"}
    _same_run(one, f1, cut, f2)


def _windows(lg, prof, opts):
    from gins.nav import windows
    from gins.nav.filters import _run_aiding, _setup

    inp = inputs.from_log(lg)
    su = _setup(inp, prof, "ekf-rk4", opts)
    return inp, windows.Windows(inp, su.consts, windows.Setting(prof, opts, su.decl, su.lat0, su.lon0,
                                                                su.nz["a"][3], su.fixes_aid,
                                                                _run_aiding(inp, prof, opts, su).heading_std))


@pytest.mark.parametrize("name", ["trolley", "glider"])
def test_window_measurements_equal_whole_log(name, trolley, glider):
    """Every measurement (time, kind, z, R) prepared window by window is the one prepared over the
    whole log, to the bit: the IMU window means (running sums carried across windows), the
    magnetometer field (calibrated in the same blocks whatever the window), the 1 Hz speed lookup."""
    prof = profile.load(ROOT / "calibration" / "estimated.toml")
    lg = trolley if name == "trolley" else glider
    # the simulator's samples are quantized (sums of them are exact in any order): unquantize them
    imu = lg["imu"].copy()
    cols = [c for c in imu.columns if c.startswith(("gyro", "accel"))]
    imu[cols] = imu[cols].to_numpy() * (1 + 1e-9 * np.random.default_rng(1).standard_normal((len(imu), len(cols))))
    lg = Log(streams={**lg.streams, "imu": imu}, meta=lg.meta, stream_meta=lg.stream_meta, source=lg.source)
    inp, win = _windows(lg, prof, Options())
    whole = win.measurements(None, None)
    t = inp.imu.read(0, inp.imu.n)["t"]
    n = len(t)
    for w in (7, 1001):
        parts = []
        for a in range(0, n - 1, w):
            b = min(a + w, n - 1)
            parts.append(win.measurements(None if a == 0 else int(t[a]), None if b == n - 1 else int(t[b])))
        for i in range(4):
            assert np.array_equal(whole[i], np.concatenate([p[i] for p in parts])), (w, i)
    assert set(np.unique(whole[1])) >= {0, 1, 2}


@pytest.fixture(scope="module")
def glider_smoothed(glider):
    prof = profile.load(ROOT / "calibration" / "estimated.toml")
    return run_filter(glider, prof, "ekf-rk4", Options(smooth=True))


def test_glider_on_disk_in_pieces_equals_in_memory(glider, glider_smoothed, tmp_path):
    """The glider dive (current, dives, the smoother's group covariances): tables on disk and
    pieces that cut across dives and epochs, against run_filter (tables in memory, the default
    pieces: two windows, one backward block and chunk of rows per 1,024 epochs and 32,768 rows)."""
    prof = profile.load(ROOT / "calibration" / "estimated.toml")
    ref = glider_smoothed
    disk, frames = _run(glider, prof, "ekf-rk4", Options(smooth=True), tmp_path / "scratch", window=4111,
                        max_epochs=301, rows=3001, block=211)
    assert list((tmp_path / "scratch").iterdir()) == []   # scratch files removed
    _same(ref.nav, frames["nav"])
    _same(ref.forward, frames["forward"])
    _same(ref.dives, frames["dives"])
    assert ref.counts == disk.counts and ref.warnings == disk.warnings and ref.meta == disk.meta
    assert "current_e" in ref.nav.columns and np.isfinite(ref.dives["dac_e_std"]).all()


def test_glider_forward_dac_in_pieces(glider):
    """Without the smoother the dive's DAC is the forward current once the surfacing fix is in (the
    first row at or after t_end), its std widened by the consider terms; neither depends on the
    pieces the log is cut into."""
    prof = profile.load(ROOT / "calibration" / "estimated.toml")
    res, frames = _run(glider, prof, "ekf-rk4", Options(), window=5003, max_epochs=400)
    ref, _ = _run(glider, prof, "ekf-rk4", Options())
    nav = frames["nav"]
    assert len(res.dives)
    for _, d in res.dives.iterrows():
        row = nav[nav["t"] >= d["t_end"]].iloc[0]
        assert d["dac_e"] == row["current_e"] and d["dac_n"] == row["current_n"]
        assert d["dac_e_std"] >= row["current_e_std"] and d["dac_n_std"] >= row["current_n_std"]
    _same(res.dives, ref.dives, 0.0)


def _records(rng, N: int, n: int):
    A = rng.standard_normal((N, n, n))
    Pp = A @ A.transpose(0, 2, 1) + np.eye(n)
    B = rng.standard_normal((N, n, n))
    Pm = Pp + B @ B.transpose(0, 2, 1)
    Phi = np.eye(n) + 0.1 * rng.standard_normal((N, n, n))
    return dict(t=np.cumsum(rng.uniform(0.1, 1.0, N)), k=np.arange(N), Pm=Pm, Pp=Pp, Phi=Phi,
                x=rng.standard_normal((N, 16)), dxm=rng.standard_normal((N, n)), dxp=rng.standard_normal((N, n)),
                jump=rng.standard_normal((N, n)))


@pytest.mark.parametrize("block", [1, 3, 16, 1000])
def test_backward_blocks_on_disk_equal_rts_backward(tmp_path, block):
    """smoothing.backward over records in raw files, a block at a time, against rts_backward over
    arrays of all epochs (the toy is random, not a filter's: only the algebra's order matters)."""
    rng = np.random.default_rng(block)
    lay = ins_layout(15)
    N, n = 40, lay.n_err
    r = _records(rng, N, n)
    group = np.where((r["t"] > r["t"][5]) & (r["t"] < r["t"][20]), 0, -1)
    group[25:31] = 1
    cols = np.array([3, 4], dtype=np.int64)
    nom = np.array([4, 5], dtype=np.int64)
    with Scratch(tmp_path) as sc:
        rec = smoothing.Records(lay, sc, closed=True)
        for a in range(0, N, 7):   # the chunks as the forward pass gives them
            b = min(a + 7, N)
            rec.add(a, r["t"][a:b], r["x"][a:b], np.zeros((b - a, n + 15)), np.zeros((1, n)),
                    tuple(r[c][a:b] for c in smoothing.HIST))

        def group_of(t):
            return group[np.searchsorted(r["t"], t)]

        sm = smoothing.backward(rec, sc, group_of, cols, nom, 2, block)
        got = sm.table.read(0, N)
    Pp = r["Pp"].copy()
    s, gsum, gcount = rts_backward(r["Pm"], Pp, r["Phi"], r["dxm"], r["dxp"], r["jump"], group, cols)
    np.testing.assert_array_equal(got["s"], s)
    np.testing.assert_array_equal(got["cov"][:, :n], np.diagonal(Pp, axis1=1, axis2=2))
    np.testing.assert_array_equal(sm.group_count, gcount)
    np.testing.assert_array_equal(sm.group_cov, gsum / gcount[:, None, None] ** 2)
    cur = r["x"][:, nom] - s[:, cols]
    for g in (0, 1):
        np.testing.assert_array_equal(sm.group_mean[g], cur[group == g].mean(axis=0))


def test_parquet_input_read_in_batches_equals_log(glider, tmp_path):
    """An aligned Parquet folder streamed a batch at a time (tiny batches) gives the filter the
    same input as the log read whole, and the same solution."""
    write_log(glider, tmp_path / "al")
    a = inputs.from_log(read_log(tmp_path / "al"))
    import gins.io.parquet as pqio

    old = pqio.BATCH_ROWS
    pqio.BATCH_ROWS = 777
    try:
        with Scratch(tmp_path / "sc") as sc:
            b = inputs.from_parquet(tmp_path / "al", sc)
            for name in ("imu", "mag"):
                ta, tb = getattr(a, name), getattr(b, name)
                assert ta.n == tb.n
                for c in ta.spec:
                    np.testing.assert_array_equal(ta.read(0, ta.n)[c], tb.read(0, tb.n)[c])
            assert a.view.counts == b.view.counts and a.view.t0() == b.view.t0() and a.view.meta == b.view.meta
            assert a.imu_dropped == b.imu_dropped and a.windowed and b.windowed
            for name in ("gps", "speed", "depth"):   # read without pandas: numpy columns (gins.io.frame)
                pd.testing.assert_frame_equal(a.view[name], b.view[name].to_pandas())
            prof = profile.load(ROOT / "calibration" / "estimated.toml")
            fa, fb = MemorySink(), MemorySink()
            with Scratch() as s1, Scratch() as s2:
                run(a, prof, "ekf", Options(), fa, s1)
                run(b, prof, "ekf", Options(), fb, s2)
            _same(fa.frames["nav"], fb.frames["nav"], 0.0)
            b.close()
    finally:
        pqio.BATCH_ROWS = old


def test_cli_process_streams_parquet_in_row_groups(glider, glider_smoothed, tmp_path, run, monkeypatch):
    """gins process on an aligned Parquet folder: nav.parquet and forward.parquet written a row
    group per chunk hold run_filter's solution, with the same metadata as a whole write."""
    import pyarrow.parquet as pq

    import gins.io.parquet as pqio
    from gins.nav import windows

    monkeypatch.setattr(windows, "WINDOW", 5000)
    monkeypatch.setattr(pqio, "ROW_GROUP_ROWS", 7000)
    write_log(glider, tmp_path / "al")
    prof = ROOT / "calibration" / "estimated.toml"
    code, _, err = run("process", tmp_path / "al", "-p", prof, "-o", tmp_path / "nav", "--smooth")
    assert code == 0, err
    got = read_log(tmp_path / "nav")
    ref = glider_smoothed
    groups = pq.ParquetFile(tmp_path / "nav" / "forward.parquet").metadata
    assert 1 < groups.num_row_groups <= 6 and groups.num_rows == 36001   # row groups of 7,000 rows or more
    _same(ref.nav, got["nav"], 0.0)
    _same(ref.forward, got["forward"], 0.0)
    assert got.stream_meta["nav"]["frame_id"] == "map"
    assert sorted(p.name for p in (tmp_path / "nav").iterdir()) == ["dives.parquet", "forward.parquet",
                                                                    "nav.parquet"]
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".")]   # no scratch left beside it


def test_window_aiding_is_not_kept_alive(glider):
    """A window's aiding data (its IMU and magnetometer rows) is freed once the window is done:
    AidingData's method caches must not hold it."""
    _, win = _windows(glider, profile.load(ROOT / "calibration" / "estimated.toml"), Options())
    aid = win.aiding(None, None)
    assert len(aid.mag_heading().t) and len(aid.tilt_epochs())
    ref = weakref.ref(aid)
    del aid
    gc.collect()
    assert ref() is None


def test_dive_flight_holds_nothing_for_finished_dives():
    """DiveFlight's sums over each dive's rows come a fixed block at a time; the rows of a dive not
    yet summed are copies (a view would keep its whole chunk of the solution alive) and are summed
    once a chunk passes the dive's end: what is held does not grow with the number of dives (a day
    of dives held a chunk each), and the sums are those of one chunk (to 1e-12: a block's sum may
    take another loop when the rows are cut elsewhere; the same cuts give the same bits as the
    sums made at the end, checked against the code before)."""
    from gins.nav.consider import DiveFlight
    from gins.nav.dives import Dive

    rng = np.random.default_rng(3)
    n = 60_000
    t = np.arange(n, dtype=np.int64) * 10_000_000   # 100 Hz
    dvs = [Dive(i + 1, int(t[a]), int(t[b]) + 1, int(t[a]), int(t[b]), 100.0)
           for i, (a, b) in enumerate([(1_000, 15_321), (20_000, 31_007), (40_000, 51_999)])]
    cols = {"t": t, **{c: rng.standard_normal(n) for c in ("current_e", "current_n", "current_e_std",
                                                           "current_n_std", "v_e", "v_n", "v_u")}}
    whole = DiveFlight(dvs)
    whole.feed(cols)
    pieces = DiveFlight(dvs)
    for a in range(0, n, 7_777):
        pieces.feed({c: v[a:a + 7_777].copy() for c, v in cols.items()})
        done = [i for i, d in enumerate(dvs) if t[min(a + 7_777, n) - 1] > d.t_up]
        assert all(pieces._pending[i] == [] for i in done)
        assert all(p.base is None for held in pieces._pending for p in held)
    np.testing.assert_allclose(pieces.sum, whole.sum, rtol=1e-12, atol=0)
    np.testing.assert_array_equal(pieces.n, whole.n)


def test_parquet_writer_gives_freed_memory_back(tmp_path, monkeypatch):
    """The solution's writer hands the allocators' free pages back after each row group (glibc's
    malloc_trim, pyarrow's pool): without it the holes left by a long run's chunks made the peak
    resident set of a 24 h log 12-15 % above a 1 h one's (benchmarks/memory_bench.py)."""
    from gins.io import memory
    from gins.io import parquet as pqio

    calls = []
    monkeypatch.setattr(memory, "release_free_memory", lambda: calls.append(1))
    monkeypatch.setattr(pqio, "ROW_GROUP_ROWS", 1000)
    w = pqio.StreamWriter(tmp_path / "x.parquet")
    for a in range(0, 5500, 500):
        w.write({"t": np.arange(a, a + 500, dtype=np.int64), "x": np.arange(a, a + 500) * 0.5})
    w.close("x")
    assert len(calls) == 6   # five row groups of 1,000 rows, and the last 500
    assert pq_rows(tmp_path / "x.parquet") == 5500
    monkeypatch.undo()
    memory.release_free_memory()   # the real one: callable here, whatever the C library


@pytest.mark.parametrize("case", ["darwin", "win32", "no libc", "musl"])
def test_release_free_memory_elsewhere_does_nothing(monkeypatch, case):
    """Without glibc's malloc_trim (macOS, Windows, a C library that cannot be loaded, musl: no
    such symbol) the call does nothing and raises nothing."""
    import ctypes
    import sys

    from gins.io import memory

    class NoTrim:   # a C library without malloc_trim (musl)
        def __init__(self, *a, **k):
            pass

        def __getattr__(self, name):
            raise AttributeError(name)

    def no_libc(*a, **k):
        raise OSError("cannot load")

    if case in ("darwin", "win32"):
        monkeypatch.setattr(sys, "platform", case)
    else:
        monkeypatch.setattr(sys, "platform", "linux")
        monkeypatch.setattr(ctypes, "CDLL", no_libc if case == "no libc" else NoTrim)
    memory._malloc_trim.cache_clear()
    try:
        assert memory._malloc_trim() is None
        memory.release_free_memory()
    finally:
        memory._malloc_trim.cache_clear()


def pq_rows(path) -> int:
    import pyarrow.parquet as pq

    return pq.ParquetFile(path).metadata.num_rows


def test_memory_table_is_a_copy():
    t = MemoryTable({"x": np.float64}, {"x": np.arange(5.0)})
    a = t.read(0, 5)["x"]
    a[:] = -1
    assert t.read(0, 5)["x"].tolist() == [0.0, 1.0, 2.0, 3.0, 4.0]


def _pandas(table) -> pd.DataFrame:
    """A small stream of a FilterInput as a DataFrame (a streamed input holds numpy columns)."""
    return table.to_pandas() if hasattr(table, "to_pandas") else table


def _same_input(a, b, stream_meta: bool = True) -> None:
    """Two FilterInputs hold the same data, to the bit (and, with ``stream_meta``, the same
    streams' metadata and columns)."""
    for name in ("imu", "mag"):
        ta, tb = getattr(a, name), getattr(b, name)
        assert (ta is None) == (tb is None)
        if ta is None:
            continue
        assert ta.n == tb.n
        for c in ta.spec:
            np.testing.assert_array_equal(ta.read(0, ta.n)[c], tb.read(0, tb.n)[c])
    assert a.view.counts == b.view.counts and a.view.t0() == b.view.t0() and a.view.meta == b.view.meta
    assert not stream_meta or a.view.stream_meta == b.view.stream_meta
    assert a.imu_dropped == b.imu_dropped and a.windowed == b.windowed
    assert set(a.view.streams) == set(b.view.streams)
    for name in a.view.streams:
        x, y = (_pandas(t) for t in (a.view[name], b.view[name]))
        if not stream_meta:   # align's "epoch" tag of event streams has no field in an MCAP message
            assert set(y.columns) <= set(x.columns) and set(x.columns) - set(y.columns) <= {"epoch"}
            x = x[list(y.columns)]
        pd.testing.assert_frame_equal(x, y)


def _chunk_channels(path) -> list[set[int]]:
    """The channels of each chunk of an MCAP file, by the official reader."""
    from mcap.reader import make_reader

    with open(path, "rb") as f:
        summary = make_reader(f).get_summary()
    return [set(ci.message_index_offsets) for ci in summary.chunk_indexes]


@pytest.mark.parametrize("chunk_bytes", [1 << 20, 2048])
def test_mcap_input_streamed_equals_log(glider, tmp_path, chunk_bytes, monkeypatch):
    """An aligned MCAP file streamed a chunk at a time gives the filter the input of the log read
    whole, and the same solution to the bit; with chunks of 2 KiB every chunk holds IMU,
    magnetometer and 1 Hz messages interleaved, and the stream is handed on in hundreds of pieces."""
    from gins.io import mcap_log

    p = tmp_path / "al.mcap"
    with open(p, "wb") as f:
        mcap_log.write_mcap(glider, f, chunk_bytes=chunk_bytes)
    chans = _chunk_channels(p)
    if chunk_bytes == 2048:
        assert len(chans) > 500 and sum(len(c) >= 3 for c in chans) > len(chans) // 2
    pieces = []
    real = mcap_log.stream_mcap_columns
    monkeypatch.setattr(mcap_log, "stream_mcap_columns",
                        lambda path, on_piece, topics=None, **kw:
                        real(path, lambda s, cols: (pieces.append(s), on_piece(s, cols)), topics, **kw))
    a = inputs.from_log(read_log(p))
    with Scratch(tmp_path / "sc") as sc:
        b = inputs.from_mcap(p, sc)
        assert "align" in b.view.meta and pieces.count("imu") >= len(chans) // 2
        _same_input(a, b)
        prof = profile.load(ROOT / "calibration" / "estimated.toml")
        fa, fb = MemorySink(), MemorySink()
        with Scratch() as s1, Scratch() as s2:
            run(a, prof, "ekf", Options(), fa, s1)
            run(b, prof, "ekf", Options(), fb, s2)
        _same(fa.frames["nav"], fb.frames["nav"], 0.0)
        b.close()


@pytest.mark.parametrize("name", sorted(p.stem for p in (ROOT / "sample_logs").glob("*.mcap")))
def test_sample_logs_from_mcap_equal_from_parquet(name, tmp_path):
    """Every bundled sample log, aligned and written both ways (``gins align -o x.mcap`` and
    ``-o folder``): the MCAP file streamed gives the filter the input the Parquet folder does
    (the streams' metadata aside: an MCAP file names each topic's message type)."""
    lg = align(read_log(ROOT / "sample_logs" / f"{name}.mcap"), estimate=True).log
    write_log(lg, tmp_path / "al.mcap")
    write_log(lg, tmp_path / "al")
    with Scratch(tmp_path / "s1") as s1, Scratch(tmp_path / "s2") as s2:
        a = inputs.from_parquet(tmp_path / "al", s1)
        b = inputs.from_mcap(tmp_path / "al.mcap", s2)
        _same_input(a, b, stream_meta=False)
        a.close()
        b.close()


def test_cli_process_mcap_equals_parquet(glider, tmp_path, run, monkeypatch):
    """gins process on an aligned MCAP file (chunks of 4 KiB) streams it (never reading the log
    whole) and writes the very bytes of nav.parquet and forward.parquet that the same log as an
    aligned Parquet folder gives."""
    from gins.io import mcap_log

    with open(tmp_path / "al.mcap", "wb") as f:
        mcap_log.write_mcap(glider, f, chunk_bytes=4096)
    write_log(glider, tmp_path / "al")
    prof = ROOT / "calibration" / "estimated.toml"
    code, _, err = run("process", tmp_path / "al", "-p", prof, "-o", tmp_path / "nav_p", "--smooth")
    assert code == 0, err

    def whole(*a, **k):
        raise AssertionError("an aligned MCAP file was read whole")

    monkeypatch.setattr(inputs, "from_log", whole)
    code, _, err = run("process", tmp_path / "al.mcap", "-p", prof, "-o", tmp_path / "nav_m", "--smooth")
    assert code == 0, err
    for f in ("nav.parquet", "forward.parquet", "dives.parquet"):
        assert (tmp_path / "nav_m" / f).read_bytes() == (tmp_path / "nav_p" / f).read_bytes(), f


def test_mcap_metadata_by_the_index(glider, tmp_path):
    """An MCAP file's metadata from its summary's index (gins process streams only an aligned
    file; a log not aligned yet is read once, in memory); None for a file without a summary."""
    from gins.io.mcap_log import mcap_metadata

    write_log(glider, tmp_path / "al.mcap")
    meta = mcap_metadata(tmp_path / "al.mcap")
    assert meta["gins"]["align"] == read_log(tmp_path / "al.mcap").meta["align"]
    assert "align" not in mcap_metadata(ROOT / "sample_logs" / "trolley-rect.mcap").get("gins", {})
    data = (tmp_path / "al.mcap").read_bytes()
    (tmp_path / "cut.mcap").write_bytes(data[: len(data) // 2])
    assert mcap_metadata(tmp_path / "cut.mcap") is None


@pytest.mark.parametrize("aligned", ["al", "al.mcap"])
def test_cli_process_on_parquet_imports_no_pandas(glider, tmp_path, aligned):
    """gins process --smooth on an aligned Parquet folder or MCAP file (a glider log: dives, the
    current, the smoother) reads, filters and writes without pandas (some 0.3 s of its start-up, and
    on MCAP some 40 MB of its peak memory): numpy columns (gins.io.frame), IGRF without ppigrf's
    pandas (gins.igrf)."""
    import os
    import subprocess
    import sys

    write_log(glider, tmp_path / aligned)
    prof = ROOT / "calibration" / "estimated.toml"
    code = ("import sys; from gins.cli.main import cli\n"
            "try:\n    cli.main(sys.argv[1:], standalone_mode=False)\nexcept SystemExit:\n    pass\n"
            "print('pandas loaded' if 'pandas' in sys.modules else 'no pandas')")
    r = subprocess.run([sys.executable, "-c", code, "-q", "process", str(tmp_path / aligned), "-p", str(prof), "-o",
                        str(tmp_path / "nav"), "--smooth"], capture_output=True, text=True,
                       env={**os.environ, "PYTHONPATH": str(ROOT)})
    assert r.returncode == 0, r.stderr
    assert r.stdout.strip().splitlines()[-1] == "no pandas"
    assert sorted(p.name for p in (tmp_path / "nav").iterdir()) == ["dives.parquet", "forward.parquet", "nav.parquet"]
