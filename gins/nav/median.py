"""The exact median of values seen a block at a time, in bounded memory (two passes).

``np.median`` needs every value at once: 24 h of 100 Hz IMU intervals are 8.6 M doubles. Here a
first pass (``add``) counts the values in 65,536 buckets of their order-preserving bit pattern
(sign, exponent and 4 mantissa bits: a sixteenth of an octave each); a second pass (``refine``,
over the same values in any blocks) keeps only the distinct values of the one or two buckets
that hold the middle ranks. The result is ``np.median`` of all the values, to the bit: the middle
value, or the mean of the two middle ones (as numpy computes it); NaN if any value is NaN.

Up to ``HELD`` values are simply kept, and their median is ``np.median``'s: then the second pass
is not needed (``complete``), what an hour at 100 Hz is; beyond, they go into the buckets.
"""

from __future__ import annotations

import numpy as np

_SHIFT = 48
_BUCKETS = 1 << (64 - _SHIFT)
_SIGN = np.uint64(1 << 63)
HELD = 1 << 19   # values kept as they are (4 MB) before the buckets take over


def _keys(v: np.ndarray) -> np.ndarray:
    """uint64 keys that sort as the float64 values do (-0.0 just below +0.0)."""
    b = np.ascontiguousarray(v, dtype=np.float64).view(np.uint64)
    return np.where(b & _SIGN, ~b, b | _SIGN)


class StreamMedian:
    """Feed every block to ``add``, then every block again to ``refine``; read ``value``."""

    def __init__(self, held: int = HELD) -> None:
        self.counts = np.zeros(_BUCKETS, dtype=np.int64)
        self.n = 0
        self.nan = False
        self._want: tuple[int, int] | None = None   # the middle ranks' buckets
        self._vals = np.empty(0)
        self._cnts = np.empty(0, dtype=np.int64)
        self._limit = held
        self._held: list[np.ndarray] | None = []   # None once the values went into the buckets

    @property
    def complete(self) -> bool:
        """The median is known after the first pass (every value was kept): ``refine`` not needed."""
        return self._held is not None

    def add(self, v) -> None:
        v = np.asarray(v, dtype=np.float64).ravel()
        bad = np.isnan(v)
        if bad.any():
            self.nan = True
            v = v[~bad]
        self.n += len(v)
        if self._held is not None:
            self._held.append(v)
            if self.n <= self._limit:
                return
            held, self._held = self._held, None
            for h in held:
                self._count(h)
            return
        self._count(v)

    def _count(self, v: np.ndarray) -> None:
        self.counts += np.bincount((_keys(v) >> np.uint64(_SHIFT)).astype(np.int64), minlength=_BUCKETS)

    def _middle(self) -> tuple[int, int]:
        if self._want is None:
            cum = np.cumsum(self.counts)
            ranks = ((self.n - 1) // 2, self.n // 2)
            self._want = tuple(int(np.searchsorted(cum, r, side="right")) for r in ranks)
        return self._want

    def refine(self, v) -> None:
        if self.n == 0 or self._held is not None:
            return
        v = np.asarray(v, dtype=np.float64).ravel()
        v = v[~np.isnan(v)]
        b = (_keys(v) >> np.uint64(_SHIFT)).astype(np.int64)
        lo, hi = self._middle()
        sel = v[(b == lo) | (b == hi)]
        if not len(sel):
            return
        u, c = np.unique(sel, return_counts=True)
        vals = np.concatenate([self._vals, u])
        cnts = np.concatenate([self._cnts, c])
        self._vals, inv = np.unique(vals, return_inverse=True)
        self._cnts = np.bincount(inv.ravel(), weights=cnts, minlength=len(self._vals)).astype(np.int64)

    @property
    def value(self) -> float:
        """The median (NaN without values, as ``np.median`` of an empty array gives, or with a NaN)."""
        if self.nan or self.n == 0:
            return float("nan")
        if self._held is not None:
            return float(np.median(np.concatenate(self._held)))
        lo, _ = self._middle()
        below = int(self.counts[:lo].sum())
        cum = below + np.cumsum(self._cnts)
        r1, r2 = (self.n - 1) // 2, self.n // 2
        a = self._vals[int(np.searchsorted(cum, r1, side="right"))]
        b = self._vals[int(np.searchsorted(cum, r2, side="right"))]
        return float(a) if r1 == r2 else float(np.mean(np.array([a, b])))
