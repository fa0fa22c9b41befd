"""Clock offsets by cross-correlation of signals that two streams both observe (the coarse
search before the least-squares fits of ``gins.align.lagfit``, and the depth offset), and the
offset of a second clock recorded beside the first.

Sign convention (everywhere in gins): a stream's offset is the number of seconds
*added* to its stamps to put them on the reference clock; a stream stamped
0.35 s late has offset -0.35.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from gins import frames
from gins.units import NS


@dataclass
class OffsetEstimate:
    """A stream's clock offset [s] (the record-mean one, no drift) and its std; with a drift fit,
    the drift [ppm] and the offset at the anchor (the reference's first stamp) that goes with it."""

    offset_s: float
    std_s: float
    drift_ppm: float | None
    method: str
    n_segments: int
    peak_correlation: float
    drift_std_ppm: float | None = None
    anchored_offset_s: float | None = None
    anchored_std_s: float | None = None
    at_edge: bool = False


def body_rates_from_quaternions(t_ns: np.ndarray, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Body angular rate omega_nb^b [rad/s] at mid-interval times from attitude quaternions [w,x,y,z]."""
    q = frames.quat_normalize(q)
    dq = frames.quat_multiply(frames.quat_conjugate(q[:-1]), q[1:])
    dq = np.where(dq[:, :1] < 0, -dq, dq)
    dt = np.diff(t_ns).astype(np.float64) / NS
    ok = dt > 0
    w = 2 * dq[:, 1:] / np.where(ok, dt, 1)[:, None]
    mid = ((t_ns[1:].astype(np.float64) + t_ns[:-1]) / 2).astype(np.int64)
    return mid[ok], w[ok]


def _uniform(t_ref_ns, x_ref, t_ns, x, step):
    """Both signals (n,) or (n, k) on a common uniform grid, means removed."""
    lo = max(t_ref_ns[0], t_ns[0])
    hi = min(t_ref_ns[-1], t_ns[-1])
    if hi - lo < 20 * step * NS:
        return None
    grid = np.arange(lo, hi, step * NS, dtype=np.float64)
    xr = np.asarray(x_ref, dtype=float).reshape(len(t_ref_ns), -1)
    xs = np.asarray(x, dtype=float).reshape(len(t_ns), -1)
    a = np.stack([np.interp(grid, t_ref_ns.astype(float), xr[:, i]) for i in range(xr.shape[1])], -1)
    b = np.stack([np.interp(grid, t_ns.astype(float), xs[:, i]) for i in range(xs.shape[1])], -1)
    return grid, a - a.mean(axis=0), b - b.mean(axis=0)


def _highpass(x: np.ndarray, step: float, window_s: float = 20.0) -> np.ndarray:
    """Columns of x less their moving mean over ``window_s``."""
    k = int(round(window_s / step)) | 1  # odd: centred
    x2 = x.reshape(len(x), -1)
    if k < 3 or len(x2) < 3 * k:
        return (x2 - x2.mean(axis=0)).reshape(x.shape)
    kern = np.ones(k) / k
    y = np.stack([x2[:, i] - np.convolve(x2[:, i], kern, mode="same") for i in range(x2.shape[1])], -1)
    return (y - y.mean(axis=0)).reshape(x.shape)


def _lag(a: np.ndarray, b: np.ndarray, step: float, max_lag_s: float) -> tuple[float, float, bool]:
    """Lag of b behind a [s] at the correlation peak, refined by a parabola; the peak value; and
    whether the peak is at the edge of the searched lags (then it is no peak at all)."""
    a2, b2 = a.reshape(len(a), -1), b.reshape(len(b), -1)
    n = len(a2)
    # summed over the columns (axes): c[k] ~ sum_j sum_i b[i, j] a[i - lag, j]
    from scipy.signal import fftconvolve  # here: scipy.signal is 1-3 s of every aligning process's start-up

    c = sum(fftconvolve(b2[:, j], a2[::-1, j], mode="full") for j in range(a2.shape[1]))
    lags = np.arange(-n + 1, n)
    norm = np.sqrt(np.sum(a2 * a2) * np.sum(b2 * b2)) or 1.0
    # unbiased: divide by the overlap, or a broad peak drifts towards zero lag
    c = c / norm * n / np.maximum(n - np.abs(lags), 1)
    sel = np.abs(lags * step) <= max_lag_s
    cs, ls = c[sel], lags[sel]
    i = int(np.argmax(cs))
    edge = i == 0 or i == len(cs) - 1
    frac = 0.0
    if 0 < i < len(cs) - 1:
        y0, y1, y2 = cs[i - 1], cs[i], cs[i + 1]
        den = y0 - 2 * y1 + y2
        if den < 0:
            frac = 0.5 * (y0 - y2) / den
    return float((ls[i] + frac) * step), float(cs[i]), edge


def estimate_offset(t_ref_ns: np.ndarray, x_ref: np.ndarray, t_ns: np.ndarray, x: np.ndarray,
                    step: float, max_lag_s: float = 5.0, segments: int = 8, drift: bool = False,
                    method: str = "", highpass_s: float = 20.0, anchor_ns: int | None = None
                    ) -> OffsetEstimate | None:
    """Offset of a stream's clock from the reference by cross-correlating two signals.

    The signals are put on a uniform grid of ``step`` seconds; the lag of the peak
    (sub-sample by a parabola) is the delay of the stream's stamps, the offset its
    negative. The uncertainty is the spread of the lags of ``segments`` pieces
    divided by sqrt(segments) (pieces without motion, or whose peak is at the edge of the
    searched lags, left out); with ``drift`` a line through the pieces' lags
    gives the drift in ppm and the offset at ``anchor_ns`` (default the reference's
    first stamp), the pair to apply together. ``at_edge`` when the peak is at the
    edge of the searched lags. None when the signals do not overlap enough.
    """
    u = _uniform(t_ref_ns, x_ref, t_ns, x, step)
    if u is None:
        return None
    grid, a, b = u
    # high-pass (a moving mean removed) so that slow trends do not flatten the peak
    a, b = _highpass(a, step, highpass_s), _highpass(b, step, highpass_s)
    lag, peak, edge = _lag(a, b, step, max_lag_s)
    n = len(a)
    k = segments if n >= segments * 50 else max(1, n // 50)
    lags, mids = [], []
    if k >= 2:
        edges = np.linspace(0, n, k + 1).astype(int)
        energy = np.std(a)
        for i in range(k):
            sa, sb = a[edges[i]:edges[i + 1]], b[edges[i]:edges[i + 1]]
            # a piece without motion says nothing about the lag: leave it out
            if np.std(sa) < 0.3 * energy or np.std(sb) == 0:
                continue
            lg, pk, at_edge = _lag(sa - sa.mean(axis=0), sb - sb.mean(axis=0), step, max_lag_s)
            # a piece's peak at the edge of the searched lags is no peak: left out of the spread
            if pk > 0.5 and not at_edge:
                lags.append(lg)
                mids.append(grid[(edges[i] + edges[i + 1]) // 2] / NS)
    lags = np.asarray(lags)
    if len(lags) >= 3:
        std = float(np.std(lags, ddof=1) / np.sqrt(len(lags)))
    else:
        # too few informative pieces: the width of the correlation peak over its height above noise
        std = float(step * np.sqrt(max(1 - peak**2, 1e-6)) / max(peak, 1e-3) * 2)
    # a floor: the peak cannot be placed better than the grid allows over the record
    std = float(np.hypot(std, step / np.sqrt(12) / np.sqrt(max(len(lags), 1))))
    drift_ppm = drift_std = anchored = anchored_std = None
    if drift and len(lags) >= 4:
        t_a = (t_ref_ns[0] if anchor_ns is None else anchor_ns) / NS
        p, cov = np.polyfit(np.asarray(mids) - t_a, lags, 1, cov=True)
        drift_ppm, drift_std = float(-p[0] * 1e6), float(np.sqrt(cov[0, 0]) * 1e6)
        anchored, anchored_std = float(-p[1]), float(np.sqrt(cov[1, 1]))
    return OffsetEstimate(-lag, std, drift_ppm, method, len(lags), peak, drift_std, anchored, anchored_std, edge)


def two_clock_offset(t_ns: np.ndarray, t_other_ns: np.ndarray, cut: float = 5.0) -> dict:
    """Offset and drift of a second clock recorded beside the first (e.g. a CTD's own stamp).

    Robust line through ``t - t_other`` against time: offset (at the first sample)
    [s], drift [ppm], residual std [s]. The line starts from a Theil-Sen fit (the median
    of pairwise slopes: half the samples may be wild), then samples beyond ``cut`` (5)
    robust sigmas (1.4826 MAD, at least 1 ms) of the line are left out and the line
    refitted, until none changes.
    """
    t = t_ns.astype(np.float64) / NS
    d = (t_ns - t_other_ns).astype(np.float64) / NS
    ok = np.isfinite(d)
    if ok.sum() < 3:
        raise ValueError("two_clock_offset needs at least 3 finite stamp pairs")
    t0 = t[ok][0]
    x_all = t - t0
    xs, ds = x_all[ok], d[ok]
    # Theil-Sen on at most ~2000 points: the median of the slopes of pairs half the record apart
    sub = np.linspace(0, len(xs) - 1, min(len(xs), 2000)).astype(int)
    xa, da = xs[sub], ds[sub]
    h = len(xa) // 2
    dx = xa[h:2 * h] - xa[:h]
    good = dx > 0
    slope = float(np.median((da[h:2 * h] - da[:h])[good] / dx[good])) if good.any() else 0.0
    icpt = float(np.median(ds - slope * xs))
    p = np.array([slope, icpt])
    for _ in range(50):
        r = d - np.polyval(p, x_all)
        s = max(1.4826 * float(np.median(np.abs(r[ok]))), 1e-3)
        keep = np.isfinite(d) & (np.abs(r) < cut * s)
        if keep.sum() < 3:
            break
        p_new = np.polyfit(x_all[keep], d[keep], 1)
        same = np.array_equal(keep, ok)
        ok, p = keep, p_new
        if same:
            break
    r = d[ok] - np.polyval(p, x_all[ok])
    x = x_all[ok]
    return {"offset_s": float(p[1]), "drift_ppm": float(p[0] * 1e6), "residual_std_s": float(np.std(r)),
            "n": int(ok.sum()), "n_rejected": int((~ok).sum()), "span_s": float(x[-1] - x[0]) if len(x) else 0.0}
