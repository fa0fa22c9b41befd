"""Hostile Parquet folders (wrong schema, dtypes, missing t, NaN and disordered stamps, bad
metadata, damaged bytes): read, or refused in one line naming the file; never a crash."""

from __future__ import annotations

import json

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from gins.errors import InputError
from gins.io import read_log, write_log
from tests.conftest import T0, make_log

_SETTINGS = settings(max_examples=120, deadline=None, database=None,
                     suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow])


def _column(kind: str, n: int, draw) -> pa.Array:
    ints = draw(st.lists(st.integers(-(2**63), 2**63 - 1), min_size=n, max_size=n))
    floats = draw(st.lists(st.floats(allow_nan=True, allow_infinity=True), min_size=n, max_size=n))
    if kind == "int64":
        return pa.array(ints, pa.int64())
    if kind == "stamps":  # plausible times, in any order, with repeats
        return pa.array([T0 + (i % 1000) * 10**7 for i in ints], pa.int64())
    if kind == "int64-null":
        return pa.array([None if i % 3 == 0 else i for i in ints], pa.int64())
    if kind == "uint64":
        return pa.array([abs(i) for i in ints], pa.uint64())
    if kind == "int8":
        return pa.array([i % 100 for i in ints], pa.int8())
    if kind == "float64":
        return pa.array(floats, pa.float64())
    if kind == "bool":
        return pa.array([i % 2 == 0 for i in ints], pa.bool_())
    if kind == "string":
        return pa.array([str(i) for i in ints], pa.string())
    if kind == "dict":
        return pa.array([str(i % 3) for i in ints]).dictionary_encode()
    if kind == "list":
        return pa.array([[i] for i in ints], pa.list_(pa.int64()))
    if kind == "ts-ns":
        return pa.array([T0 + (i % 10**9) for i in ints], pa.timestamp("ns"))
    if kind == "ts-tz":
        return pa.array([T0 + (i % 10**9) for i in ints], pa.timestamp("ns", tz="Europe/Paris"))
    if kind == "ts-ms":
        return pa.array([(T0 // 10**6) + (i % 10**6) for i in ints], pa.timestamp("ms"))
    if kind == "null":
        return pa.nulls(n)
    raise AssertionError(kind)


_KINDS = ["int64", "stamps", "int64-null", "uint64", "int8", "float64", "bool", "string", "dict", "list",
          "ts-ns", "ts-tz", "ts-ms", "null"]
_NAMES = ["gyro_x", "accel_z", "mag_x", "lat", "speed", "depth", "pressure", "fix", "v", "t_log", "x y", "qw"]
_META = st.sampled_from([None, b"garbage\xff", b"[1, 2]", b'{"stream": "../../up"}', b'{"meta": {"a": 1, "b": [2]}}',
                         b'{"stream": 5, "meta": "x", "log": []}', b'{"units": {"gyro_x": 3}}'])


@st.composite
def tables(draw):
    n = draw(st.integers(0, 6))
    cols = {}
    if draw(st.integers(0, 9)) > 0:
        cols["t"] = _column(draw(st.sampled_from(["stamps", "stamps", *_KINDS])), n, draw)
    for name in draw(st.lists(st.sampled_from(_NAMES), max_size=4, unique=True)):
        cols[name] = _column(draw(st.sampled_from(_KINDS)), n, draw)
    table = pa.table(cols) if cols else pa.table({"v": pa.array([], pa.int64())})
    meta = draw(_META)
    if meta is not None:
        table = table.replace_schema_metadata({b"gins": meta})
    return draw(st.sampled_from(["imu", "mag", "gps", "depth", "truth", "weird-name", "ahrs"])), table


def _cli_contract(run, args, root) -> None:
    code, _, err = run(*args)
    lines = err.strip().splitlines()
    assert code in (0, 2), err
    assert "internal error" not in err and "Traceback" not in err, err
    if code == 2:  # one error line, last; warnings (what was read and lost) may come before it
        assert lines[-1].startswith(f"gins: error: {root}"), err
        assert all(ln.startswith("gins: warning: ") for ln in lines[:-1]), err


@_SETTINGS
@given(files=st.lists(tables(), min_size=1, max_size=3))
def test_fuzzed_tables(tmp_path_factory, run, files):
    root = tmp_path_factory.mktemp("pq")
    src = root / "in"
    src.mkdir()
    for i, (stream, table) in enumerate(files):
        pq.write_table(table, src / (f"{stream}.parquet" if i == 0 else f"{stream}{i}.parquet"))
    try:
        lg = read_log(src, warn=False)
    except InputError as exc:
        assert str(exc).startswith(str(src))
    else:
        for p in lg.problems:
            assert p.startswith(str(src)), p
        for df in lg.streams.values():
            assert df["t"].dtype == np.int64
    for args in (["info", src], ["convert", src, root / "o.mcap"], ["convert", src, root / "o_pq"]):
        _cli_contract(run, args, root)
    assert not [p for p in root.rglob("*") if p.name.startswith(".")]  # no temporaries left


@_SETTINGS
@given(cut=st.floats(0, 1), flips=st.lists(st.tuples(st.floats(0, 1), st.integers(0, 7)), max_size=6))
def test_damaged_parquet_bytes(tmp_path_factory, run, cut, flips):
    root = tmp_path_factory.mktemp("pqb")
    good = root / "good"
    write_log(make_log(30), good)
    data = bytearray((good / "imu.parquet").read_bytes())
    for pos, bit in flips:
        data[int(pos * (len(data) - 1))] ^= 1 << bit
    bad = root / "bad"
    bad.mkdir()
    (bad / "imu.parquet").write_bytes(bytes(data[: max(1, int(cut * len(data)))]) if cut < 1 else bytes(data))
    _cli_contract(run, ["info", bad], root)
    _cli_contract(run, ["convert", bad, root / "o.mcap"], root)


def test_disordered_and_nan_stamps_read_as_they_are(tmp_path, run):
    """Stamps out of order or repeated are data (``info`` counts them); a NaN stamp cannot be
    int64 nanoseconds and is refused naming the column."""
    src = tmp_path / "a"
    src.mkdir()
    t = np.array([T0 + 3, T0 + 1, T0 + 1, T0 + 2], np.int64)
    pq.write_table(pa.table({"t": t, "speed": [0.1, np.nan, np.inf, 0.3]}), src / "speed.parquet")
    lg = read_log(src)
    assert np.array_equal(lg["speed"]["t"].to_numpy(), t)
    code, out, _ = run("info", src, "--json")
    d = json.loads(out)["streams"]["speed"]
    assert code == 0 and d["duplicates"] == 1 and d["non_monotonic"] >= 1
    bad = tmp_path / "b"
    bad.mkdir()
    pq.write_table(pa.table({"t": [1.0, np.nan], "speed": [1.0, 2.0]}), bad / "speed.parquet")
    code, _, err = run("info", bad)
    assert code == 2 and "'t' must be int64 nanoseconds" in err and str(bad / "speed.parquet") in err


def test_wrong_dtype_in_a_known_stream_refused_on_mcap_write(tmp_path, run):
    src = tmp_path / "a"
    src.mkdir()
    pq.write_table(pa.table({"t": np.array([T0, T0 + 1], np.int64), "gyro_x": ["a", "b"]}), src / "imu.parquet")
    code, _, err = run("convert", src, tmp_path / "o.mcap")
    assert code == 2 and err.startswith(f"gins: error: {src}: stream 'imu'"), err
    assert not (tmp_path / "o.mcap").exists()
