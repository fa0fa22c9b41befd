"""The MCAP read into numpy columns: arrays sized from the statistics, grown past them, in file
order; only the streams asked for; the same rows as the DataFrame read and an independent decoder."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from gins.io import Log, mcap_log, read_columns, read_log, write_log
from gins.io.mcap_log import _Columns, read_mcap_columns

SAMPLES = Path(__file__).resolve().parents[2] / "sample_logs"


@settings(max_examples=60, deadline=None)
@given(sizes=st.lists(st.integers(0, 40), min_size=1, max_size=12), hint=st.integers(0, 200),
       seed=st.integers(0, 2**31))
def test_columns_equal_the_joined_pieces(sizes, hint, seed):
    """Pieces of any sizes and order numbers, any size hint: the concatenation, sorted by order."""
    rng = np.random.default_rng(seed)
    orders = rng.permutation(sum(sizes)) if rng.random() < 0.5 else np.arange(sum(sizes))
    pieces, k = [], 0
    for n in sizes:
        pieces.append({"t": rng.integers(0, 10**12, n), "v": rng.standard_normal(n),
                       "cov": rng.standard_normal((n, 9)), "_order": orders[k : k + n]})
        k += n
    buf = _Columns(hint)
    for p in pieces:
        buf.add(p)
    got = buf.result()
    idx = np.argsort(np.concatenate([p["_order"] for p in pieces]), kind="stable")
    for c in ("t", "v", "cov"):
        want = np.concatenate([p[c] for p in pieces])[idx]
        assert got[c].dtype == want.dtype and np.array_equal(got[c], want)
    assert "_order" not in got


def _log(n=5000) -> Log:
    rng = np.random.default_rng(4)
    t = 1_700_000_000 * 10**9 + np.arange(n, dtype=np.int64) * 10_000_000
    lg = Log(source="x")
    lg.add("imu", pd.DataFrame({"t": t, **{f"{s}_{a}": rng.standard_normal(n) for s in ("gyro", "accel")
                                           for a in "xyz"}}))
    lg.add("mag", pd.DataFrame({"t": t[::10], **{f"mag_{a}": rng.standard_normal(n // 10) for a in "xyz"}}))
    return lg


def test_columns_equal_the_dataframe_read_whatever_the_size_hint(tmp_path, monkeypatch):
    path = tmp_path / "a.mcap"
    write_log(_log(), path)
    full = read_log(path)
    monkeypatch.setattr(_Columns, "MAX_HINT", 1)   # the arrays must grow from one row
    lg, cols = read_mcap_columns(path)
    assert list(cols) == list(full.streams) == ["imu", "mag"]
    for name, df in full.streams.items():
        assert list(cols[name]) == list(df.columns)
        for c in df.columns:
            assert np.array_equal(cols[name][c], df[c].to_numpy())
    assert lg.stream_meta == full.stream_meta and lg.problems == full.problems == []


def test_only_the_streams_asked_for_are_decoded(tmp_path, monkeypatch):
    path = tmp_path / "a.mcap"
    write_log(_log(), path)
    decoded = []
    real = mcap_log.ImuRatesCodec.decode, mcap_log.MagCodec.decode
    monkeypatch.setattr(mcap_log.ImuRatesCodec, "decode", lambda self, v: decoded.append("imu") or real[0](self, v))
    monkeypatch.setattr(mcap_log.MagCodec, "decode", lambda self, v: decoded.append("mag") or real[1](self, v))
    lg, cols = read_columns(path, streams=["imu"])
    assert list(cols) == ["imu"] and set(decoded) == {"imu"}
    assert lg.skipped == {}   # a stream not asked for is not a skipped topic
    assert np.array_equal(cols["imu"]["gyro_x"], read_log(path)["imu"]["gyro_x"].to_numpy())


def test_columns_match_the_official_decoder():
    """A bundled log's IMU columns against mcap_ros2's per-message decoder (independent)."""
    pytest.importorskip("mcap_ros2")
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory

    path = SAMPLES / "trolley-rect.mcap"
    _, cols = read_mcap_columns(path, streams=["imu"])
    with open(path, "rb") as f:
        msgs = [m for _, ch, _, m in make_reader(f, decoder_factories=[DecoderFactory()]).iter_decoded_messages()
                if ch.topic == "/imu"]
    imu = cols["imu"]
    assert len(imu["t"]) == len(msgs) > 300
    assert np.array_equal(imu["t"], [m.header.stamp.sec * 10**9 + m.header.stamp.nanosec for m in msgs])
    assert np.array_equal(imu["gyro_z"], [m.angular_velocity.z for m in msgs])
    assert np.array_equal(imu["accel_x"], [m.linear_acceleration.x for m in msgs])
