"""``align`` as a library call: clean, estimate and apply clock offsets, resample, tag."""

from __future__ import annotations

import json
import logging
from dataclasses import dataclass, field

import numpy as np

from gins import earth, frames
from gins.align import lagfit
from gins.align import offsets as off
from gins.align.clean import clean_stream
from gins.align.resample import resample, tag_epochs
from gins.errors import InputError
from gins.io.streams import Log
from gins.units import NS

log = logging.getLogger(__name__)

EVENT_STREAMS = ("gps", "speed", "depth")


@dataclass
class AlignResult:
    log: Log
    summary: dict = field(default_factory=dict)


def _sphere_centre(m: np.ndarray) -> np.ndarray:
    """Least-squares sphere centre (|m - c|^2 = r^2 is linear in c and r^2 - |c|^2); the
    median where the samples do not determine it. A rough hard iron: the gyro would
    otherwise rotate its error into a zero-lag signal."""
    A = np.column_stack([2 * m, np.ones(len(m))])
    y = np.einsum("ij,ij->i", m, m)
    sol, *_ = np.linalg.lstsq(A, y, rcond=None)
    if np.linalg.cond(A) > 1e8 or not np.all(np.isfinite(sol)):
        return np.median(m, axis=0)
    return sol[:3]


def _smooth(x: np.ndarray, k: int) -> np.ndarray:
    """Centred moving mean (an odd length, so that it shifts nothing)."""
    k = k | 1
    return np.convolve(x, np.ones(k) / k, mode="same") if k > 1 and len(x) > 3 * k else x


def _step(dt: float) -> float:
    return min(dt, 0.1) if dt < 1 else dt / 4


WIDEN = 4   # the coarse search widens up to this factor before it refuses


def _coarse(name: str, lg: Log, max_lag_s: float, search) -> off.OffsetEstimate | None:
    """The cross-correlation peak (``search(max_lag)``), the search widened (x2, up to x4) while the
    peak sits at its edge; None, with a warning, when it never leaves the edge or does not correlate."""
    lag = max_lag_s
    while True:
        est = search(lag)
        if est is None or not np.isfinite(est.peak_correlation) or est.peak_correlation < 0.3:
            log.warning("%s: no clock offset for %s (the signals do not correlate: no motion?)", lg.source or "log",
                        name)
            return None
        if not est.at_edge:
            return est
        if lag >= WIDEN * max_lag_s:
            log.warning("%s: no clock offset for %s: the best lag is at the edge of the searched +-%g s (widened "
                        "from +-%g s); give --offset %s=SECONDS or a larger --max-lag", lg.source or "log", name,
                        lag, max_lag_s, name)
            return None
        lag *= 2


def _refine(name: str, lg: Log, coarse: off.OffsetEstimate, fit, drift: bool,
            method: str) -> off.OffsetEstimate | None:
    """The least-squares fit from the coarse peak: without drift (the offset), and with drift.
    None, with a warning, when the fit refuses (``LagFit.refused``: e.g. the depth fit's lag scan
    never leaves its edge), as ``_coarse`` does for a coarse peak at the edge."""
    f = fit(coarse.offset_s, False)
    if f.refused is not None:
        log.warning("%s: no clock offset for %s: %s; give --offset %s=SECONDS", lg.source or "log", name,
                    f.refused, name)
        return None
    if not f.converged:
        log.warning("%s: the %s offset fit did not converge in %d iterations", lg.source or "log", name, f.iterations)
    est = off.OffsetEstimate(f.offset_s, f.std_s, None, method, f.n, coarse.peak_correlation)
    if drift:
        fd = fit(f.offset_s, True)
        if fd.refused is not None:
            log.warning("%s: no clock drift for %s: %s", lg.source or "log", name, fd.refused)
            return est
        est.drift_ppm, est.drift_std_ppm = fd.drift_ppm, fd.drift_std_ppm
        est.anchored_offset_s, est.anchored_std_s = fd.offset_s, fd.std_s
    return est


def _seconds(t_ns: np.ndarray, anchor: int) -> np.ndarray:
    return (np.asarray(t_ns, dtype=np.int64) - anchor).astype(np.float64) / NS


def _corrected(t_ns: np.ndarray, name: str, est: dict, given: dict, anchor: int) -> np.ndarray | None:
    """A stream's stamps on the reference clock [s from the anchor] by the given or estimated offset."""
    t = _seconds(t_ns, anchor)
    if name in given:
        return t + float(given[name])
    if name in est:
        e = est[name]
        if e.anchored_offset_s is not None and e.drift_ppm is not None and abs(e.drift_ppm) > 2 * e.drift_std_ppm:
            return t + e.anchored_offset_s + e.drift_ppm * 1e-6 * t
        return t + e.offset_s
    return None


def gps_continuity(t_ns: np.ndarray) -> float:
    """The fraction of the GPS record's span covered by runs of fixes without a gap (> 5 intervals, > 5 s)."""
    if len(t_ns) < 3:
        return 0.0
    dt = np.diff(t_ns).astype(np.float64) / NS
    gap = max(5 * float(np.median(dt)), 5.0)
    span = (t_ns[-1] - t_ns[0]) / NS
    return float(dt[dt <= gap].sum() / span) if span > 0 else 0.0


def _gps_offset(lg: Log, ref_t: np.ndarray, anchor: int, est: dict, given: dict, drift: bool,
                max_lag_s: float, reference: str) -> off.OffsetEstimate | None:
    """GPS: fix positions against the speed along the AHRS heading and pitch, on the IMU clock."""
    src = lg.source or "log"
    g = lg["gps"]
    if not {"lat", "lon"} <= set(g.columns) or len(g) < 30:
        return None
    cover = gps_continuity(g["t"].to_numpy())
    if cover < 0.5:
        log.warning("%s: no GPS clock offset: the fixes cover %.0f%% of their span (at the surface only?); a "
                    "continuous track is needed", src, 100 * cover)
        return None
    if "speed" not in lg or len(lg["speed"]) < 20:
        log.info("%s: no GPS clock offset: no speed stream for the dead-reckoned velocity", src)
        return None
    if "ahrs" not in lg or not {"heading", "pitch"} <= set(lg["ahrs"].columns):
        log.info("%s: no GPS clock offset: no AHRS heading for the dead-reckoned velocity", src)
        return None
    a = lg["ahrs"]
    ta = _corrected(a["t"].to_numpy(), "ahrs", est, given, anchor)
    if ta is None:
        log.info("%s: no GPS clock offset: the AHRS clock offset is unknown (give --offset ahrs=... or "
                 "estimate it)", src)
        return None
    sp = lg["speed"]
    ts = _corrected(sp["t"].to_numpy(), "speed", est, given, anchor)
    ts = _seconds(sp["t"].to_numpy(), anchor) if ts is None else ts
    tr = _seconds(ref_t, anchor)
    step = min(0.1, float(np.median(np.diff(tr))))
    lo, hi = max(ta[0], ts[0], tr[0]), min(ta[-1], ts[-1], tr[-1])
    if hi - lo < 60:
        return None
    grid = np.arange(lo, hi, step)
    psi = np.interp(grid, ta, np.unwrap(np.radians(a["heading"].to_numpy(dtype=float))))
    th = np.interp(grid, ta, np.radians(a["pitch"].to_numpy(dtype=float)))
    u = np.interp(grid, ts, sp["speed"].to_numpy(dtype=float)) * np.cos(th)
    v = np.stack([u * np.sin(psi), u * np.cos(psi)], -1)
    dr = lagfit.DeadReckoning(grid, v)
    lat, lon = np.radians(g["lat"].to_numpy(dtype=float)), np.radians(g["lon"].to_numpy(dtype=float))
    enu = earth.lla_difference_enu(lat, lon, np.zeros_like(lat), lat[0], lon[0], 0.0)[:, :2]
    tg_ns = g["t"].to_numpy()
    tg = _seconds(tg_ns, anchor)
    ok = np.isfinite(enu).all(axis=1)
    tg, enu, tg_ns = tg[ok], enu[ok], tg_ns[ok]
    # coarse: fix-derived velocity against the DR velocity
    dtg = np.diff(tg)
    okv = dtg > 0
    vg = np.diff(enu, axis=0)[okv] / dtg[okv, None]
    mid = ((tg_ns[1:] + tg_ns[:-1]) // 2)[okv]
    grid_ns = anchor + np.round(grid * NS).astype(np.int64)
    dtv = max(float(np.median(dtg)), step)
    coarse = _coarse("gps", lg, max_lag_s, lambda L: off.estimate_offset(
        grid_ns, v, mid, vg, _step(dtv), L, highpass_s=120.0, method="gps"))
    if coarse is None:
        return None
    return _refine("gps", lg, coarse, lambda o0, d: lagfit.fit_gps(dr, tg, enu, o0, d), drift,
                   f"track: gps fixes vs speed x ahrs heading on the {reference} clock (least squares)")


def estimate_offsets(lg: Log, reference: str = "imu", drift: bool = False, max_lag_s: float = 5.0,
                     given: dict[str, float] | None = None, progress=None) -> dict:
    """Clock offsets against the IMU: ahrs (attitude), mag (field direction), gps (track), depth
    (vertical motion). Streams in ``given`` are not estimated (their offsets serve the others).
    ``progress(fraction)``, when given, is called as each of the four is done."""
    tick = (lambda k: progress(k / 4)) if progress is not None else (lambda k: None)
    if reference not in lg:
        raise InputError(f"{lg.source}: reference stream {reference!r} not in the log")
    given = dict(given or {})
    ref = lg[reference]
    out: dict[str, off.OffsetEstimate] = {}
    if not {"gyro_x", "gyro_z", "accel_x"} <= set(ref.columns):
        return out
    t_ref = ref["t"].to_numpy()
    anchor = int(t_ref[0])
    tr = _seconds(t_ref, anchor)
    gyro = ref[["gyro_x", "gyro_y", "gyro_z"]].to_numpy(dtype=float)
    dt_ref = float(np.median(np.diff(t_ref))) / NS
    if ("ahrs" not in given and "ahrs" in lg and len(lg["ahrs"]) >= 20
            and {"qw", "qx", "qy", "qz"} <= set(lg["ahrs"].columns)):
        # coarse: the AHRS attitude differentiated into body rates against the gyro; then the
        # attitude itself against the gyro-integrated one
        a = lg["ahrs"]
        ta_ns = a["t"].to_numpy()
        qa = a[["qw", "qx", "qy", "qz"]].to_numpy(dtype=float)
        tm, w = off.body_rates_from_quaternions(ta_ns, qa)
        dt = max(float(np.median(np.diff(tm))) / NS, dt_ref)
        coarse = _coarse("ahrs", lg, max_lag_s, lambda L: off.estimate_offset(
            t_ref, gyro, tm, w, _step(dt), L, method="ahrs"))
        if coarse is not None:
            C_a = frames.quat_to_dcm(qa)
            e = _refine("ahrs", lg, coarse,
                        lambda o0, d: lagfit.fit_ahrs(tr, gyro, _seconds(ta_ns, anchor), C_a, o0, d),
                        drift, f"attitude: ahrs orientation vs {reference} gyro integration (least squares)")
            if e is not None:
                out["ahrs"] = e
    tick(1)
    if "mag" not in given and "mag" in lg and len(lg["mag"]) >= 20:
        # coarse: the field turns in the body frame as dm/dt = -omega x m: the gyro predicts the
        # magnetometer's rate of change (a constant hard iron has no rate); iterated to a fixed
        # point, as the prediction uses the field itself on the stream's clock
        mg = lg["mag"]
        tmg = mg["t"].to_numpy()
        m = mg[["mag_x", "mag_y", "mag_z"]].to_numpy(dtype=float)
        dtm = np.diff(tmg).astype(np.float64) / NS
        okm = dtm > 0
        mid = ((tmg[1:].astype(np.float64) + tmg[:-1]) / 2).astype(np.int64)[okm]
        dm = (np.diff(m, axis=0)[okm] / dtm[okm, None])
        m_c = m - _sphere_centre(m)
        dt = max(float(np.median(dtm[okm])), dt_ref)

        def search(L):
            e, shift = None, 0.0
            for _ in range(4):
                tq = t_ref.astype(np.float64) - shift * NS
                m_at_ref = np.stack([np.interp(tq, tmg.astype(np.float64), m_c[:, i]) for i in range(3)], -1)
                e = off.estimate_offset(t_ref, -np.cross(gyro, m_at_ref), mid, dm, _step(dt), L, method="mag")
                if e is None or abs(e.offset_s - shift) < 1e-4:
                    break
                shift = e.offset_s
            return e

        coarse = _coarse("mag", lg, max_lag_s, search)
        if coarse is not None:
            e = _refine("mag", lg, coarse,
                        lambda o0, d: lagfit.fit_mag(tr, gyro, _seconds(tmg, anchor), m, o0, d), drift,
                        f"field direction: mag vs {reference} gyro integration (least squares)")
            if e is not None:
                out["mag"] = e
    tick(2)
    if "gps" not in given and "gps" in lg:
        e = _gps_offset(lg, t_ref, anchor, out, given, drift, max_lag_s, reference)
        if e is not None:
            out["gps"] = e
    tick(3)
    if "depth" not in given and "depth" in lg and "speed" in lg and len(lg["depth"]) >= 20 and len(lg["speed"]) >= 20:
        # vertical motion: the through-water speed along the IMU's own pitch (eq. 15's up
        # component) against the depth rate; slow signals, so a long high-pass
        acc = ref[["accel_x", "accel_y", "accel_z"]].to_numpy()
        k = max(1, int(round(1.0 / dt_ref)))
        f = np.stack([_smooth(acc[:, i], k) for i in range(3)], -1)
        pitch, _ = frames.level_from_specific_force(f)
        sp = lg["speed"]
        u = np.interp(t_ref, sp["t"].to_numpy(), sp["speed"].to_numpy(dtype=float))
        w = u * np.sin(pitch)
        dp = lg["depth"]
        td = dp["t"].to_numpy()
        dtd = np.diff(td).astype(np.float64) / NS
        okd = dtd > 0
        mid = ((td[1:].astype(np.float64) + td[:-1]) / 2).astype(np.int64)[okd]
        climb = -np.diff(dp["depth"].to_numpy(dtype=float))[okd] / dtd[okd]
        dt = max(float(np.median(dtd[okd])), dt_ref)
        # the same 10 s smoothing on both sides (no relative lag): the depth rate is noisy
        sm = 10.0
        w_s = _smooth(w, max(1, int(round(sm / dt_ref))))
        c_s = _smooth(climb, max(1, int(round(sm / dt))))
        coarse = _coarse("depth", lg, max_lag_s, lambda L: off.estimate_offset(
            t_ref, w_s, mid, c_s, _step(dt), L, drift=drift, highpass_s=600.0, anchor_ns=anchor,
            method="depth"))
        if coarse is not None:
            vt = lagfit.VerticalTrack(tr, u, pitch)
            e = _refine("depth", lg, coarse, lambda o0, d: lagfit.fit_depth(
                vt, _seconds(td, anchor), dp["depth"].to_numpy(dtype=float), o0, d), drift,
                f"vertical motion: depth vs speed x {reference} pitch integrated (least squares)")
            if e is not None:
                out["depth"] = e
    tick(4)
    return out


def align(lg: Log, reference: str = "imu", offsets: dict[str, float] | None = None,
          estimate: bool = False, drift: bool = False, max_gap_s: float = 2.0,
          interpolate: tuple[str, ...] = (), gap_factor: float = 3.0, max_lag_s: float = 5.0,
          progress=None) -> AlignResult:
    """Every stream on the reference stream's clock.

    Parameters
    ----------
    reference : the stream whose clock and epochs the others follow
    offsets : {stream: seconds added to its stamps} given by the user
    estimate : estimate the offsets of ahrs, mag, gps and depth (given ones win, and serve the others)
    drift : also estimate a linear drift (ppm) and apply it where significant, with the offset at
        the reference's first stamp from the same fit: ``t' = t + offset + drift 1e-6 (t - t_ref[0])``
    max_gap_s : never interpolate across a longer gap
    max_lag_s : the offsets searched [s] (widened up to 4x while the best is at the edge)
    interpolate : streams to resample onto the reference epochs ("all" for every
        non-event stream); the others keep their own (corrected) times, tagged with
        the reference epoch they fall in (column ``epoch``)
    progress : called with the fraction done (0-1) as the streams are cleaned, the offsets
        estimated and the streams put on the reference clock
    """
    report = progress if progress is not None else (lambda f: None)
    # the shares of the work, measured on the Husky bag with --estimate-offsets
    clean_w, est_w = (0.1, 0.7) if estimate else (0.4, 0.0)
    if reference not in lg or len(lg[reference]) == 0:
        if "imu" not in lg and reference == "imu" and lg.streams:
            # a log without an IMU: the vehicle's attitude record (what a dead reckoning runs on), else
            # its densest measured stream (never the simulator's truth)
            measured = [n for n in lg.streams if n not in ("truth", "imu_clean", "mag_clean")] or list(lg.streams)
            reference = "ahrs" if "ahrs" in lg and len(lg["ahrs"]) else max(measured, key=lambda n: len(lg[n]))
            log.warning("%s: no imu stream; aligning on %s", lg.source, reference)
    lg.require([reference], "align")
    offsets = dict(offsets or {})
    cleaned, reports = {}, {}
    for i, (name, df) in enumerate(lg.streams.items()):
        cleaned[name], reports[name] = clean_stream(df, gap_factor)
        report(clean_w * (i + 1) / len(lg.streams))
        r = reports[name]
        if r["non_monotonic"] or r["duplicates_exact"] or r["duplicates_conflicting"]:
            log.info("%s: %d out of order, %d duplicate and %d conflicting stamps fixed", name, r["non_monotonic"],
                     r["duplicates_exact"], r["duplicates_conflicting"])
    work = Log(streams=cleaned, meta=dict(lg.meta), stream_meta={k: dict(v) for k, v in lg.stream_meta.items()},
               source=lg.source)
    est: dict[str, off.OffsetEstimate] = {}
    if estimate:
        est = estimate_offsets(work, reference, drift, max_lag_s, given=offsets,
                               progress=lambda f: report(clean_w + est_w * f))
    applied, stds, drifts, drift_std = {}, {}, {}, {}
    for name in work.streams:
        if name == reference:
            continue
        if name in offsets:
            applied[name] = float(offsets[name])
            stds[name] = 0.0
        elif name in est:
            e = est[name]
            applied[name], stds[name] = e.offset_s, e.std_s
            if e.drift_ppm is not None:
                drift_std[name] = e.drift_std_ppm
                if abs(e.drift_ppm) > 2 * e.drift_std_ppm:  # applied only where the data show it
                    # the drift and the offset at the anchor (the reference's first stamp) of one fit
                    drifts[name] = e.drift_ppm
                    applied[name], stds[name] = e.anchored_offset_s, e.anchored_std_s
                else:
                    log.info("%s: drift %.0f +- %.0f ppm is not significant; not applied", name, e.drift_ppm,
                             e.drift_std_ppm)
    t_ref = work[reference]["t"].to_numpy()
    t_start = int(t_ref[0])
    out = Log(meta=dict(lg.meta), stream_meta={k: dict(v) for k, v in lg.stream_meta.items()}, source=lg.source)
    out.add(reference, work[reference])
    missing = {}
    interp = set(interpolate)
    if "all" in interp:
        interp = {n for n in work.streams if n not in EVENT_STREAMS and n != reference}
    for i, (name, df) in enumerate(work.streams.items()):
        report(clean_w + est_w + (1 - clean_w - est_w) * i / len(work.streams))
        if name == reference:
            continue
        df = df.copy()
        shift = applied.get(name, 0.0)
        t = df["t"].to_numpy()
        if shift or name in drifts:
            corr = shift * NS + drifts.get(name, 0.0) * 1e-6 * (t - t_start).astype(np.float64)
            df["t"] = t + np.round(corr).astype(np.int64)
        if name in interp:
            rs, n_missing = resample(df, t_ref, max_gap_s)
            missing[name] = n_missing
            out.add(name, rs)
        else:
            df["epoch"] = tag_epochs(df["t"].to_numpy(), t_ref)
            out.add(name, df)
    clocks = {name: off.two_clock_offset(df["t"].to_numpy(), df["t_instrument"].to_numpy())
              for name, df in work.streams.items() if "t_instrument" in df.columns and len(df) > 10}
    summary = {
        "reference": reference,
        "instrument_clocks": clocks,
        "offsets_s": applied,
        "offset_std_s": stds,
        "drift_ppm": drifts,
        "drift_std_ppm": drift_std,
        "drift_anchor_t": t_start,
        "offset_methods": {k: v.method for k, v in est.items()},
        "gaps": {k: r["gaps"] for k, r in reports.items()},
        "dropped_duplicates": {k: r["duplicates_exact"] + r["duplicates_conflicting"] for k, r in reports.items()},
        "non_monotonic": {k: r["non_monotonic"] for k, r in reports.items()},
        "rate_hz": {k: r["rate_hz"] for k, r in reports.items()},
        "jitter_s": {k: r["jitter_s"] for k, r in reports.items()},
        "missing_epochs": missing,
        "interpolated": sorted(interp & set(work.streams)),
        "max_gap_s": max_gap_s,
    }
    out.meta["align"] = json.dumps(summary)
    report(1.0)
    return AlignResult(out, summary)
