"""Sample-time statistics of a stream: rate, jitter, gaps, duplicates, disorder."""

from __future__ import annotations

import numpy as np

from gins.units import NS


def stream_timing(t: np.ndarray, gap_factor: float = 3.0) -> dict:
    """Timing summary of sample times ``t`` [int64 ns], in file order.

    Returns
    -------
    dict with ``count``, ``start_ns``, ``end_ns`` (min and max), ``rate_hz``
    (from the median interval), ``mean_rate_hz`` (count over span),
    ``median_dt_s``, ``jitter_s`` (std of the intervals that are neither gaps
    nor duplicates), ``gaps`` (intervals longer than ``gap_factor`` times the
    median: ``[{"start_ns", "end_ns", "duration_s"}]``), ``duplicates``
    (repeated stamps) and ``non_monotonic`` (stamps earlier than the one before).
    """
    t = np.asarray(t, dtype=np.int64)
    n = len(t)
    out = {"count": int(n), "start_ns": int(t.min()) if n else None, "end_ns": int(t.max()) if n else None,
           "rate_hz": None, "mean_rate_hz": None, "median_dt_s": None, "jitter_s": None,
           "gaps": [], "duplicates": 0, "non_monotonic": 0}
    if n < 2:
        return out
    # compared, not subtracted: stamps far apart (a damaged or fuzzed file) overflow int64 intervals
    out["non_monotonic"] = int(np.count_nonzero(t[1:] < t[:-1]))
    d = np.diff(t)
    if out["non_monotonic"]:
        ts = np.sort(t, kind="stable")
        ds = np.diff(ts)
    else:   # in order already (the usual log): no sort
        ts, ds = t, d
    out["duplicates"] = int(np.count_nonzero(ds == 0))
    pos = ds[ds > 0]
    if pos.size == 0:
        return out
    med = float(np.median(pos))
    out["median_dt_s"] = med / NS
    out["rate_hz"] = NS / med
    span = int(ts[-1]) - int(ts[0])   # Python ints: no overflow
    out["mean_rate_hz"] = (n - 1) * NS / span if span > 0 else None
    is_gap = ds > gap_factor * med
    regular = pos[pos <= gap_factor * med]
    out["jitter_s"] = float(np.std(regular)) / NS if regular.size else 0.0
    idx = np.flatnonzero(is_gap)
    out["gaps"] = [{"start_ns": int(ts[i]), "end_ns": int(ts[i + 1]), "duration_s": float(ds[i]) / NS}
                   for i in idx]
    return out
