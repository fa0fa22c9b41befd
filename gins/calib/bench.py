"""Checks of a static bench log before an Allan-variance fit: even sampling, no motion, length."""

from __future__ import annotations

import numpy as np

from gins.errors import InputError
from gins.timing import stream_timing
from gins.units import DEG, NS

MIN_DURATION_S = 1200.0        # below this no fit is attempted (T and B are not determined)
MIN_SAMPLES = 2000
MAX_RATE_DEG_S = 0.2           # a 1-s mean rate this far from its running median: the IMU moved
MAX_TILT_CHANGE_DEG = 1.0      # change of the gravity direction between 60 s means


def check_sampling(t_ns: np.ndarray, source: str) -> dict:
    """Evenly spaced stamps or a clear refusal; returns the timing summary.

    Gaps, duplicates and disorder are refused (never resampled); jitter is reported.
    """
    tm = stream_timing(t_ns)
    if tm["count"] < MIN_SAMPLES:
        raise InputError(f"{source}: {tm['count']} IMU samples; an Allan fit needs at least {MIN_SAMPLES}")
    problems = []
    if tm["non_monotonic"]:
        problems.append(f"{tm['non_monotonic']} stamps out of order")
    if tm["duplicates"]:
        problems.append(f"{tm['duplicates']} duplicate stamps")
    if tm["gaps"]:
        g = max(tm["gaps"], key=lambda g: g["duration_s"])
        problems.append(f"{len(tm['gaps'])} gaps (longest {g['duration_s']:.3f} s)")
    if problems:
        raise InputError(f"{source}: IMU stamps are not evenly spaced: {', '.join(problems)}; "
                         "use --segment longest to fit the longest clean segment")
    return tm


def longest_segment(t_ns: np.ndarray) -> slice:
    """The longest run of samples without gaps, duplicates or disorder."""
    d = np.diff(t_ns)
    pos = d[d > 0]
    med = np.median(pos) if pos.size else 1
    bad = np.flatnonzero((d <= 0) | (d > 3 * med))
    edges = np.concatenate([[-1], bad, [len(t_ns) - 1]])
    k = int(np.argmax(np.diff(edges)))
    return slice(int(edges[k] + 1), int(edges[k + 1] + 1))


def check_static(gyro: np.ndarray, accel: np.ndarray, tau0: float, source: str) -> dict:
    """Refuse a log in which the IMU moved.

    Rotation: 1-s means of the gyro against their 61-s running median (bias drift is
    slow, a handled or bumped IMU turns by degrees within seconds); tilt: the
    direction of 60-s mean specific forces against their median.
    """
    n1 = max(1, int(round(1.0 / tau0)))
    k1 = len(gyro) // n1
    max_rate = 0.0
    if k1 >= 5:
        w = gyro[: k1 * n1].reshape(k1, n1, 3).mean(axis=1)
        base = running_median(w, min(61, k1 - (k1 + 1) % 2))
        dev = np.abs(w - base)
        mad = 1.4826 * np.median(dev, axis=0)
        limit = np.maximum(10 * mad, MAX_RATE_DEG_S * DEG)
        max_rate = float(np.degrees(dev.max()))
        moved_rate = bool(np.any(dev > limit))
    else:
        moved_rate = False
    n_win = max(1, int(round(60.0 / tau0)))
    k = len(accel) // n_win
    tilt = 0.0
    if k >= 2:
        means = accel[: k * n_win].reshape(k, n_win, 3).mean(axis=1)
        u = means / np.linalg.norm(means, axis=1, keepdims=True)
        ref = np.median(u, axis=0)
        ref /= np.linalg.norm(ref)
        tilt = float(np.degrees(np.arccos(np.clip(u @ ref, -1, 1)).max()))
    g = float(np.linalg.norm(accel.mean(axis=0)))
    if moved_rate or tilt > MAX_TILT_CHANGE_DEG:
        raise InputError(f"{source}: the IMU was not static (1-s rate excursion {max_rate:.2f} deg/s, "
                         f"tilt change {tilt:.2f} deg); an Allan fit needs a motionless log")
    if not 9.0 < g < 10.6:
        raise InputError(f"{source}: mean specific force {g:.3f} m/s^2 is not gravity: wrong units or axes?")
    return {"max_rate_excursion_deg_s": max_rate, "max_tilt_change_deg": tilt, "mean_specific_force": g,
            "gyro_mean_deg_h": (gyro.mean(axis=0) / DEG * 3600).tolist()}


def check_duration(t_ns: np.ndarray, source: str) -> float:
    dur = float(t_ns[-1] - t_ns[0]) / NS
    if dur < MIN_DURATION_S:
        raise InputError(f"{source}: {dur:.0f} s of static data; the fit needs at least "
                         f"{MIN_DURATION_S:.0f} s (hours are better)")
    return dur


def running_median(x: np.ndarray, size: int) -> np.ndarray:
    """Centred running median over ``size`` (odd) rows of each column, edges repeated
    (``scipy.ndimage.median_filter(x, (size, 1), mode="nearest")`` without loading scipy)."""
    h = size // 2
    xp = np.concatenate([np.repeat(x[:1], h, axis=0), x, np.repeat(x[-1:], h, axis=0)])
    win = np.lib.stride_tricks.sliding_window_view(xp, size, axis=0)   # (n, cols, size)
    return np.median(win, axis=-1)
