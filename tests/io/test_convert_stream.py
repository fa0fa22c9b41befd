"""``gins convert`` a piece at a time (gins.io.convert): the same output as the whole-log path
(``convert_whole``: read_log then write_log), read and written in bounded pieces."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pyarrow as pa
import pyarrow.parquet as pq
import pytest

import gins.io.convert as conv
from gins.io import read_log, write_log
from gins.io.mcap_log import write_mcap
from gins.io.parquet import StreamWriter
from tests.conftest import T0, make_log

CHUNK = 16384   # bytes: an MCAP chunk of some 50 Imu messages
ROWS = 100     # rows of a Parquet batch


def _awkward_log(n: int = 1200) -> tuple:
    """A log with what the merge and the codecs must get right: streams of several rates, stamps
    that go back (the merge's running maximum), a t_log column, ties across streams, a depth not
    from the hydrostatic law (a table message), a speed with more columns, an empty stream."""
    lg = make_log(n, seed=3)
    imu = lg.streams["imu"]
    t = imu["t"].to_numpy().copy()
    t[700:705] = t[700:705][::-1]          # five stamps out of order
    imu["t"] = t
    mag = lg.streams["mag"]
    mag["t_log"] = mag["t"].to_numpy() + 3_000_000   # received 3 ms after its stamp
    d = lg.streams["depth"]
    d["depth"] = (d["pressure"].to_numpy() - 101325) / 1.0e4 + 0.5   # not hydrostatic
    sp = lg.streams["speed"]
    sp["glide_deg"] = np.linspace(-20, 20, len(sp))
    lg.add("baro", pd.DataFrame({"t": np.zeros(0, np.int64), "alt": np.zeros(0), "pressure": np.zeros(0)}))
    lg.add("ticks", pd.DataFrame({"t": imu["t"].to_numpy()[::7], "n": np.arange(len(imu["t"][::7]), dtype=np.int32)}))
    lg.meta["note"] = "streamed"
    lg.stream_meta["mag"]["units"] = '{"mag_x": "counts"}'
    return lg


@pytest.fixture
def logs(tmp_path):
    """The awkward log as a Parquet folder and as an MCAP file of small chunks."""
    lg = _awkward_log()
    folder = tmp_path / "in_pq"
    write_log(lg, folder)
    mc = tmp_path / "in.mcap"
    with open(mc, "wb") as fh:
        write_mcap(lg, fh, chunk_bytes=CHUNK)
    # both are converted a piece at a time (not whole, as a log that cannot be is)
    assert conv._ParquetSource(folder).streamable
    assert conv._McapSource(mc, {}).streamable
    return {"parquet": folder, "mcap": mc}


def _same_log(a, b) -> None:
    la, lb = read_log(a, warn=False), read_log(b, warn=False)
    assert list(la.streams) == list(lb.streams)
    assert la.meta == lb.meta
    assert la.stream_meta == lb.stream_meta
    for s, da in la.streams.items():
        db = lb.streams[s]
        assert list(da.columns) == list(db.columns), s
        for c in da.columns:
            x, y = da[c].to_numpy(), db[c].to_numpy()
            assert x.dtype == y.dtype and x.shape == y.shape, (s, c)
            assert x.tobytes() == y.tobytes(), (s, c)   # bit for bit, NaNs too


@pytest.mark.parametrize("src", ["parquet", "mcap"])
@pytest.mark.parametrize("to", ["mcap", "parquet"])
def test_streamed_equals_whole(tmp_path, logs, src, to):
    """Each direction (and the same-format re-writes), multi-chunk: the streamed output is the
    whole-log path's, an MCAP file byte for byte."""
    ext = ".mcap" if to == "mcap" else ""
    whole, streamed = tmp_path / f"whole{ext}", tmp_path / f"streamed{ext}"
    _, n_whole = conv.convert_whole(logs[src], whole, to, chunk_bytes=CHUNK)
    _, n_streamed = conv.convert_log(logs[src], streamed, to, rows=ROWS, chunk_bytes=CHUNK)
    assert n_streamed == n_whole
    assert n_whole["imu"] == 1200 and n_whole["mag"] == 1200
    if to == "mcap":
        assert streamed.read_bytes() == whole.read_bytes()
    _same_log(streamed, whole)


def test_selected_streams_and_missing(tmp_path, logs):
    out = tmp_path / "two.mcap"
    _, counts = conv.convert_log(logs["parquet"], out, streams=["mag", "gps"], rows=ROWS, chunk_bytes=CHUNK)
    assert list(counts) == ["gps", "mag"]   # the folder's order
    conv.convert_whole(logs["parquet"], tmp_path / "w.mcap", streams=["mag", "gps"], chunk_bytes=CHUNK)
    assert out.read_bytes() == (tmp_path / "w.mcap").read_bytes()
    with pytest.raises(conv.InputError, match="--stream needs stream.s. nope, not in the log"):
        conv.convert_log(logs["mcap"], tmp_path / "x", streams=["nope"])
    assert not (tmp_path / "x").exists()


class _Spy:
    """The largest piece encoded or written and the most messages the merge held at once."""

    def __init__(self, monkeypatch):
        self.pieces: list[int] = []   # rows encoded as MCAP at once
        self.writes: list[int] = []   # rows given to a Parquet writer at once
        self.merges: list[conv._Merge] = []
        encode = conv_mcap_log().StreamEncoder.encode
        write = StreamWriter.write
        init = conv._Merge.__init__
        spy = self

        def enc(self_, df):
            spy.pieces.append(len(df))
            return encode(self_, df)

        def wr(self_, df):
            spy.writes.append(len(df["t"]))
            return write(self_, df)

        def mi(self_, *a, **k):
            init(self_, *a, **k)
            spy.merges.append(self_)

        monkeypatch.setattr(conv_mcap_log().StreamEncoder, "encode", enc)
        monkeypatch.setattr(StreamWriter, "write", wr)
        monkeypatch.setattr(conv._Merge, "__init__", mi)


def conv_mcap_log():
    import gins.io.mcap_log

    return gins.io.mcap_log


@pytest.mark.parametrize("src", ["parquet", "mcap"])
@pytest.mark.parametrize("to", ["mcap", "parquet"])
def test_read_and_written_in_pieces(tmp_path, logs, monkeypatch, src, to):
    """No piece of more than a batch (Parquet) or a chunk's messages (MCAP) is ever encoded or
    written, and the merge never holds more than a few pieces: memory does not grow with the log
    (1200 rows of the IMU here, 8 000 rows in all)."""
    spy = _Spy(monkeypatch)
    monkeypatch.setattr(conv, "JOIN_ROWS", 50)
    conv.convert_log(logs[src], tmp_path / ("o.mcap" if to == "mcap" else "o"), to, rows=ROWS, chunk_bytes=CHUNK)
    assert spy.pieces if to == "mcap" else spy.writes, "nothing was written"
    # a chunk of 16 kB holds at most 16384 / 31 messages (a record header each)
    cap = ROWS if src == "parquet" else CHUNK // 31
    assert max(spy.pieces, default=0) <= cap
    # pieces are joined until they make JOIN_ROWS rows
    assert max(spy.writes, default=0) <= 50 - 1 + cap
    if to == "mcap":
        (merge,) = spy.merges
        # a batch of each of the 8 streams with rows at most; measured: 800 (Parquet), 79 (MCAP chunks of 16 kB)
        assert 0 < merge.held_max <= (8 * ROWS if src == "parquet" else 160)


def test_fallback_when_batches_would_read_otherwise(tmp_path, caplog):
    """An integer column with a missing value reads as floats only in the batches that hold one:
    such a file is converted whole, as before (said at information level)."""
    folder = tmp_path / "pq"
    folder.mkdir()
    t = T0 + np.arange(100, dtype=np.int64) * 10**7
    table = pa.table({"t": t, "n": pa.array([None if i == 70 else i for i in range(100)], pa.int64())})
    pq.write_table(table, folder / "ticks.parquet")
    with caplog.at_level("INFO", logger="gins.io.convert"):
        conv.convert_log(folder, tmp_path / "o.mcap", rows=ROWS)
    assert "converted whole" in caplog.text
    conv.convert_whole(folder, tmp_path / "w.mcap")
    assert (tmp_path / "o.mcap").read_bytes() == (tmp_path / "w.mcap").read_bytes()


@pytest.mark.parametrize("to", ["mcap", "parquet"])
def test_read_error_named_as_the_input(tmp_path, logs, monkeypatch, to):
    """An I/O error reading the MCAP input in the second pass (inside the output's block) names the
    input and says "cannot read"; one of the output says "cannot write"; neither leaves an output."""
    import errno

    from gins.errors import InputError
    from gins.io import mcap_log

    real = mcap_log.stream_mcap_columns
    calls = []

    def failing_read(*args, **kw):
        calls.append(1)
        if len(calls) == 2:                       # the second pass: the output is open
            raise OSError(errno.EIO, "Input/output error")
        return real(*args, **kw)

    monkeypatch.setattr(mcap_log, "stream_mcap_columns", failing_read)
    out = tmp_path / ("out.mcap" if to == "mcap" else "out")
    with pytest.raises(InputError, match=r"in\.mcap: cannot read \(Input/output error\)"):
        conv.convert_log(logs["mcap"], out, to, rows=ROWS, chunk_bytes=CHUNK)
    assert not out.exists()

    monkeypatch.setattr(mcap_log, "stream_mcap_columns", real)
    monkeypatch.setattr(conv._Merge if to == "mcap" else StreamWriter, "emit" if to == "mcap" else "write",
                        lambda *a, **k: (_ for _ in ()).throw(OSError(errno.ENOSPC, "No space left on device")))
    with pytest.raises(InputError, match=r"out(\.mcap)?: cannot write \(No space left on device\)"):
        conv.convert_log(logs["mcap"], out, to, rows=ROWS, chunk_bytes=CHUNK)
    assert not out.exists()
