"""The RTS smoother over a log of any length (docs/navigation.md#rts-smoother; the algebra is ``smoother``'s).

The forward pass's records (``Records``) go into column tables as the chunks come (raw scratch
files for a long log: a day of 10 Hz aiding with 18 states is about 8 GB): per aiding epoch
P-, P+, Phi, x+, dx-, dx+ and the jump; per output row the nominal state; and, for the rows at or
after the last epoch so far only, the forward covariance summary and the open loop's error
estimate (all that the smoothed solution takes from the forward pass there). The backward pass
reads the epochs back from the end a block at a time (``backward``) and stores each epoch's
smoothed error and covariance summary; the smoothed solution is then made a chunk of rows at a
time (``smoothed_rows``). Blocks and chunks of any size give the numbers of one pass over
arrays of the whole log (``smoother.rts_backward``, ``smoother.interpolate``).
"""

from __future__ import annotations

from collections.abc import Callable, Iterator
from dataclasses import dataclass

import numpy as np

from gins import kernels
from gins.io.spill import Scratch
from gins.nav import engine
from gins.nav.smoother import interpolate, rts_block
from gins.nav.state import StateLayout
from gins.units import NS

BLOCK = 1024    # epochs per block of the backward pass
ROWS = 1 << 14  # output rows per chunk of the smoothed solution
HIST = ("t", "k", "Pm", "Pp", "Phi", "x", "dxm", "dxp", "jump")   # engine.run_chunk's records


@kernels.jit
def _summaries(P, le, out):
    for i in range(len(P)):
        engine.summarize(P[i], le, out[i])


class Records:
    """The forward pass's records for the smoother (see the module docstring)."""

    def __init__(self, lay: StateLayout, scratch: Scratch, closed: bool):
        n, nn = lay.n_err, lay.n_nom
        f8 = np.float64
        self.lay, self.closed = lay, closed
        self.ep = scratch.table("epochs", {"t": f8, "k": np.int64, "Pm": (f8, (n, n)), "Pp": (f8, (n, n)),
                                           "Phi": (f8, (n, n)), "x": (f8, (nn,)), "dxm": (f8, (n,)),
                                           "dxp": (f8, (n,)), "jump": (f8, (n,))}, index=("t",))
        self.nominal = scratch.table("nominal", {"x": (f8, (nn,))})
        tail = {"cov": (f8, (n + engine.SUMMARY_EXTRA,))}
        if not closed:
            tail["dx"] = (f8, (n,))
        self.tail = scratch.table("tail", tail)
        self.tail_r0 = 0

    def add(self, r0: int, t_rows: np.ndarray, out: np.ndarray, cov: np.ndarray, dx_out: np.ndarray, hist) -> None:
        """A chunk's records: its rows from ``r0`` (times ``t_rows`` [s]) and its epochs ``hist``."""
        if len(hist[0]):
            self.ep.append(dict(zip(HIST, hist, strict=True)))
            i = int(np.searchsorted(t_rows, hist[0][-1], side="left"))   # the first row at or after it
            self.tail.truncate()
            self.tail_r0 = r0 + i
        else:
            i = 0
        self.nominal.append({"x": out})
        rows = {"cov": cov[i:]}
        if not self.closed:
            rows["dx"] = dx_out[i:]
        self.tail.append(rows)


@dataclass
class Smoothed:
    """The backward pass's results: per epoch (``table``: t [s], s the smoothed error, jump, cov the
    smoothed covariance summary), and per group (dive) the mean of the selected states over its
    epochs (``group_mean``, of x+ (-) s) with the covariance of that mean (``group_cov``)."""

    table: object
    n: int
    t_first: float
    t_last: float
    group_mean: np.ndarray | None
    group_cov: np.ndarray | None
    group_count: np.ndarray | None


def backward(rec: Records, scratch: Scratch, group_of: Callable[[np.ndarray], np.ndarray] | None,
             cols: np.ndarray, nom_cols: np.ndarray, n_groups: int, block: int = BLOCK, progress=None) -> Smoothed:
    """The RTS backward pass over ``rec``'s epochs, a block at a time from the end.

    ``group_of(t)`` gives the group of epochs at times t [s] (-1: none); ``cols`` the error states
    and ``nom_cols`` the nominal ones whose group means are wanted; ``progress(fraction)``, when
    given, is called after each block with the fraction of the epochs done."""
    lay = rec.lay
    n = lay.n_err
    N = rec.ep.n
    f8 = np.float64
    c = len(cols)
    sm = scratch.table("smoothed", {"t": f8, "s": (f8, (n,)), "jump": (f8, (n,)),
                                    "cov": (f8, (n + engine.SUMMARY_EXTRA,)), "group": np.int64,
                                    "mean": (f8, (len(nom_cols),))})
    M = np.zeros((n, c))
    gsum = np.zeros((max(n_groups, 1), c, c))
    gcount = np.zeros(max(n_groups, 1), dtype=np.int64)
    span = np.full((max(n_groups, 1), 2), -1, dtype=np.int64)   # first and last epoch of each group
    s_next = Ps_next = None
    i1 = N
    while i1 > 0:
        i0 = max(i1 - block, 0)
        j1 = min(i1 + 1, N)
        r = rec.ep.read(i0, j1)
        L = j1 - i0
        s = np.zeros((L, n))
        last = j1 == i1
        if not last:
            r["Pp"][L - 1] = Ps_next
            s[L - 1] = s_next
        group = group_of(r["t"]) if group_of is not None else np.full(L, -1, dtype=np.int64)
        kernels.impl(rts_block)(r["Pm"], r["Pp"], r["Phi"], r["dxm"], r["dxp"], r["jump"], group, cols, s, M, gsum,
                                gcount, last)
        k = i1 - i0
        rows = np.empty((k, n + engine.SUMMARY_EXTRA))
        kernels.impl(_summaries)(r["Pp"][:k], lay.err, rows)
        g = group[:k]
        mean = r["x"][:k][:, nom_cols] - s[:k][:, cols] if len(nom_cols) else np.zeros((k, 0))
        for gi in np.unique(g[g >= 0]).tolist():
            idx = i0 + np.flatnonzero(g == gi)
            span[gi, 0] = idx.min() if span[gi, 0] < 0 else min(span[gi, 0], idx.min())
            span[gi, 1] = max(span[gi, 1], idx.max())
        sm.write_at(i0, {"t": r["t"][:k], "s": s[:k], "jump": r["jump"][:k], "cov": rows, "group": g, "mean": mean})
        s_next, Ps_next = s[0].copy(), r["Pp"][0].copy()
        i1 = i0
        if progress is not None:
            progress((N - i0) / N)
    t_first = float(rec.ep.read(0, 1, ["t"])["t"][0])
    t_last = float(rec.ep.read(N - 1, N, ["t"])["t"][0])
    group_mean = group_cov = group_count = None
    if c and n_groups:
        group_count = gcount[:n_groups].copy()
        group_mean = np.full((n_groups, len(nom_cols)), np.nan)
        for gi in range(n_groups):
            if span[gi, 0] >= 0:   # the mean over the group's epochs, in time order
                d = sm.read(int(span[gi, 0]), int(span[gi, 1]) + 1, ["group", "mean"])
                group_mean[gi] = d["mean"][d["group"] == gi].mean(axis=0)
        group_cov = gsum[:n_groups] / np.maximum(gcount[:n_groups], 1)[:, None, None] ** 2
    return Smoothed(sm, N, t_first, t_last, group_mean, group_cov, group_count)


def smoothed_rows(rec: Records, sm: Smoothed, imu, t0: int, rows: int = ROWS) -> Iterator[tuple]:
    """The smoothed solution a chunk of output rows at a time: (r0, t_ns, states, cov)."""
    lay = rec.lay
    n = lay.n_err
    n_rows = rec.nominal.n
    for r0 in range(0, n_rows, rows):
        r1 = min(r0 + rows, n_rows)
        t_ns = imu.read(r0, r1, ["t"])["t"]
        t = (t_ns - t0) / NS
        out = rec.nominal.read(r0, r1)["x"]
        e0 = max(rec.ep.search("t", t[0], "right") - 1, 0)
        e1 = min(rec.ep.search("t", t[-1], "right"), sm.n - 1)
        ep = sm.table.read(e0, e1 + 1, ["t", "s", "jump", "cov"])
        tail = np.arange(r0, r1) >= rec.tail_r0
        tail_rows = rec.tail.read(max(r0 - rec.tail_r0, 0), r1 - rec.tail_r0) if tail.any() else None
        if rec.closed:
            fallback = np.zeros((1, n))
        else:
            fallback = np.zeros((r1 - r0, n))
            if tail_rows is not None:
                fallback[tail] = tail_rows["dx"]
        corr = kernels.impl(interpolate)(t, ep["t"], ep["s"], ep["jump"], fallback)
        states = kernels.impl(engine.apply_corrections)(out, lay.nom, lay.err, corr)
        cov = np.empty((r1 - r0, n + engine.SUMMARY_EXTRA))
        inside = (t >= sm.t_first) & (t <= sm.t_last)
        if not (inside | tail).all():
            raise AssertionError("output rows before the first epoch")   # epoch 0 is the first sample
        for c in range(cov.shape[1]):
            cov[inside, c] = np.interp(t[inside], ep["t"], ep["cov"][:, c])
        if tail_rows is not None:
            out_tail = ~inside & tail
            cov[out_tail] = tail_rows["cov"][out_tail[tail]]
        yield r0, t_ns, states, cov
