"""Per-stream cleaning: stable sort, duplicates dropped, disorder and gaps reported."""

from __future__ import annotations

import numpy as np
import pandas as pd

from gins.timing import stream_timing


def clean_stream(df: pd.DataFrame, gap_factor: float = 3.0) -> tuple[pd.DataFrame, dict]:
    """Sort by sample time (stable), drop repeated stamps (keeping the first), report.

    Returns the cleaned table and a report: ``non_monotonic`` (stamps earlier than
    the one before, in file order), ``duplicates_exact`` (repeated rows),
    ``duplicates_conflicting`` (repeated stamps with other values), rate, jitter, gaps.
    """
    t = df["t"].to_numpy()
    non_mono = int(np.count_nonzero(np.diff(t) < 0)) if len(t) > 1 else 0
    order = np.argsort(t, kind="stable")
    s = df.iloc[order].reset_index(drop=True)
    ts = s["t"].to_numpy()
    dup = np.zeros(len(s), bool)
    if len(s) > 1:
        dup[1:] = ts[1:] == ts[:-1]
    exact = 0
    if dup.any():
        vals = s.drop(columns="t").to_numpy()
        prev = np.roll(vals, 1, axis=0)
        same = np.all((vals == prev) | (pd.isna(vals) & pd.isna(prev)), axis=1)
        exact = int(np.count_nonzero(dup & same))
    s = s[~dup].reset_index(drop=True)
    tm = stream_timing(s["t"].to_numpy(), gap_factor)
    report = {"count_in": int(len(df)), "count_out": int(len(s)), "non_monotonic": non_mono,
              "duplicates_exact": exact, "duplicates_conflicting": int(dup.sum()) - exact,
              "rate_hz": tm["rate_hz"], "jitter_s": tm["jitter_s"], "gaps": tm["gaps"]}
    return s, report
