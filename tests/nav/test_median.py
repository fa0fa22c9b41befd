"""``gins.nav.median.StreamMedian``: ``np.median`` to the bit, a block at a time, whether the values
are kept (up to ``held``: one pass) or counted into buckets (two passes)."""

from __future__ import annotations

import numpy as np
import pytest

from gins.nav.median import StreamMedian


def _median(blocks, held: int) -> tuple[float, bool]:
    m = StreamMedian(held=held)
    for b in blocks:
        m.add(b)
    complete = m.complete
    if not complete:
        for b in blocks:
            m.refine(b)
    return m.value, complete


@pytest.mark.parametrize("held", [0, 10, 1 << 19])
@pytest.mark.parametrize("n", [1, 2, 7, 1000, 12345])
def test_equals_numpy_median(held, n):
    rng = np.random.default_rng(n)
    v = np.round(rng.normal(0.01, 1e-4, n), 7)   # repeated values, as sample intervals have
    blocks = np.array_split(v, 5)
    got, complete = _median(blocks, held)
    assert complete == (n <= held)
    assert got == float(np.median(v))


def test_nan_and_empty():
    assert np.isnan(_median([np.array([1.0, np.nan, 2.0])], 100)[0])
    assert np.isnan(_median([np.array([1.0, np.nan, 2.0])], 0)[0])
    assert np.isnan(_median([np.zeros(0)], 100)[0])


def test_switches_to_buckets_beyond_held():
    m = StreamMedian(held=4)
    m.add(np.arange(3.0))
    assert m.complete
    m.add(np.arange(3.0, 6.0))
    assert not m.complete
    for b in (np.arange(3.0), np.arange(3.0, 6.0)):
        m.refine(b)
    assert m.value == 2.5
