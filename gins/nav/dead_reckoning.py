"""The dead-reckoning navigator (``--filter dr``) for gliders without an IMU: the library API.

A Seaglider or a Slocum logs its heading, pitch and roll every few seconds, its depth, GPS fixes at
the surface and (or not) a speed through the water. The filter (``gins.nav.dr_engine``, process
model ``gins.nav.process.dr``) carries the position, the ocean current and, by default, the speed
scale factor, the heading bias and the surface drift; the fixes update it; the RTS smoother gives
the track between fixes and each dive's depth-averaged current with an honest uncertainty.

>>> from gins.io.importers.seaglider import read_dive
>>> res = run_dr(read_dive("p1670096.nc"), {}, DrOptions(surface_drift="none"))
>>> res.dives[["dive", "dac_e", "dac_e_std", "dac_n", "dac_n_std"]]
"""

from __future__ import annotations

import logging
from dataclasses import dataclass, field

import numpy as np
import pandas as pd

from gins import frames, kernels
from gins.errors import InputError
from gins.io.streams import Log
from gins.nav import dives as dive_table
from gins.nav import dr_engine
from gins.nav.diagnostics import chi2_ppf
from gins.nav.filters import NavResult, _declination, _touch_matrix
from gins.nav.fixes import held_out, valid_fixes
from gins.nav.measurements import REGISTRY
from gins.nav.measurements.base import MP_SIZE
from gins.nav.measurements.gps import CODE as GPS_CODE
from gins.nav.measurements.gps import DEFAULT_STD as _GPS_STD
from gins.nav.measurements.gps import GpsPosition
from gins.nav.process import dr
from gins.nav.smoother import rts_backward
from gins.nav.state import StateLayout, dr_layout
from gins.units import DEG, NS

log = logging.getLogger(__name__)

SURFACE_DRIFT_MODES = ("model", "none")

# documented defaults of the [aiding] keys the dead reckoning reads
ATTITUDE_STD_DEG = 0.5       # deg: a glider's pitch and roll sensor (the std of the pitch/roll columns)
SPEED_STD = 0.02             # m/s per sample, a speed log or flight model's random part
SPEED_SCALE_STD = 0.05       # the flight model's or log's scale error (the systematic part)
SPEED_SCALE_RW = 1e-6        # 1/sqrt(s)
HEADING_BIAS_STD_DEG = 1.0   # a compass's systematic error (deviation left after calibration)
HEADING_BIAS_RW_DEG = 1e-3   # deg/sqrt(s)
CURRENT_STD = 0.3            # m/s
CURRENT_RW = 1e-4            # m/s/sqrt(s)
SURFACE_DRIFT_STD = 0.5      # m/s
SURFACE_DRIFT_RW = 1e-3      # m/s/sqrt(s)
DEPTH_STD = 0.05             # m
INIT_POS_STD = 1e4           # m: about the first fix (which pins it, or, after the start, the smoother)
UNKNOWN_SPEED_FRACTION = 0.5  # an underwater sample without a speed: half its neighbours' (a stalled glider
UNKNOWN_SPEED_STD = 0.5       # has none, one through an inflection most of it), +- half of the neighbours'
DEFAULT_SPEED = 0.25          # m/s: a glider's typical speed, when no sample has one


@dataclass
class DrOptions:
    """Settings of the dead-reckoning filter; the defaults are what a glider mission needs."""

    surface_drift: str = "model"        # model: a surface-drift state pinned by the surface fixes;
                                        # none: one current from the last fix before a dive to the first after
    speed_scale: bool = True            # SPEED_SCALE block (the flight model's scale error widens the DAC std)
    heading_bias: bool = True           # HEADING_BIAS block (the compass's systematic error)
    holdout: tuple[tuple[float, float], ...] = ()
    declination_deg: float | None = None
    init_lat: float | None = None
    init_lon: float | None = None
    heading_std_deg: float | None = None
    speed_std: float | None = None
    gate_probability: float = 0.9999
    recover_after: int = 10
    smooth: bool = True
    speed_source: str = "auto"          # auto: the log's speed stream, else our flight model; model: ours
    gps: str = "aid"                    # aid (auto is aid: a dead reckoning needs its fixes); reference: the first only


@dataclass
class Inputs:
    """The filter's input samples on its epochs, and what they came from."""

    t_ns: np.ndarray
    u: np.ndarray                 # (n, dr.N_U)
    depth: np.ndarray             # m
    pitch: np.ndarray             # deg
    roll: np.ndarray              # deg
    speed_tw: np.ndarray          # m/s through the water along the path (NaN: unknown)
    underwater: np.ndarray        # bool
    heading_source: str
    speed_source: str
    notes: list[str] = field(default_factory=list)
    heading_meta: dict = field(default_factory=dict)
    attitude_std_deg: tuple[float, float] = (0.5, 0.5)   # pitch, roll: the vehicle's attitude sensor


def gps_default_std() -> float:
    """A fix's horizontal std per axis [m] when neither the fix nor the profile gives one."""
    return _GPS_STD


def _aid(prof: dict, key: str, default: float) -> float:
    return float(prof.get("aiding", {}).get(key, default))


def heading_bias_std_deg(prof: dict) -> float:
    """The compass's systematic error prior [deg]: ``[aiding] heading_bias_std_deg`` (the whole of
    it); else ``HEADING_BIAS_STD_DEG`` (the deviation a calibration leaves) with, in quadrature, what
    no calibration sees: ``[aiding] declination_std_deg`` and ``[mag] mount_yaw_std_deg`` (both 0 by
    default), as the INS's prior has them (``gins.nav.aiding.heading_bias_std``)."""
    if "heading_bias_std_deg" in prof.get("aiding", {}):
        return _aid(prof, "heading_bias_std_deg", HEADING_BIAS_STD_DEG)
    return float(np.sqrt(HEADING_BIAS_STD_DEG**2 + _aid(prof, "declination_std_deg", 0.0) ** 2
                         + float(prof.get("mag", {}).get("mount_yaw_std_deg", 0.0)) ** 2))


def _interp_angle(t, tr, rad):
    return frames.wrap_pi(np.interp(t, tr, np.unwrap(rad)))


def _run_lengths(mask: np.ndarray) -> np.ndarray:
    """For each True of mask, the length of the run of consecutive Trues it is in (0 elsewhere)."""
    m = np.concatenate([[False], mask, [False]]).astype(np.int8)
    edges = np.flatnonzero(np.diff(m))
    out = np.zeros(len(mask))
    for a, b in zip(edges[::2], edges[1::2], strict=True):
        out[a:b] = b - a
    return out


def _interp_nan(t, tr, v):
    """v (at tr) at t, linear between valid samples, NaN where the nearest sample is NaN."""
    ok = np.isfinite(v)
    if not ok.any():
        return np.full(len(t), np.nan)
    out = np.interp(t, tr[ok], v[ok])
    i = np.clip(np.searchsorted(tr, t), 1, len(tr) - 1)
    nearest = np.where(np.abs(tr[i - 1] - t) <= np.abs(tr[i] - t), i - 1, i)
    return np.where(ok[nearest], out, np.nan)


def _heading(lg: Log, prof: dict, decl: float, opts: DrOptions):
    """(t [ns], true heading [rad], its variance [rad^2], the HeadingSource): the calibrated
    magnetometer when the log has one (the profile's calibration if it fits the sensor, else one
    made from the mission itself), else the vehicle's compass (``gins.nav.heading_source``)."""
    from gins.nav.heading_source import heading_for_dr

    hs = heading_for_dr(lg, prof, decl, heading_std_deg=opts.heading_std_deg)
    return hs.t, frames.wrap_pi(hs.heading), hs.std**2, hs


def _flight_model_speed(lg: Log, prof: dict, notes: list[str]):
    """(t [ns], speed along the path, glide angle [deg], per-sample std, source) from our flight model
    on the depth samples (the depth rate and the pitch): for a log without a speed stream."""
    from gins.nav.flight_model import flight_params, flight_speed

    dp, a = lg["depth"], lg["ahrs"]
    t = dp["t"].to_numpy()
    d = dp["depth"].to_numpy(dtype=float)
    ok = np.isfinite(d)
    t, d = t[ok], d[ok]
    pitch = np.interp(t, a["t"].to_numpy(), a["pitch"].to_numpy(dtype=float))
    prm = flight_params(lg.meta, prof.get("flight"))
    fs = flight_speed((t - t[0]) / NS, d, pitch, prm)
    known = np.isfinite(fs.speed)
    notes.append(f"speed through the water from the flight model ({fs.source or prm.source}): known at "
                 f"{known.mean():.0%} of the depth samples")
    # the depth-rate part is the per-sample noise; the angle part is systematic over a dive (the
    # speed-scale state carries it)
    return t, fs.speed, fs.glide_angle, fs.speed_std_w, f"flight model ({fs.source or prm.source})"


def _speed(lg: Log, prof: dict, t, pitch_deg, underwater, opts: DrOptions, notes: list[str]):
    """(speed through the water along the path, horizontal speed, its variance, source) at t [ns].

    From the log's ``speed`` stream (horizontal: times the cosine of its ``glide_angle`` when given,
    else of pitch minus the angle of attack), else from our flight model (``gins.nav.flight_model``).
    Underwater samples without a speed are not a confident zero, nor a confident anything: half their
    neighbours' speed, +- half of it (a stalled glider has none, one through an inflection most of
    it), one error over each stretch of such samples."""
    std = opts.speed_std if opts.speed_std is not None else _aid(prof, "speed_std", SPEED_STD)
    var = np.full(len(t), std**2)
    logged = "speed" in lg and len(lg["speed"]) and np.isfinite(lg["speed"]["speed"].to_numpy(dtype=float)).any()
    if "speed" in lg and len(lg["speed"]) and not logged:
        notes.append("the speed stream has no valid value: the flight model is used")
    if logged and opts.speed_source != "model":
        sp = lg["speed"]
        ts = sp["t"].to_numpy()
        v = _interp_nan(t, ts, np.abs(sp["speed"].to_numpy(dtype=float)))
        glide = (_interp_nan(t, ts, sp["glide_angle"].to_numpy(dtype=float)) if "glide_angle" in sp.columns
                 else np.full(len(t), np.nan))
        source = lg.stream_meta.get("speed", {}).get("source", "the log's speed stream")
    else:
        ts, v_s, g_s, std_s, source = _flight_model_speed(lg, prof, notes)
        v = _interp_nan(t, ts, v_s)
        glide = _interp_nan(t, ts, g_s)
        model_std = _interp_nan(t, ts, std_s)
        var = np.where(np.isfinite(model_std), model_std**2, var)
    from gins.nav.flight_model import fixed_aoa

    aoa = float(prof.get("flight", {}).get("aoa_deg", lg.meta.get("flight.aoa_deg", 0.0)))
    glide = np.where(np.isfinite(glide), glide, pitch_deg - fixed_aoa(pitch_deg, aoa))  # steeper than the nose
    horiz = v * np.cos(np.radians(glide))
    unknown = underwater & ~np.isfinite(horiz)
    if unknown.any():
        known = np.isfinite(horiz) & underwater
        near = np.interp(t, t[known], horiz[known]) if known.any() else np.full(len(t), DEFAULT_SPEED)
        fill = UNKNOWN_SPEED_FRACTION * near
        horiz = np.where(unknown, fill, horiz)
        # the fill's error is one error over a stretch of unknown samples, not a new one at each:
        # each sample's variance times the stretch's length gives the stretch's sum its variance
        var = np.where(unknown, _run_lengths(unknown) * (UNKNOWN_SPEED_STD * near) ** 2 + var, var)
        v = np.where(unknown, fill / np.maximum(np.cos(np.radians(glide)), 0.1), v)
        notes.append(f"{int(unknown.sum())} underwater samples without a speed (stall, inflection, rejected): "
                     f"{UNKNOWN_SPEED_FRACTION:g} x their neighbours' speed, +- {UNKNOWN_SPEED_STD:g} x it")
    horiz = np.where(underwater, horiz, 0.0)  # at the surface the vehicle does not fly
    var = np.where(underwater, var, 0.0)
    return np.where(underwater, v, 0.0), horiz, var, source


SURFACE_M = 0.2  # m: shallower than this the vehicle is at the surface even with a speed logged (waves, sensor noise)


def _logged_speed(lg: Log, t) -> np.ndarray:
    if "speed" not in lg or not len(lg["speed"]):
        return np.full(len(t), np.nan)
    sp = lg["speed"]
    return _interp_nan(t, sp["t"].to_numpy(), np.abs(sp["speed"].to_numpy(dtype=float)))


def flying(depth: np.ndarray, speed: np.ndarray) -> np.ndarray:
    """Whether the vehicle flies through the water (else it is at the surface, drifting): deeper than
    ``dives.UNDER_M``, or deeper than ``SURFACE_M`` with a positive speed logged (just under the
    surface on the way down or up)."""
    with np.errstate(invalid="ignore"):
        return (depth > dive_table.UNDER_M) | ((depth > SURFACE_M) & (speed > 0))


def _span(t_fix: np.ndarray, t_in: np.ndarray) -> tuple[int, int]:
    """The span the filter runs over [ns]: the attitude record and the fixes, whichever reach
    further (a fix before the record: the surface drift before the dive; none before or after a
    dive: the smoother carries the position to where there is no fix)."""
    if not len(t_fix):
        return int(t_in[0]), int(t_in[-1])
    return int(min(t_in[0], t_fix[0])), int(max(t_in[-1], t_fix[-1]))


def _in_dive_windows(t: np.ndarray, dvs) -> np.ndarray:
    """Epochs that open an interval inside a dive's window, from its last fix before going under
    (included) to its first fix after (excluded: the interval after it is at the surface)."""
    inside = np.zeros(len(t), dtype=bool)
    for d in dvs:
        inside |= (t >= d.t_start) & (t < d.t_end)
    return inside


def build_inputs(lg: Log, prof: dict, decl: float, t_fix: np.ndarray, dvs, opts: DrOptions) -> Inputs:
    """The epochs (the attitude samples and the fixes inside the window) and the inputs on them."""
    th, psi, var_h, hs = _heading(lg, prof, decl, opts)
    a = lg["ahrs"]
    t0, t1 = _span(t_fix, th)
    t = np.unique(np.concatenate([[t0, t1], th, t_fix]))
    dp = lg["depth"]
    td, d = dp["t"].to_numpy(), dp["depth"].to_numpy(dtype=float)
    ok = np.isfinite(d)
    depth = np.interp(t, td[ok], d[ok], left=0.0, right=0.0)  # before/after the record: at the surface
    depth = np.where((t < td[ok][0]) | (t > td[ok][-1]), 0.0, depth)
    pitch = np.interp(t, a["t"].to_numpy(), a["pitch"].to_numpy(dtype=float))
    roll = np.interp(t, a["t"].to_numpy(), a["roll"].to_numpy(dtype=float))
    notes: list[str] = []
    underwater = flying(depth, _logged_speed(lg, t))
    v_tw, horiz, var_s, s_src = _speed(lg, prof, t, pitch, underwater, opts, notes)
    u = np.zeros((len(t), dr.N_U))
    u[:, dr.U_HEADING] = _interp_angle(t, th, psi)
    u[:, dr.U_SPEED] = horiz
    u[:, dr.U_HEADING_VAR] = var_h
    u[:, dr.U_SPEED_VAR] = var_s
    # at the surface the vehicle drifts; with --surface-drift none only outside the dives' windows
    # (inside, from the last fix before going under to the first fix after, the current moves it)
    drifting = ~underwater if opts.surface_drift == "model" else ~underwater & ~_in_dive_windows(t, dvs)
    u[:, dr.U_SURFACE] = drifting
    u[:, dr.U_HEIGHT] = -depth
    att_std = (_aid(prof, "pitch_std_deg", ATTITUDE_STD_DEG), _aid(prof, "roll_std_deg", ATTITUDE_STD_DEG))
    return Inputs(t, u, depth, pitch, roll, v_tw, underwater, hs.source, s_src, hs.notes + notes, hs.metadata(),
                  att_std)


def _layout(opts: DrOptions) -> StateLayout:
    extra = (("SPEED_SCALE",) if opts.speed_scale else ()) + (("HEADING_BIAS",) if opts.heading_bias else ())
    return dr_layout(extra + ("SURFACE_DRIFT",))


def _prior_and_noise(lay: StateLayout, prof: dict, pos_std: float, depth_std: float):
    n = lay.n_err
    P0 = np.zeros((n, n))
    q = np.zeros(n)
    e = lay.e
    P0[e("POS"), e("POS")] = np.diag([pos_std**2, pos_std**2, depth_std**2])
    P0[e("CURRENT"), e("CURRENT")] = np.eye(2) * _aid(prof, "current_std", CURRENT_STD) ** 2
    q[e("CURRENT")] = _aid(prof, "current_rw", CURRENT_RW) ** 2
    if lay.has("SPEED_SCALE"):
        P0[e("SPEED_SCALE"), e("SPEED_SCALE")] = _aid(prof, "speed_scale_std", SPEED_SCALE_STD) ** 2
        q[e("SPEED_SCALE")] = _aid(prof, "speed_scale_rw", SPEED_SCALE_RW) ** 2
    if lay.has("HEADING_BIAS"):
        P0[e("HEADING_BIAS"), e("HEADING_BIAS")] = (heading_bias_std_deg(prof) * DEG) ** 2
        q[e("HEADING_BIAS")] = (_aid(prof, "heading_bias_rw_deg", HEADING_BIAS_RW_DEG) * DEG) ** 2
    if lay.has("SURFACE_DRIFT"):
        P0[e("SURFACE_DRIFT"), e("SURFACE_DRIFT")] = np.eye(2) * _aid(prof, "surface_drift_std", SURFACE_DRIFT_STD) ** 2
        q[e("SURFACE_DRIFT")] = _aid(prof, "surface_drift_rw", SURFACE_DRIFT_RW) ** 2
    return P0, q


class _Fixes:
    """What the GPS measurement model reads: the fixes that aid and the profile's [aiding]."""

    def __init__(self, fixes: pd.DataFrame, prof: dict):
        self._f, self.aid = fixes, prof.get("aiding", {})

    def gps_aiding_fixes(self):
        return self._f


def _check(lg: Log) -> None:
    lg.require(["ahrs", "depth"], "the dr filter")
    for col in ("heading", "pitch", "roll"):
        if col not in lg["ahrs"].columns:
            raise InputError(f"{lg.source}: ahrs stream lacks {col}")
    if len(lg["ahrs"]) < 2:
        raise InputError(f"{lg.source}: fewer than two attitude samples")
    if not np.isfinite(lg["depth"]["depth"].to_numpy(dtype=float)).any():
        raise InputError(f"{lg.source}: no valid depth sample")


def run_dr(lg: Log, prof: dict, opts: DrOptions | None = None) -> NavResult:
    """Dead-reckon a glider log (ahrs, depth, speed, GPS fixes), smoothed by default.

    ``nav`` is the smoothed solution at the epochs (attitude samples and fixes), ``forward`` the
    filter's, ``dives`` the per-dive table (DAC with its std from the smoothed cross-covariances)."""
    opts = opts or DrOptions()
    if opts.surface_drift not in SURFACE_DRIFT_MODES:
        raise InputError(f"--surface-drift must be one of {', '.join(SURFACE_DRIFT_MODES)}")
    _check(lg)
    warnings: list[str] = []
    fixes = valid_fixes(lg)
    if fixes is None:
        raise InputError(f"{lg.source}: no GPS fix: dead reckoning needs a fix to start from")
    if opts.holdout:
        out = held_out(fixes["t"].to_numpy(), opts.holdout, lg.t0())
        fixes = fixes[~out]
        if not len(fixes):
            raise InputError(f"{lg.source}: every fix is held out")
    fixes = fixes.sort_values("t", kind="stable").reset_index(drop=True)
    if opts.gps == "reference":  # the first fix starts the dead reckoning, the others only score it
        warnings.append(f"--gps reference: dead reckoning from the first fix alone ({len(fixes) - 1} fixes not used)")
        fixes = fixes.iloc[:1]
    t_fix = fixes["t"].to_numpy()
    dp = lg["depth"]
    dvs = dive_table.segment(dp["t"].to_numpy(), dp["depth"].to_numpy(dtype=float), t_fix)
    lat0, lon0 = float(fixes["lat"].iloc[0]) * DEG, float(fixes["lon"].iloc[0]) * DEG
    if opts.init_lat is not None and opts.init_lon is not None:
        lat0, lon0 = opts.init_lat * DEG, opts.init_lon * DEG
    decl = _declination(lg, prof, opts, lat0, lon0, warnings)
    inp = build_inputs(lg, prof, decl, t_fix, dvs, opts)
    warnings += inp.notes
    t0 = int(inp.t_ns[0])
    use = fixes[(t_fix >= t0) & (t_fix <= inp.t_ns[-1])]
    ms = GpsPosition().prepare(_Fixes(use, prof))
    t_m = (ms.t - t0) / NS
    kind_m = np.full(len(ms.t), GPS_CODE, dtype=np.int64)
    t = (inp.t_ns - t0) / NS
    lay = _layout(opts)
    first = use.iloc[0]  # the first fix in time: at the first epoch, or after it (no fix before a dive)
    x0 = np.zeros(lay.n_nom)
    x0[lay.n("POS")] = float(first["lat"]) * DEG, float(first["lon"]) * DEG, -inp.depth[0]
    depth_std = _aid(prof, "depth_std", DEPTH_STD)
    P0, q = _prior_and_noise(lay, prof, INIT_POS_STD, depth_std)
    gates = np.array([chi2_ppf(opts.gate_probability, m.dof) for m in REGISTRY])
    with kernels.kernels_for(len(t), dr_engine.run):   # a small dive before the cache is warm: Python
        out, nis, acc, innov, recov, hist = kernels.impl(dr_engine.run)(
            t, inp.u, t_m, kind_m, ms.z, ms.R, x0, P0, q, lay.nom, lay.err, gates, _touch_matrix(lay),
            int(opts.recover_after), np.zeros(MP_SIZE))
        h_t, h_Pm, h_Pp, h_Phi, h_dxm, h_dxp, h_jump = hist
        forward = solution_table(inp, out, np.diagonal(h_Pp, axis1=1, axis2=2).copy(), lay, depth_std)
        nav, smoothed = forward, None
        groups = dive_table.epoch_groups(inp.t_ns, dvs)
        if opts.smooth:
            cols = np.arange(lay.n_err)[lay.e("CURRENT")]
            s, gsum, gcount = kernels.impl(rts_backward)(h_Pm, h_Pp, h_Phi, h_dxm, h_dxp, h_jump, groups, cols)
            states = kernels.impl(dr_engine.apply_corrections)(out, lay.nom, lay.err, s)
            nav = solution_table(inp, states, np.diagonal(h_Pp, axis1=1, axis2=2).copy(), lay, depth_std)
            smoothed = (gsum, gcount)
    counts = {"gps": {"used": int((acc >= 1).sum()), "rejected": int((acc == 0).sum()), "total": len(acc),
                      "recoveries": int(recov[GPS_CODE, 0])}}
    if recov[GPS_CODE, 0] > 0:
        warnings.append(f"gps: fixes rejected repeatedly; the position covariance was inflated and the fixes "
                        f"re-admitted {int(recov[GPS_CODE, 0])} time(s), first at t = {recov[GPS_CODE, 1]:.0f} s")
    for df in (nav, forward):
        df.insert(1, "dive", dive_numbers(inp.t_ns, dvs))
    dvt = _dive_table(lg, lay, dvs, groups, nav, forward, smoothed, inp, ms.t, innov)
    meta = {"filter": "dr", "declination_deg": decl / DEG, "blocks": list(lay.blocks), "counts": counts,
            "initial": {"lat_deg": x0[0] / DEG, "lon_deg": x0[1] / DEG, "h_m": float(x0[2]),
                        "heading_deg": float(np.degrees(inp.u[0, dr.U_HEADING]))},
            **inp.heading_meta, "speed_source": inp.speed_source,
            "surface_drift": opts.surface_drift, "gps": "aid", "holdout_s": [list(w) for w in opts.holdout],
            "smoothed": opts.smooth, "diverged": False, "diverged_at_s": None,
            "recoveries": {"gps": {"count": int(recov[GPS_CODE, 0]), "first_t_s": float(recov[GPS_CODE, 1])}}
            if recov[GPS_CODE, 0] else {}}
    fx = use[["t", "lat", "lon"]].copy()
    own = use["h_std"].to_numpy(dtype=float) if "h_std" in use.columns else np.full(len(use), np.nan)
    fx["h_std"] = np.where(np.isfinite(own) & (own > 0), own, _aid(prof, "gps_std", gps_default_std()))
    fx["used"] = acc >= 1
    meta["fixes"] = len(fx)
    res = NavResult(nav, counts, warnings, None, meta, forward if opts.smooth else None, dvt)
    res.fixes = fx
    return res


def dive_numbers(t_ns: np.ndarray, dvs) -> np.ndarray:
    """The dive each epoch belongs to: the last dive begun (its last fix before going under) by then;
    0 before the first."""
    starts = np.array([d.t_start for d in dvs], dtype=np.int64)
    numbers = np.array([0] + [d.number for d in dvs], dtype=np.int64)
    return numbers[np.searchsorted(starts, t_ns, side="right")]


def solution_table(inp: Inputs, states: np.ndarray, var: np.ndarray, lay: StateLayout, depth_std: float):
    """The solution's columns at the epochs from the nominal states and the covariance diagonals."""
    pos = states[:, lay.n("POS")]
    sd = np.sqrt(np.maximum(var, 0.0))
    sp = sd[:, lay.e("POS")]
    cur, sc = states[:, lay.n("CURRENT")], sd[:, lay.e("CURRENT")]
    psi = inp.u[:, dr.U_HEADING].copy()
    var_psi = inp.u[:, dr.U_HEADING_VAR].copy()
    if lay.has("HEADING_BIAS"):
        psi -= states[:, lay.n("HEADING_BIAS")][:, 0]
        var_psi += var[:, lay.e("HEADING_BIAS")][:, 0]
    scale = 1.0 + (states[:, lay.n("SPEED_SCALE")][:, 0] if lay.has("SPEED_SCALE") else 0.0)
    speed_var = inp.u[:, dr.U_SPEED_VAR] * scale**2
    if lay.has("SPEED_SCALE"):
        speed_var = speed_var + inp.speed_tw**2 * var[:, lay.e("SPEED_SCALE")][:, 0]
    horiz = scale * inp.u[:, dr.U_SPEED]
    surface = inp.u[:, dr.U_SURFACE] > 0.5
    v_e = np.where(surface, 0.0, horiz * np.sin(psi) + cur[:, 0])
    v_n = np.where(surface, 0.0, horiz * np.cos(psi) + cur[:, 1])
    d = {"t": inp.t_ns, "lat": np.degrees(pos[:, 0]), "lon": np.degrees(pos[:, 1]), "depth": inp.depth,
         "alt": -inp.depth, "lat_std": sp[:, 1], "lon_std": sp[:, 0], "alt_std": np.full(len(pos), depth_std),
         "heading": np.degrees(frames.wrap_2pi(psi)), "pitch": inp.pitch, "roll": inp.roll,
         "heading_std": np.degrees(np.sqrt(var_psi)),
         "pitch_std": np.full(len(pos), inp.attitude_std_deg[0]),
         "roll_std": np.full(len(pos), inp.attitude_std_deg[1]),
         "speed": scale * inp.speed_tw, "speed_std": np.sqrt(speed_var),
         "current_e": cur[:, 0], "current_n": cur[:, 1], "current_e_std": sc[:, 0], "current_n_std": sc[:, 1],
         "underwater": inp.underwater}
    if lay.has("SURFACE_DRIFT"):
        dd, sdd = states[:, lay.n("SURFACE_DRIFT")], sd[:, lay.e("SURFACE_DRIFT")]
        v_e = np.where(surface, dd[:, 0], v_e)
        v_n = np.where(surface, dd[:, 1], v_n)
        d.update({"surface_drift_e": dd[:, 0], "surface_drift_n": dd[:, 1], "surface_drift_e_std": sdd[:, 0],
                  "surface_drift_n_std": sdd[:, 1]})
    d.update({"v_e": v_e, "v_n": v_n})
    if lay.has("SPEED_SCALE"):
        d["speed_scale"] = scale - 1.0
        d["speed_scale_std"] = sd[:, lay.e("SPEED_SCALE")][:, 0]
    if lay.has("HEADING_BIAS"):
        d["heading_bias"] = np.degrees(states[:, lay.n("HEADING_BIAS")][:, 0])
        d["heading_bias_std"] = np.degrees(sd[:, lay.e("HEADING_BIAS")][:, 0])
    return pd.DataFrame(d)


def _dive_table(lg, lay, dvs, groups, nav, forward, smoothed, inp: Inputs, t_fix_ns, innov) -> pd.DataFrame | None:
    """A row per dive: the DAC (mean of the smoothed current over the underwater epochs, its std from
    the smoothed cross-covariances), distance through the water, closure at the surfacing fix."""
    if not dvs:
        return None
    k = len(dvs)
    dac = np.full((k, 2), np.nan)
    dac_std = np.full((k, 2), np.nan)
    cur = nav[["current_e", "current_n"]].to_numpy()
    for i in range(k):
        sel = groups == i
        if sel.any():
            dac[i] = cur[sel].mean(axis=0)
            if smoothed is not None:
                gsum, gcount = smoothed
                dac_std[i] = np.sqrt(np.maximum(np.diag(gsum[i]), 0)) / max(gcount[i], 1)
            else:
                dac_std[i] = forward.loc[sel, ["current_e_std", "current_n_std"]].mean().to_numpy()
    dist = np.array([dive_table.through_water_distance(inp.t_ns, inp.speed_tw, d.t_down, d.t_up) for d in dvs])
    closure = np.full((k, 2), np.nan)
    for i, d in enumerate(dvs):
        after = np.flatnonzero(t_fix_ns >= d.t_up)
        if len(after):
            closure[i] = innov[after[0], :2]
    tab = dive_table.table(dvs, dac, dac_std, dist, closure)
    for c in ("e", "n"):
        tab[f"vehicle_dac_{c}"] = float(lg.meta.get(f"vehicle.dac_{c}", lg.meta.get(
            f"seaglider.depth_avg_curr_{'east' if c == 'e' else 'north'}", "nan")))
    return tab
