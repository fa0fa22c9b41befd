"""What the filter's measurements say about its run, gathered a chunk at a time: the counts per
sensor, the solution's per-epoch NIS and accepted columns, the spans where the innovations are
persistently too large, and the time the solution diverged.

Each is fed the measurements in time order (every measurement of the log once, used or not) and
gives the numbers a pass over arrays of the whole log gives; the one-minute windows of the NIS
and divergence tests start at the first measurement concerned, with the edges ``np.arange``
makes (they do not depend on where the arange stops).
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from gins.nav.chi2 import chi2_ppf as chi2_ppf  # where the filters and dead_reckoning take it
from gins.nav.chi2 import chi2_sf
from gins.nav.measurements import BY_CODE, REGISTRY

if TYPE_CHECKING:
    import pandas as pd

DIVERGED_WINDOW_S = 60.0
DIVERGED_REJECTED = 0.5   # fraction of a window's measurements rejected
DIVERGED_WINDOWS = 3      # consecutive windows, lasting to the end of the log
_DOF = np.array([BY_CODE[k].dof for k in range(len(BY_CODE))])


def add_nis_columns(nav: pd.DataFrame, r0: int, row, kind, nis, acc) -> None:
    """Per-epoch NIS and accepted flags (1 used, 0 gated, 2 used after a recovery, -1 none) of the
    rows ``r0 ..`` of ``nav``: the last measurement of each kind whose row (the first output epoch
    at or after it) is there."""
    for name, col in nis_columns(len(nav), r0, row, kind, nis, acc).items():
        nav[name] = col


def nis_columns(n: int, r0: int, row, kind, nis, acc) -> dict[str, np.ndarray]:
    """``add_nis_columns``'s columns for n rows from ``r0``, as arrays (to build a table in one go:
    inserting columns one by one into a DataFrame costs more than computing them)."""
    out = {}
    for model in REGISTRY:
        sel = kind == model.code
        col = np.full(n, np.nan)
        flag = np.full(n, -1, dtype=np.int8)
        col[row[sel] - r0] = nis[sel]
        flag[row[sel] - r0] = acc[sel]
        out[f"nis_{model.name}"] = col
        out[f"accepted_{model.name}"] = flag
    return out


class Counts:
    """Measurements used, rejected and in all, and recoveries, per sensor."""

    def __init__(self) -> None:
        k = len(REGISTRY)
        self.used = np.zeros(k, np.int64)
        self.rejected = np.zeros(k, np.int64)
        self.total = np.zeros(k, np.int64)

    def feed(self, kind, acc) -> None:
        self.used += np.bincount(kind[acc >= 1], minlength=len(REGISTRY))
        self.rejected += np.bincount(kind[acc == 0], minlength=len(REGISTRY))
        self.total += np.bincount(kind, minlength=len(REGISTRY))

    def as_dict(self, recov) -> dict:
        return {m.name: {"used": int(self.used[m.code]), "rejected": int(self.rejected[m.code]),
                         "total": int(self.total[m.code]), "recoveries": int(recov[m.code, 0])} for m in REGISTRY}


class _Minutes:
    """One-minute windows from the first time fed: ``index(t)`` = i with edges[i] <= t < edges[i + 1]."""

    def __init__(self, width: float):
        self.width = width
        self.first: float | None = None
        self.last: float | None = None
        self.edges = np.zeros(0)

    def index(self, t: np.ndarray) -> np.ndarray:
        if self.first is None:
            self.first = float(t[0])
        self.last = float(t[-1])
        while not len(self.edges) or self.edges[-1] <= self.last:
            k = max(2 * len(self.edges), 64)
            self.edges = np.arange(self.first, self.first + self.width * k, self.width)
        return np.searchsorted(self.edges, t, side="right") - 1

    def count(self) -> int:
        """The edges of np.arange(first, last + width, width)."""
        return len(np.arange(self.first, self.last + self.width, self.width)) if self.first is not None else 0


class NisWindows:
    """Spans where the mean NIS per degree of freedom stays above its 99.9% band."""

    def __init__(self, window_s: float = 60.0):
        self.w = _Minutes(window_s)
        self.n = 0
        self.cur = -1
        self.vals: list[np.ndarray] = []
        self.dofs: list[np.ndarray] = []
        self.bad: list[int] = []

    def _close(self) -> None:
        if self.cur >= 0:
            r, df = np.concatenate(self.vals), np.concatenate(self.dofs)
            if len(r) >= 5:
                k = int(df.sum())
                # the mean above chi2_ppf(0.999, k) / k, as its tail (one evaluation, no quantile search)
                if chi2_sf(r.mean() * k, k) < 0.001:
                    self.bad.append(self.cur)
        self.vals, self.dofs = [], []

    def feed(self, t, kind, nis) -> None:
        ok = np.isfinite(nis)
        if not ok.any():
            return
        tm, df = t[ok], _DOF[kind[ok]]
        r = nis[ok] / df
        w = self.w.index(tm)
        self.n += len(tm)
        for i in np.unique(w).tolist():
            sel = w == i
            if i != self.cur:
                self._close()
                self.cur = i
            self.vals.append(r[sel])
            self.dofs.append(df[sel])

    def warnings(self) -> list[str]:
        self._close()
        self.cur = -1
        if self.n < 10:
            return []
        e = self.w.edges
        last = self.w.count() - 1   # windows 0 .. last - 1 exist
        bad = [(float(e[i]), float(e[i + 1])) for i in self.bad if i < last]
        if not bad:
            return []
        spans = ", ".join(f"{a:.0f}-{b:.0f} s" for a, b in bad[:5])
        return [f"innovations persistently larger than the filter expects (NIS above its 99.9% band) in {spans}"
                + (f" and {len(bad) - 5} more windows" if len(bad) > 5 else "")]


class Divergence:
    """When the solution ran away [s from the start], or None.

    Diverged: a non-finite state; a ground speed beyond any the log's vehicle can make (20 m/s above
    ten times its fastest logged speed ``vmax``); or most measurements rejected (or re-admitted
    only by inflating the covariance) in every one-minute window from some time to the end of the
    log, at least three of them."""

    def __init__(self, vmax: float):
        self.vmax = vmax
        self.first_bad: float | None = None
        self.w = _Minutes(DIVERGED_WINDOW_S)
        self.used = 0
        self.trouble: dict[int, float] = {}
        self.total: dict[int, int] = {}

    def feed_states(self, t, v, finite) -> None:
        """Output epochs at times t [s]: ground velocity v (k, 3), whether each state is finite."""
        if self.first_bad is not None:
            return
        bad = ~finite | (np.linalg.norm(np.nan_to_num(v, nan=np.inf), axis=1) > 20.0 + 10.0 * self.vmax)
        if bad.any():
            self.first_bad = float(t[np.argmax(bad)])

    def feed(self, t, acc) -> None:
        used = acc >= 0
        if not used.any():
            return
        w = self.w.index(t[used])
        self.used += int(used.sum())
        tr = np.bincount(w, weights=(acc[used] != 1).astype(float))
        tot = np.bincount(w)
        for i in np.flatnonzero(tot).tolist():
            self.trouble[i] = self.trouble.get(i, 0.0) + tr[i]
            self.total[i] = self.total.get(i, 0) + int(tot[i])

    def time(self) -> float | None:
        first = [self.first_bad] if self.first_bad is not None else []
        if self.used >= 10:
            n_e = self.w.count()
            trouble = np.zeros(n_e)
            total = np.zeros(n_e, dtype=np.int64)
            for i, v in self.trouble.items():   # beyond the last edge: the last window (a clip)
                trouble[min(i, n_e - 1)] += v
                total[min(i, n_e - 1)] += self.total[i]
            frac = np.where(total > 0, trouble / np.maximum(total, 1), 0.0)
            run = 0
            for i in range(n_e - 1, -1, -1):
                if total[i] == 0 or frac[i] > DIVERGED_REJECTED:
                    run += 1 if total[i] else 0
                    continue
                break
            start = i + 1 if not (total[i] == 0 or frac[i] > DIVERGED_REJECTED) else 0
            if run >= DIVERGED_WINDOWS:
                first.append(float(self.w.edges[start]))
        return min(first) if first else None
