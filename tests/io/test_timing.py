"""``gins.timing.stream_timing`` on stamps an int64 interval cannot hold (a damaged or fuzzed file):
the span and the order are exact, no overflow warning (it was one: tests/io/test_parquet_damage.py's
fuzzed tables)."""

from __future__ import annotations

import warnings

import numpy as np

from gins.timing import stream_timing


def test_stamps_far_apart_do_not_overflow():
    t = np.array([-(2**62), 0, 2**62 + 5, 2**62], dtype=np.int64)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        out = stream_timing(t)
    assert out["non_monotonic"] == 1            # the last is earlier than the one before
    # the span 2^63 + 5 ns is more than int64 holds: computed exactly, 3 intervals over it
    assert out["mean_rate_hz"] == (3 * 1e9) / (2**63 + 5)


def test_ordinary_stamps():
    t = np.arange(0, 10**10, 10**8, dtype=np.int64)   # 100 samples at 10 Hz
    out = stream_timing(t)
    assert out["rate_hz"] == 10.0 and out["non_monotonic"] == 0 and out["duplicates"] == 0
    assert out["mean_rate_hz"] == 99 * 1e9 / (99 * 10**8)
