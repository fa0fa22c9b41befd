"""gins.io.frame.Frame answers the DataFrame operations the filter uses with the DataFrame's values
(and ``to_numpy``'s layout), and gins.io.parquet reads numeric columns into it as ``to_pandas`` does."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pyarrow as pa
import pyarrow.parquet as pq
import pytest

from gins.io.frame import Frame
from gins.io.parquet import StreamReader, to_arrow, to_numpy


def _pair():
    rng = np.random.default_rng(3)
    cols = {"t": np.arange(10, dtype=np.int64) * 7, "a": rng.normal(size=10), "b": rng.normal(size=10),
            "k": np.arange(10, dtype=np.int8)}
    return Frame(cols), pd.DataFrame(cols)


def test_frame_answers_as_a_dataframe():
    f, d = _pair()
    assert f.columns == list(d.columns) and len(f) == len(d) and ("a" in f) == ("a" in d.columns)
    mask = d["a"].to_numpy() > 0
    for got, ref in ((f[mask], d[mask]), (f.iloc[2:7], d.iloc[2:7]), (f.iloc[np.array([1, 4, 9])], d.iloc[[1, 4, 9]]),
                     (f[["t", "b"]], d[["t", "b"]])):
        assert got.columns == list(ref.columns) and len(got) == len(ref)
        for c in ref.columns:
            np.testing.assert_array_equal(got[c].to_numpy(), ref[c].to_numpy())
    assert int(f["t"].iloc[-1]) == int(d["t"].iloc[-1]) and f.iloc[3]["b"] == d.iloc[3]["b"]
    for dtype in (None, float):
        a, b = f[["a", "b"]].to_numpy(dtype), d[["a", "b"]].to_numpy(dtype)
        np.testing.assert_array_equal(a, b)
        assert a.flags.f_contiguous == b.flags.f_contiguous and a.flags.c_contiguous == b.flags.c_contiguous
    pd.testing.assert_frame_equal(f.to_pandas(), d)
    with pytest.raises(TypeError):
        f[np.ones(3, dtype=bool)]


def test_numeric_columns_read_as_pandas_reads_them(tmp_path):
    n = 70_000   # two batches of the reader
    x = np.linspace(0, 1, n)
    table = pa.table({"t": np.arange(n, dtype=np.int64), "x": pa.array(x, mask=(np.arange(n) % 5 == 0)),
                      "f": np.arange(n, dtype=np.float32), "i": np.arange(n, dtype=np.int32) - 5,
                      "u": np.arange(n, dtype=np.uint16)})
    pq.write_table(table, tmp_path / "s.parquet", row_group_size=30_000)
    r = StreamReader(tmp_path / "s.parquet")
    got = Frame.concat(list(r.column_batches()))
    ref = pd.concat(list(r.batches()), ignore_index=True)
    assert got.columns == list(ref.columns)
    for c in ref.columns:
        a, b = got[c].to_numpy(), ref[c].to_numpy()
        assert a.dtype == b.dtype, c
        np.testing.assert_array_equal(a, b)
    sliced = table.column("x").slice(12_345, 1000)   # an offset into a chunk with a validity bitmap
    np.testing.assert_array_equal(to_numpy(sliced), sliced.to_numpy())
    for v in (x, np.arange(5, dtype=np.int8), np.array([1.0, np.nan]), x[::7]):
        a = to_arrow(v)
        assert a.null_count == 0              # a NaN stays a value, not a null
        if not np.isnan(v).any():             # Arrow's equals: NaN != NaN
            assert a.equals(pa.array(v))
        np.testing.assert_array_equal(to_arrow(v).to_numpy(), pa.array(v).to_numpy())
