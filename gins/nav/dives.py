"""Dives: segmentation of a glider log into dives, and the per-dive table
(docs/navigation.md#dives-and-the-depth-averaged-current).

A dive runs from the last GPS fix before the vehicle goes under (deeper than ``UNDER_M``) to the
first fix after it is back at the surface; its underwater part from going under to coming up.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from gins.units import NS

if TYPE_CHECKING:
    import pandas as pd

UNDER_M = 2.0        # m: deeper than this is underwater
MERGE_S = 60.0       # s: shallower spells shorter than this do not end a dive


@dataclass
class Dive:
    number: int
    t_start: int          # ns: the last fix before going under (or going under, without one)
    t_end: int            # ns: the first fix after coming up (or coming up, without one)
    t_down: int           # ns: going under
    t_up: int             # ns: coming up
    max_depth: float      # m


def segment(t_depth: np.ndarray, depth: np.ndarray, t_fix: np.ndarray | None) -> list[Dive]:
    """Dives from the depth record [ns, m] and the fix stamps [ns]."""
    ok = np.isfinite(depth)
    t_depth, depth = t_depth[ok], depth[ok]
    if not len(depth):
        return []
    under = depth > UNDER_M
    edges = np.flatnonzero(np.diff(under.astype(np.int8)))
    starts = list(edges[~under[edges]] + 1)
    ends = list(edges[under[edges]])
    if under[0]:
        starts.insert(0, 0)
    if under[-1]:
        ends.append(len(under) - 1)
    spans: list[list[int]] = []
    for a, b in zip(starts, ends, strict=True):
        if spans and (t_depth[a] - t_depth[spans[-1][1]]) < MERGE_S * NS:
            spans[-1][1] = b
        else:
            spans.append([a, b])
    t_fix = np.sort(t_fix) if t_fix is not None else np.array([], dtype=np.int64)
    dives = []
    for i, (a, b) in enumerate(spans):
        td, tu = int(t_depth[a]), int(t_depth[b])
        before = t_fix[t_fix <= td]
        after = t_fix[t_fix >= tu]
        dives.append(Dive(i + 1, int(before[-1]) if len(before) else td, int(after[0]) if len(after) else tu,
                          td, tu, float(depth[a:b + 1].max())))
    return dives


def epoch_groups(t_ep_ns: np.ndarray, dives: list[Dive]) -> np.ndarray:
    """The dive index (0-based) of each epoch in a dive's underwater part, -1 elsewhere."""
    g = np.full(len(t_ep_ns), -1, dtype=np.int64)
    for i, d in enumerate(dives):
        g[(t_ep_ns >= d.t_down) & (t_ep_ns <= d.t_up)] = i
    return g


def through_water_distance(t_speed: np.ndarray, speed: np.ndarray, a: int, b: int) -> float:
    """Distance [m] through the water between a and b [ns] from the speed record (trapezoid)."""
    sel = (t_speed >= a) & (t_speed <= b) & np.isfinite(speed)
    if sel.sum() < 2:
        return float("nan")
    return float(np.trapezoid(speed[sel], t_speed[sel] / NS))


def table(dives: list[Dive], dac: np.ndarray, dac_std: np.ndarray, distance: np.ndarray,
          closure: np.ndarray) -> pd.DataFrame:
    """The per-dive table (one row per dive); dac, dac_std, closure (k, 2) [m/s, m/s, m]."""
    import pandas as pd

    return pd.DataFrame(table_columns(dives, dac, dac_std, distance, closure))


def table_columns(dives: list[Dive], dac: np.ndarray, dac_std: np.ndarray, distance: np.ndarray,
                  closure: np.ndarray) -> dict[str, np.ndarray]:
    """``table``'s columns (name -> array), without a DataFrame."""
    return {
        "dive": np.array([d.number for d in dives], dtype=np.int64),
        "t_start": np.array([d.t_start for d in dives], dtype=np.int64),
        "t_end": np.array([d.t_end for d in dives], dtype=np.int64),
        "t_down": np.array([d.t_down for d in dives], dtype=np.int64),
        "t_up": np.array([d.t_up for d in dives], dtype=np.int64),
        "dac_e": dac[:, 0], "dac_n": dac[:, 1], "dac_e_std": dac_std[:, 0], "dac_n_std": dac_std[:, 1],
        "max_depth": np.array([d.max_depth for d in dives]),
        "distance_through_water_m": distance,
        "closure_e_m": closure[:, 0], "closure_n_m": closure[:, 1],
    }
