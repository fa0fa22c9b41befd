"""``align`` as a library call: clean, estimate and apply clock offsets, resample, tag."""

from __future__ import annotations

import json
import logging
from dataclasses import dataclass, field

import numpy as np

from gins import frames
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


def _keep(out: dict, name: str, est, lg: Log) -> None:
    if est is None or not np.isfinite(est.peak_correlation) or est.peak_correlation < 0.3:
        log.warning("%s: no clock offset for %s (the signals do not correlate: no motion?)", lg.source or "log", name)
        return
    out[name] = est


def estimate_offsets(lg: Log, reference: str = "imu", drift: bool = False, max_lag_s: float = 5.0) -> dict:
    """Clock offsets against the IMU: ahrs (body rates), mag (field rate), depth (vertical motion)."""
    if reference not in lg:
        raise InputError(f"{lg.source}: reference stream {reference!r} not in the log")
    ref = lg[reference]
    out: dict[str, off.OffsetEstimate] = {}
    if not {"gyro_x", "gyro_z", "accel_x"} <= set(ref.columns):
        return out
    t_ref = ref["t"].to_numpy()
    gyro = ref[["gyro_x", "gyro_y", "gyro_z"]].to_numpy()
    dt_ref = float(np.median(np.diff(t_ref))) / NS
    if "ahrs" in lg and len(lg["ahrs"]) >= 20 and {"qw", "qx", "qy", "qz"} <= set(lg["ahrs"].columns):
        # the AHRS attitude differentiated into body rates, against the gyro: all three axes
        a = lg["ahrs"]
        tm, w = off.body_rates_from_quaternions(a["t"].to_numpy(), a[["qw", "qx", "qy", "qz"]].to_numpy())
        dt = max(float(np.median(np.diff(tm))) / NS, dt_ref)
        est = off.estimate_offset(t_ref, gyro, tm, w, _step(dt), max_lag_s, drift=drift,
                                  method=f"body rates: {reference} gyro vs differentiated ahrs attitude")
        _keep(out, "ahrs", est, lg)
    if "mag" in lg and len(lg["mag"]) >= 20:
        # the field turns in the body frame as dm/dt = -omega x m: the gyro predicts the
        # magnetometer's rate of change, hard iron and all (a constant offset has no rate)
        mg = lg["mag"]
        tmg = mg["t"].to_numpy()
        m = mg[["mag_x", "mag_y", "mag_z"]].to_numpy(dtype=float)
        dtm = np.diff(tmg).astype(np.float64) / NS
        okm = dtm > 0
        mid = ((tmg[1:].astype(np.float64) + tmg[:-1]) / 2).astype(np.int64)[okm]
        dm = (np.diff(m, axis=0)[okm] / dtm[okm, None])
        m_c = m - _sphere_centre(m)
        dt = max(float(np.median(dtm[okm])), dt_ref)
        # the prediction uses the field itself, on the stream's clock: iterate to a fixed point
        est, shift = None, 0.0
        for _ in range(4):
            tq = t_ref.astype(np.float64) - shift * NS
            m_at_ref = np.stack([np.interp(tq, tmg.astype(np.float64), m_c[:, i]) for i in range(3)], -1)
            pred = -np.cross(gyro, m_at_ref)
            est = off.estimate_offset(t_ref, pred, mid, dm, _step(dt), max_lag_s, drift=drift,
                                      method=f"field rate: {reference} gyro x mag vs differentiated mag")
            if est is None or abs(est.offset_s - shift) < 1e-4:
                break
            shift = est.offset_s
        _keep(out, "mag", est, lg)
    if "depth" in lg and "speed" in lg and len(lg["depth"]) >= 20 and len(lg["speed"]) >= 20:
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
        est = off.estimate_offset(t_ref, w_s, mid, c_s, _step(dt), max_lag_s, drift=drift, highpass_s=600.0,
                                  method=f"vertical motion: speed x {reference} pitch vs depth rate")
        _keep(out, "depth", est, lg)
    return out


def align(lg: Log, reference: str = "imu", offsets: dict[str, float] | None = None,
          estimate: bool = False, drift: bool = False, max_gap_s: float = 2.0,
          interpolate: tuple[str, ...] = (), gap_factor: float = 3.0) -> AlignResult:
    """Every stream on the reference stream's clock.

    Parameters
    ----------
    reference : the stream whose clock and epochs the others follow
    offsets : {stream: seconds added to its stamps} given by the user
    estimate : estimate the offsets of ahrs and mag by cross-correlation (given ones win)
    drift : also estimate a linear drift (ppm) and apply it
    max_gap_s : never interpolate across a longer gap
    interpolate : streams to resample onto the reference epochs ("all" for every
        non-event stream); the others keep their own (corrected) times, tagged with
        the reference epoch they fall in (column ``epoch``)
    """
    if reference not in lg or len(lg[reference]) == 0:
        if "imu" not in lg and reference == "imu" and lg.streams:
            reference = max(lg.streams, key=lambda n: len(lg[n]))  # a log without an IMU: its densest stream
            log.warning("%s: no imu stream; aligning on %s", lg.source, reference)
    lg.require([reference], "align")
    offsets = dict(offsets or {})
    cleaned, reports = {}, {}
    for name, df in lg.streams.items():
        cleaned[name], reports[name] = clean_stream(df, gap_factor)
        r = reports[name]
        if r["non_monotonic"] or r["duplicates_exact"] or r["duplicates_conflicting"]:
            log.info("%s: %d out of order, %d duplicate and %d conflicting stamps fixed", name, r["non_monotonic"],
                     r["duplicates_exact"], r["duplicates_conflicting"])
    work = Log(streams=cleaned, meta=dict(lg.meta), stream_meta={k: dict(v) for k, v in lg.stream_meta.items()},
               source=lg.source)
    est: dict[str, off.OffsetEstimate] = {}
    if estimate:
        est = estimate_offsets(work, reference, drift)
    applied, stds, drifts, drift_std = {}, {}, {}, {}
    for name in work.streams:
        if name == reference:
            continue
        if name in offsets:
            applied[name] = float(offsets[name])
            stds[name] = 0.0
        elif name in est:
            applied[name] = est[name].offset_s
            stds[name] = est[name].std_s
            e = est[name]
            if e.drift_ppm is not None:
                drift_std[name] = e.drift_std_ppm
                if abs(e.drift_ppm) > 2 * e.drift_std_ppm:  # applied only where the data show it
                    drifts[name] = e.drift_ppm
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
    for name, df in work.streams.items():
        if name == reference:
            continue
        df = df.copy()
        shift = applied.get(name, 0.0)
        t = df["t"].to_numpy()
        tt = t.astype(np.float64)
        if name in drifts:
            tt = tt + drifts[name] * 1e-6 * (tt - t_start)
        df["t"] = np.round(tt + shift * NS).astype(np.int64) if (shift or name in drifts) else t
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
    return AlignResult(out, summary)
