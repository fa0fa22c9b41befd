"""GPS fixes: which are valid, whether they aid the filter or only score it, and hold-outs.

A surfacing vehicle's fixes come in bursts separated by long gaps (the dives); a land vehicle's or
the paper's trolley's are continuous. ``--gps auto`` aids with the first kind and keeps the second
as a reference, so that the paper's Tables 3-4 remain its experiment (GPS only scores).
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from gins.units import NS

if TYPE_CHECKING:
    import pandas as pd

GPS_MODES = ("auto", "aid", "reference")
BURST_GAP_S = 60.0  # s: gaps longer than this between fixes make them surface bursts


def valid_fixes(lg) -> pd.DataFrame | None:
    """The log's fixes with finite lat/lon (and fix >= 0 where the quality is given), or None."""
    if "gps" not in lg or not len(lg["gps"]):
        return None
    g = lg["gps"]
    lat, lon = g["lat"].to_numpy(dtype=float), g["lon"].to_numpy(dtype=float)
    ok = np.isfinite(lat) & np.isfinite(lon) & (np.abs(lat) <= 90) & (np.abs(lon) <= 360)
    ok &= ~((lat == 0) & (lon == 0))  # "null island": a receiver's placeholder for no fix
    if "fix" in g.columns:
        ok &= g["fix"].to_numpy() >= 0
    g = g[ok]
    return g if len(g) else None


def in_bursts(t_ns: np.ndarray, gap_s: float = BURST_GAP_S) -> bool:
    """True when the fixes come in bursts separated by gaps of more than ``gap_s`` seconds."""
    return len(t_ns) > 1 and bool((np.diff(np.sort(t_ns)) > gap_s * NS).any())


def aids(mode: str, fixes: pd.DataFrame | None) -> bool:
    """Whether the fixes aid the filter under ``mode`` (auto | aid | reference)."""
    if fixes is None or mode == "reference":
        return False
    return mode == "aid" or in_bursts(fixes["t"].to_numpy())


def held_out(t_ns: np.ndarray, windows, t0_ns: int) -> np.ndarray:
    """Mask of the stamps inside any hold-out window (T0, T1) [s from the log start]."""
    m = np.zeros(len(t_ns), dtype=bool)
    for a, b in windows:
        m |= (t_ns >= t0_ns + a * NS) & (t_ns <= t0_ns + b * NS)
    return m


def parse_window(text: str) -> tuple[float, float]:
    """``"T0:T1"`` [s from the log start] -> (T0, T1); ValueError otherwise."""
    a, sep, b = text.partition(":")
    if not sep:
        raise ValueError(f"{text!r}: expected T0:T1 (seconds from the log start)")
    t0, t1 = float(a), float(b)
    if not (np.isfinite(t0) and np.isfinite(t1)) or t1 <= t0:
        raise ValueError(f"{text!r}: expected T0 < T1")
    return t0, t1
