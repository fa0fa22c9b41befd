"""Interpolation onto reference epochs: linear for vectors, slerp for quaternions, angle-aware
for headings; never across a gap longer than ``max_gap`` nor past a stream's ends."""

from __future__ import annotations

import numpy as np
import pandas as pd

from gins import frames
from gins.units import NS

ANGLE_COLUMNS = {"heading", "roll"}   # wrap-around angles in degrees
QUAT = ("qw", "qx", "qy", "qz")


def bracket(t_ref: np.ndarray, t: np.ndarray, max_gap_s: float):
    """For each reference epoch: the index i of the sample before it, the fraction, and validity."""
    i = np.searchsorted(t, t_ref, side="right") - 1
    valid = (i >= 0) & (i < len(t) - 1)
    i = np.clip(i, 0, max(len(t) - 2, 0))
    if len(t) < 2:
        return i, np.zeros(len(t_ref)), np.zeros(len(t_ref), bool)
    t0, t1 = t[i], t[i + 1]
    span = (t1 - t0).astype(np.float64)
    frac = np.where(span > 0, (t_ref - t0) / np.where(span > 0, span, 1), 0.0)
    exact_end = t_ref == t[-1]
    valid |= exact_end
    frac = np.where(exact_end, 1.0, frac)
    valid &= span <= max_gap_s * NS
    return i, frac, valid


def slerp(q0: np.ndarray, q1: np.ndarray, f: np.ndarray) -> np.ndarray:
    d = np.einsum("ij,ij->i", q0, q1)
    q1 = np.where(d[:, None] < 0, -q1, q1)
    d = np.abs(d)
    theta = np.arccos(np.clip(d, -1, 1))
    s = np.sin(theta)
    small = s < 1e-9
    w0 = np.where(small, 1 - f, np.sin((1 - f) * theta) / np.where(small, 1, s))
    w1 = np.where(small, f, np.sin(f * theta) / np.where(small, 1, s))
    return frames.quat_normalize(w0[:, None] * q0 + w1[:, None] * q1)


def resample(df: pd.DataFrame, t_ref: np.ndarray, max_gap_s: float) -> tuple[pd.DataFrame, int]:
    """A stream brought to the reference epochs; epochs it cannot cover are NaN (and counted)."""
    t = df["t"].to_numpy()
    i, f, valid = bracket(t_ref, t, max_gap_s)
    out = {"t": t_ref}
    cols = [c for c in df.columns if c != "t"]
    if all(c in cols for c in QUAT):
        q = df[list(QUAT)].to_numpy(dtype=float)
        qi = slerp(q[i], q[np.minimum(i + 1, len(q) - 1)], f)
        qi[~valid] = np.nan
        for k, c in enumerate(QUAT):
            out[c] = qi[:, k]
        if {"heading", "pitch", "roll"} <= set(cols):
            h, p, r = frames.quat_to_euler(np.where(valid[:, None], qi, [1.0, 0, 0, 0]))
            out["heading"], out["pitch"], out["roll"] = (np.where(valid, np.degrees(x), np.nan) for x in (h, p, r))
    for c in cols:
        if c in out:
            continue
        x = df[c].to_numpy()
        if not np.issubdtype(x.dtype, np.number) or x.dtype == bool:
            out[c] = np.where(valid, x[np.where(f < 0.5, i, np.minimum(i + 1, len(x) - 1))], np.nan)
            continue
        x = x.astype(float)
        if c in ANGLE_COLUMNS:
            u = np.unwrap(np.radians(x))
            v = np.degrees(u[i] + f * (u[np.minimum(i + 1, len(u) - 1)] - u[i]))
            v = frames.wrap_360(v) if c == "heading" else frames.wrap_180(v)
        else:
            v = x[i] + f * (x[np.minimum(i + 1, len(x) - 1)] - x[i])
        out[c] = np.where(valid, v, np.nan)
    return pd.DataFrame(out), int(np.count_nonzero(~valid))


def tag_epochs(t: np.ndarray, t_ref: np.ndarray) -> np.ndarray:
    """Index of the reference epoch each sample falls in (the last one at or before it; -1 before the first)."""
    return (np.searchsorted(t_ref, t, side="right") - 1).astype(np.int64)
