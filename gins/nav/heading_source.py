"""The heading a dead-reckoning run is driven by, its noise, and where it came from (issue 12).

A glider without an IMU logs its compass heading, pitch and roll (``ahrs``) and often the raw
magnetometer (``mag``, FLU, tesla or ``counts``). ``heading_for_dr`` picks one heading series, in
this order:

1. ``"mag-profile"``: the profile's ``[mag]`` calibration, when it was made for this sensor: its
   units are the log's (a tesla calibration is never applied to counts, nor the reverse), the
   profile is not a placeholder (``[meta] kind = "default"``, e.g. ``calibration/default-mems.toml``),
   and the calibrated field's norm fits the local field F (IGRF-14 at the log's first fix and
   date): median ``|h|/F - 1`` within ``NORM_LEVEL_TOL`` and its robust spread within
   ``MAX_NORM_SPREAD_PCT``. Otherwise it is not applied and a note says why.
2. ``"mag-mission"``: with raw magnetometer data, a calibration fitted on the log itself (the
   dives turn the vehicle through heading, pitch and roll): ``gins.calib.mag.calibrate`` on the
   samples ``gins.calib.mag_log.samples`` picks (gravity direction from the ``ahrs`` pitch and
   roll), as ``gins calibrate mag`` does. It must pass its checks: the fit determined
   (``calibrate`` refuses planar or too few samples, ill-conditioned models), the norm residual
   within ``MAX_NORM_SPREAD_PCT``, the dip scatter within ``MAX_DIP_STD_DEG``, the sphere
   coverage at least ``MIN_COVERAGE``, and the heading within ``MAX_COMPASS_RMS_DEG`` RMS of the
   vehicle's compass. A failed check falls back to the compass, with a note.
3. ``"compass"``: the vehicle's compass ``ahrs.heading`` (true, unless the stream meta says
   ``heading_reference = "magnetic"``: then the declination is added).

The magnetometer headings are tilt compensated with the ``ahrs`` pitch and roll interpolated to
the magnetometer's stamps, and made true with the declination. Their std is the RMS of their
difference from the compass (both taken magnetic, so that a declination difference does not
count), floored at ``MIN_STD_DEG``; it is conservative (it holds the compass's own noise too) but
it cannot see errors the two share (on a Seaglider the compass is the same sensor). The compass's
std is the profile's ``[aiding] heading_std_deg``, else ``COMPASS_STD_DEG``.
"""

from __future__ import annotations

import json
import logging
import time
from dataclasses import dataclass, field, replace

import numpy as np

from gins import frames, geomag
from gins.calib import mag, mag_log
from gins.errors import InputError
from gins.io.streams import Log, stream_units
from gins.units import DEG

log = logging.getLogger(__name__)

SOURCES = ("mag-profile", "mag-mission", "compass")

# The checks (figures measured on SG167 dives 93-97, one fit a dive / one for the five: norm residual
# 0.16-0.21 / 0.22 %, dip std 0.28-0.33 / 0.35 deg, coverage 0.33-0.44 / 0.63, heading 0.18-0.29 /
# 0.34 deg RMS from the compass; tests/nav/test_heading_source.py).
NORM_LEVEL_TOL = 0.05      # |median |h|/F - 1|: IGRF error and crustal anomalies are ~1 %, gain drift 1-2 %;
                           # another sensor's or unit's calibration is off by tens of % or orders of magnitude
MAX_NORM_SPREAD_PCT = 1.0  # robust std of |h|/F [%]: 1 % of F is 2 % of the horizontal field at 60 deg dip,
                           # ~1 deg of heading, the compass's default noise; a fresh calibration: 0.1-0.5 %
MAX_DIP_STD_DEG = 2.0      # scatter of the field's angle to the horizontal: attitude and field disagree
MIN_COVERAGE = 0.15        # share of 100 sphere cells the field visits in the body: a turn at constant
                           # attitude at 60 deg dip gives 0.13, one straight dive (gins simulate
                           # glider-sawtooth) 0.06
MAX_COMPASS_RMS_DEG = 2.0  # twice a compass's default noise: beyond it one of the two is wrong, and the
                           # vehicle's compass is the calibrated instrument the pilot flew by
MAX_FIT_SAMPLES = 8000     # more are thinned evenly for the fit (its time grows with them; neighbours at
                           # several Hz add little): SG167's five dives are 6740 samples
MIN_STD_DEG = 0.1          # floor of a calibrated heading's std (errors shared with the compass are unseen)
COMPASS_STD_DEG = 1.0      # the vehicle compass's noise without an [aiding] heading_std_deg


@dataclass
class HeadingSource:
    """One heading series for the dead reckoning.

    Attributes
    ----------
    t : int64 [ns], increasing
    heading : true heading [rad, 0..2 pi) at t
    std : its 1-sigma noise [rad] (one value for the series)
    source : "mag-profile", "mag-mission" or "compass"
    calibration : what was applied or fitted (JSON-ready: for the output metadata), None for the
        compass without a fit
    notes : what a user must be told, one line each
    """

    t: np.ndarray
    heading: np.ndarray
    std: float
    source: str
    calibration: dict | None = None
    notes: list[str] = field(default_factory=list)

    def between(self, t0: int, t1: int) -> HeadingSource:
        """The samples with t0 <= t <= t1 [ns] (e.g. one dive of a mission-wide series)."""
        k = (self.t >= t0) & (self.t <= t1)
        return replace(self, t=self.t[k], heading=self.heading[k], notes=list(self.notes))

    def metadata(self) -> dict:
        """The record for the output metadata (JSON-serialisable)."""
        return {"heading_source": self.source, "heading_std_deg": float(self.std / DEG),
                "heading_calibration": self.calibration, "heading_notes": list(self.notes)}


def heading_for_dr(lg: Log, prof: dict, declination_rad: float | None = None, *,
                   field_norm_T: float | None = None, heading_std_deg: float | None = None,
                   self_calibrate: bool = True) -> HeadingSource:
    """The heading series the dead reckoning is driven by (see the module docstring for the rules).

    Parameters
    ----------
    lg : a log with an ``ahrs`` stream (heading, pitch, roll [deg]) and optionally ``mag``
    prof : the calibration profile (``gins.profile.load``); ``{}`` for none
    declination_rad : magnetic declination [rad, east +] for the magnetometer heading and a
        magnetic compass; None: the log's ``declination_deg``, else IGRF-14 at its first fix
    field_norm_T : the local field norm [T]; None: IGRF-14 at the log's first fix and date
        (else the profile's ``field_norm_T``)
    heading_std_deg : overrides the std [deg] of whichever source is chosen
    self_calibrate : fit the magnetometer on the log when the profile's calibration does not apply

    Raises InputError when the log has no usable ``ahrs`` stream.
    """
    lg.require(["ahrs"], "the dead-reckoning heading")
    lacking = [c for c in ("heading", "pitch", "roll") if c not in lg["ahrs"].columns]
    if lacking:
        raise InputError(f"{lg.source}: the ahrs stream lacks {', '.join(lacking)} (the dead-reckoning heading "
                         "needs the compass heading, pitch and roll [deg])")
    notes: list[str] = []
    F, f_src, decl = _field(lg, prof, field_norm_T, declination_rad, notes)
    compass = _Compass(lg, decl)
    chosen = rejected = None
    if "mag" in lg and len(lg["mag"]):
        chosen = _from_profile(lg, prof, F, f_src, decl, compass, notes)
        if chosen is None and self_calibrate:
            chosen, rejected = _from_mission(lg, F, f_src, decl, compass, notes)
        elif chosen is None:
            notes.append("magnetometer not self-calibrated (self_calibrate off): the vehicle's compass is used")
    if chosen is None:
        chosen = _compass_source(compass, prof, notes, rejected)
    elif (vd := compass.vehicle_declination) is not None and abs(frames.wrap_pi(vd - decl)) > 0.1 * DEG:
        notes.append(f"the vehicle's compass is referenced to declination {compass.vehicle_declination / DEG:.2f} deg "
                     f"(log meta), the magnetometer heading to {decl / DEG:.2f} deg: their true headings differ by "
                     f"{frames.wrap_pi(decl - compass.vehicle_declination) / DEG:+.2f} deg from that alone")
    if heading_std_deg is not None:
        chosen.std = float(heading_std_deg) * DEG
    return chosen


# --- the field and the declination


def _field(lg: Log, prof: dict, field_norm_T, declination_rad, notes: list[str]):
    """(F [T] or None, where F came from, declination [rad])."""
    logged = float(lg.meta["declination_deg"]) if "declination_deg" in lg.meta else None
    try:
        F, decl_deg, f_src = mag_log.field_and_declination(lg, field_norm_T, prof_mag=prof.get("mag"))
    except InputError:
        F, f_src, decl_deg = None, "unknown", logged
    if f_src == "profile":  # no place: the profile's declination is its calibration site's, not applied here
        decl_deg = logged
    if declination_rad is not None:
        return F, f_src, float(declination_rad)
    if decl_deg is None:
        notes.append("declination unknown (no GPS fix, none in the log): 0 assumed; give it")
        return F, f_src, 0.0
    return F, f_src, float(decl_deg) * DEG


class _Compass:
    """The vehicle's compass: true heading [rad] at its stamps, and magnetic at any stamps."""

    def __init__(self, lg: Log, decl: float):
        a = lg["ahrs"]
        self.source = lg.source or "log"
        t = a["t"].to_numpy()
        psi = np.radians(a["heading"].to_numpy(dtype=float))
        ok = np.isfinite(psi)
        self.t, psi = t[ok], psi[ok]
        self.reference = lg.stream_meta.get("ahrs", {}).get("heading_reference", "true")
        if self.reference == "magnetic":
            self.vehicle_declination = None
            self.magnetic = psi
            self.true = frames.wrap_2pi(psi + decl)
        else:
            meta = lg.meta.get("declination_deg")
            self.vehicle_declination = float(meta) * DEG if meta is not None else None
            self.true = frames.wrap_2pi(psi)
            self.magnetic = frames.wrap_2pi(psi - (self.vehicle_declination if meta is not None else decl))

    def magnetic_at(self, t: np.ndarray) -> np.ndarray:
        """Magnetic heading [rad] at t [ns] (circular interpolation; NaN outside the compass's span)."""
        if len(self.t) < 2:
            return np.full(len(t), np.nan)
        return np.interp(t, self.t, np.unwrap(self.magnetic), left=np.nan, right=np.nan)


def _compass_source(compass: _Compass, prof: dict, notes: list[str], rejected: dict | None) -> HeadingSource:
    """The vehicle's compass; ``rejected``: the record of a mission fit that failed its checks."""
    if not len(compass.t):
        why = f" ({'; '.join(notes)})" if notes else ""
        raise InputError(f"{compass.source}: the ahrs stream has no valid heading{why}")
    if "heading_std_deg" in prof.get("aiding", {}):
        std, why = float(prof["aiding"]["heading_std_deg"]), "profile [aiding] heading_std_deg"
    else:
        std, why = COMPASS_STD_DEG, "default for a vehicle compass"
    notes.append(f"heading: the vehicle's compass (ahrs.heading, {compass.reference}"
                 + (", declination added" if compass.reference == "magnetic" else "")
                 + f"), std {std:.2f} deg ({why})")
    return HeadingSource(compass.t, compass.true, std * DEG, "compass", rejected, notes)


# --- the magnetometer


def _units(lg: Log) -> str:
    u = stream_units("mag", lg["mag"].columns, lg.stream_meta.get("mag")).get("mag_x", "T")
    return "counts" if u == "counts" else "T"


def _profile_calibration(mp: dict):
    """(hard iron, soft iron, units, mount) of a profile's [mag] section, None without a calibration."""
    if not any(k in mp for k in ("hard_iron_T", "hard_iron_counts", "soft_iron")):
        return None
    units = mp.get("input_units")
    if units is None:
        units = "counts" if "hard_iron_counts" in mp and "hard_iron_T" not in mp else "T"
    b = mp.get("hard_iron_counts" if units == "counts" else "hard_iron_T", [0.0, 0.0, 0.0])
    return np.asarray(b, dtype=float), np.asarray(mp.get("soft_iron", np.eye(3)), dtype=float), units, \
        mp.get("mount", "flu")


def norm_fit(m: np.ndarray, b, W, F: float) -> tuple[float, float]:
    """(median |h|/F - 1, robust std of |h|/F [%]) of the field h = W (m - b) against the norm F [T]."""
    r = np.linalg.norm(mag.apply(m, b, W), axis=1) / F
    r = r[np.isfinite(r)]
    med = float(np.median(r))
    return med - 1.0, 100 * 1.4826 * float(np.median(np.abs(r - med)))


def _mag_heading(lg: Log, b, W, mount, decl: float, compass: _Compass, imu_mount="flu"):
    """(t, true heading, compass check dict) of a calibration applied to the log's magnetometer
    (the tilt from an IMU read through its ``imu_mount``)."""
    t, m, _, pitch, roll, _ = mag_log.samples(lg, use_dip=False, mount=mount, imu_mount=imu_mount)
    psi_mag = mag.heading(m, pitch, roll, b, W, 0.0, mount)
    ok = np.isfinite(psi_mag)
    ref = compass.magnetic_at(t)
    both = ok & np.isfinite(ref)
    check = mag.heading_errors(psi_mag[both], ref[both]) if both.sum() else None
    return t[ok], frames.wrap_2pi(psi_mag[ok] + decl), check


def attitude_coverage(lg: Log) -> float | None:
    """Share of the sphere the local field's direction visits in the body frame over the log's attitudes.

    The field's direction is IGRF-14's at the first fix and date, turned into the body by the ``ahrs``
    heading, pitch and roll: what a magnetometer on the vehicle would see, known before any fit
    (``gins.calib.mag.coverage``). None without a place. SG167: 0.34-0.48 a dive, 0.65 the five.
    """
    where = mag_log.place_and_date(lg)
    if where is None:
        return None
    try:
        b_enu = geomag.field_enu(where[0], where[1], 0.0, where[2])
    except InputError:
        return None
    a = lg["ahrs"]
    psi, th, ph = (np.radians(a[c].to_numpy(dtype=float)) for c in ("heading", "pitch", "roll"))
    ok = np.isfinite(psi) & np.isfinite(th) & np.isfinite(ph)
    if not ok.any():
        return None
    h = np.einsum("nji,j->ni", frames.euler_to_dcm(psi[ok], th[ok], ph[ok]), b_enu)  # C_b^n' b^n
    return mag.coverage(h)


def _std_from(check: dict | None) -> float:
    rms = check["heading_rms_deg"] if check else COMPASS_STD_DEG
    return max(rms, MIN_STD_DEG) * DEG


def _from_profile(lg, prof, F, f_src, decl, compass, notes) -> HeadingSource | None:
    pc = _profile_calibration(prof.get("mag", {}))
    name = prof.get("meta", {}).get("name", "the profile")
    if pc is None:
        return None
    b, W, units, mount = pc
    log_units = _units(lg)
    why = None
    if units != log_units:
        why = (f"it is a calibration in {_UNIT_WORD[units]} and the log's magnetometer is in {_UNIT_WORD[log_units]}")
    elif prof.get("meta", {}).get("kind") == "default":
        why = 'the profile is a default (meta.kind = "default"): its [mag] is a placeholder, not this sensor\'s'
    elif F is None:
        why = "the local field norm is unknown (no GPS fix, no field_norm_T): the fit cannot be checked"
    else:
        m = lg["mag"][["mag_x", "mag_y", "mag_z"]].to_numpy(dtype=float)
        level, spread = norm_fit(m, b, W, F)
        if abs(level) > NORM_LEVEL_TOL:
            why = (f"the calibrated field's norm is {level:+.1%} off the local field {F * 1e6:.2f} uT ({f_src}; "
                   f"tolerance {NORM_LEVEL_TOL:.0%})")
        elif spread > MAX_NORM_SPREAD_PCT:
            why = (f"the calibrated field's norm scatters by {spread:.2f}% of F (robust std; at most "
                   f"{MAX_NORM_SPREAD_PCT:g}%): it does not fit this sensor now")
    if why:
        notes.append(f"[mag] calibration of {name} not applied: {why}")
        return None
    imu = prof.get("imu")
    t, psi, check = _mag_heading(lg, b, W, mount, decl, compass,
                                 imu.get("mount", "flu") if isinstance(imu, dict) else "flu")
    cal = {"origin": "profile", "profile": name, "applied": True, "input_units": units, "mount": _jsonable(mount),
           "hard_iron": b.tolist(), "soft_iron": W.tolist(), "field_norm_T": F, "field_source": f_src,
           "norm_level": level, "norm_spread_pct": spread, "declination_deg": decl / DEG,
           "compass_check": check}
    txt = f"{check['heading_rms_deg']:.2f} deg RMS from the compass" if check else "no compass to check it against"
    notes.append(f"heading: the magnetometer with the [mag] calibration of {name} (norm {level:+.1%} of F, "
                 f"scatter {spread:.2f}%; {txt})")
    if check and check["heading_rms_deg"] > MAX_COMPASS_RMS_DEG:
        notes.append(f"the profile-calibrated heading is {check['heading_rms_deg']:.1f} deg RMS from the vehicle's "
                     f"compass (more than {MAX_COMPASS_RMS_DEG:g}): check the [mag] mount and the compass")
    return HeadingSource(t, psi, _std_from(check), "mag-profile", cal, notes)


_UNIT_WORD = {"T": "tesla", "counts": "raw counts"}


def _from_mission(lg, F, f_src, decl, compass, notes) -> tuple[HeadingSource | None, dict | None]:
    """(the magnetometer calibrated on the log itself, None) if it passes its checks; else (None, the
    rejected fit's record or None), with a note."""
    tic = time.perf_counter()
    pre = attitude_coverage(lg)
    if pre is not None and pre < MIN_COVERAGE:
        notes.append(f"magnetometer not calibrated from the mission: the attitudes flown turn the field through "
                     f"{pre:.0%} of the sphere (at least {MIN_COVERAGE:.0%}): the vehicle's compass is used")
        return None, None
    fit_notes: list[str] = []
    try:
        _, m, g, _, _, tesla = mag_log.samples(lg, use_dip=True, mount="flu", notes=fit_notes)
    except InputError as exc:
        notes.append(f"magnetometer not calibrated from the mission ({exc}): the vehicle's compass is used")
        return None, None
    if F is None:
        F_fit = float(np.nanmedian(np.linalg.norm(m, axis=1)))
        fit_notes.append("local field norm unknown: the calibrated field is scaled to the samples' median norm "
                         "(the heading does not depend on the scale)")
        tesla = False
    else:
        F_fit = F
    step = -(-len(m) // MAX_FIT_SAMPLES)
    if step > 1:
        fit_notes.append(f"fitted on every {step}th of {len(m)} samples (at most {MAX_FIT_SAMPLES})")
        m, g = m[::step], (g[::step] if g is not None else None)
    try:
        cal = mag.calibrate(m, F_fit, g, source=lg.source or "log", tesla=tesla)
    except InputError as exc:
        notes.append(f"magnetometer calibration from the mission failed ({exc}): the vehicle's compass is used")
        return None, None
    cal.notes[:0] = fit_notes
    t, psi, check = _mag_heading(lg, cal.hard_iron, cal.soft_iron, "flu", decl, compass)
    log.info("mission magnetometer calibration: %.2f s", time.perf_counter() - tic)
    failed = []
    if cal.norm_residual_pct > MAX_NORM_SPREAD_PCT:
        failed.append(f"norm residual {cal.norm_residual_pct:.2f}% of F (at most {MAX_NORM_SPREAD_PCT:g}%)")
    if cal.dip_std_deg is not None and cal.dip_std_deg > MAX_DIP_STD_DEG:
        failed.append(f"dip scatter {cal.dip_std_deg:.2f} deg (at most {MAX_DIP_STD_DEG:g})")
    if cal.coverage < MIN_COVERAGE:
        failed.append(f"attitude coverage {cal.coverage:.0%} of the sphere (at least {MIN_COVERAGE:.0%})")
    if check is None:
        failed.append("no compass heading at the magnetometer's times to check it against")
    elif check["heading_rms_deg"] > MAX_COMPASS_RMS_DEG:
        failed.append(f"heading {check['heading_rms_deg']:.2f} deg RMS from the vehicle's compass "
                      f"(at most {MAX_COMPASS_RMS_DEG:g})")
    record = _mission_record(cal, tesla, F_fit, f_src, decl, check, applied=not failed)
    if failed:
        record["rejected_because"] = failed
        notes.append("magnetometer calibration from the mission fails its checks (" + "; ".join(failed)
                     + "): the vehicle's compass is used")
        return None, record
    notes.append(f"heading: the magnetometer calibrated from the mission ({cal.model} model, {cal.inliers}/{cal.n} "
                 f"samples, norm residual {cal.norm_residual_pct:.2f}% of F, coverage {cal.coverage:.0%}; "
                 f"{check['heading_rms_deg']:.2f} deg RMS from the vehicle's compass, mean "
                 f"{check['heading_mean_deg']:+.2f} deg)")
    return HeadingSource(t, psi, _std_from(check), "mag-mission", record, notes), None


def _mission_record(cal: mag.MagCalibration, tesla: bool, F: float, f_src: str, decl: float, check,
                    applied: bool) -> dict:
    d = cal.as_dict()
    b = d.pop("hard_iron_T")
    units = "T" if tesla else "counts"
    return {"origin": "mission", "applied": applied, "input_units": units, "mount": "flu",
            "hard_iron": b, "hard_iron_units": units, **d, "field_norm_T": F, "field_source": f_src,
            "declination_deg": decl / DEG, "compass_check": check,
            "checks": {"max_norm_residual_pct": MAX_NORM_SPREAD_PCT, "max_dip_std_deg": MAX_DIP_STD_DEG,
                       "min_coverage": MIN_COVERAGE, "max_compass_rms_deg": MAX_COMPASS_RMS_DEG}}


def _jsonable(x):
    return json.loads(json.dumps(x, default=lambda o: np.asarray(o).tolist()))
