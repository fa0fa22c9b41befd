"""``calibrate mag`` on logs: pick the samples, the gravity direction, F and declination."""

from __future__ import annotations

import datetime as dt
import logging

import numpy as np

from gins import frames, geomag
from gins.calib import accel_bias, mag
from gins.errors import InputError
from gins.io.streams import Log, stream_units
from gins.units import DEG, G0, NS

log = logging.getLogger(__name__)


GRAVITY_BAND = 0.02   # |f| within this fraction of g: the specific force is taken as gravity


def samples(lg: Log, stream: str = "mag", use_dip: bool = True, mount="flu", band: float = GRAVITY_BAND,
            notes: list[str] | None = None, imu_mount="flu", gravity: dict | None = None):
    """Magnetometer samples (sensor frame) and the gravity-up direction at their times.

    ``mount`` is the magnetometer's sensor-to-body rotation and ``imu_mount`` the IMU's (the
    profile's ``[mag] mount`` and ``[imu] mount``: presets or 3x3 C_s^b, ``frames.mount_matrix``):
    the specific force is turned into the body frame through ``imu_mount`` before the pitch and
    roll are taken from it, and the gravity direction into the magnetometer's frame through
    ``mount``, so that both vectors of the dip constraint are in one frame.

    The gravity direction comes from the IMU's specific force, averaged over each
    magnetometer sample's interval centred on its stamp put on the IMU clock (the
    magnetometer's clock offset estimated as ``gins align`` does, unless the log is
    already aligned), and only where |f| is within ``band`` of g (elsewhere the
    accelerometer also measures motion: NaN rows, no dip constraint there), less the
    accelerometer's bias fitted on those samples (``accel_bias.fit``: |f - b| = g); else from
    the ``ahrs`` pitch and roll; None if neither is there or ``use_dip`` is off. ``gravity``,
    when given, receives ``accel_bias`` (3,) [m/s^2, body frame] and ``accel_bias_cov`` (3, 3)
    in the magnetometer's frame (what is left of the bias's uncertainty: ``mag.calibrate``'s
    ``g_bias_cov``).
    Returns (t [ns], m (n, 3) in the magnetometer's frame, g (n, 3) in the magnetometer's frame or
    None, the body's pitch, roll [rad] or None, tesla?).
    ``notes`` collects what was done (offset applied, samples gated).
    """
    lg.require([stream], "calibrate mag")
    df = lg[stream]
    t = df["t"].to_numpy()
    m = df[["mag_x", "mag_y", "mag_z"]].to_numpy(dtype=float)
    tesla = stream_units(stream, df.columns, lg.stream_meta.get(stream)).get("mag_x", "T") != "counts"
    R = frames.mount_matrix(mount)
    R_imu = frames.mount_matrix(imu_mount)
    g_body = pitch = roll = None
    if "imu" in lg and len(lg["imu"]) > 1:
        imu = lg["imu"]
        ti = imu["t"].to_numpy()
        acc = imu[["accel_x", "accel_y", "accel_z"]].to_numpy(dtype=float) @ R_imu.T   # body frame
        shift = _mag_clock_offset(lg, stream) if use_dip else 0.0
        if shift and notes is not None:
            notes.append(f"magnetometer clock offset {shift * 1e3:+.1f} ms (estimated) applied to the gravity "
                         "direction")
        t_imu_clock = t + round(shift * NS)
        width = float(np.median(np.diff(t))) if len(t) > 1 else 0.0
        f = window_mean(ti, acc, t_imu_clock, width)
        pitch, roll = frames.level_from_specific_force(f)
        gn = np.linalg.norm(f, axis=1)
        static = np.abs(gn / G0 - 1) < band
        if notes is not None and (~static).any():
            notes.append(f"{int((~static).sum())} of {len(t)} samples without a dip constraint: |f| not within "
                         f"{band:.0%} of g (the sensor accelerated)")
        ab = accel_bias.fit(f[static]) if use_dip else None
        if ab is not None:
            f = f - ab.bias
            pitch, roll = frames.level_from_specific_force(f)
            if notes is not None:
                sd = np.sqrt(np.diag(ab.covariance)) * 1e3
                notes.append("accelerometer bias " + ", ".join(f"{v * 1e3:+.2f}" for v in ab.bias)
                             + " mm/s^2 (std " + ", ".join(f"{v:.2f}" for v in sd) + f") on {ab.n} static samples "
                             "(|f - b| = g), taken out of the gravity direction")
            if gravity is not None:
                gravity["accel_bias"] = ab.bias
                gravity["accel_bias_cov"] = R.T @ ab.covariance @ R
        g_body = np.where(static[:, None], f, np.nan)
    elif "ahrs" in lg and len(lg["ahrs"]) > 1:
        a = lg["ahrs"]
        ta = a["t"].to_numpy()
        pitch = np.interp(t, ta, np.radians(a["pitch"].to_numpy()), left=np.nan, right=np.nan)
        roll = np.radians(_interp_angle(t, ta, a["roll"].to_numpy()))
        g_body = np.stack([np.sin(pitch), np.sin(roll) * np.cos(pitch), np.cos(roll) * np.cos(pitch)], -1)
    g = g_body @ R if (g_body is not None and use_dip) else None
    return t, m, g, pitch, roll, tesla


def window_mean(t_ref: np.ndarray, x: np.ndarray, t: np.ndarray, width_ns: float) -> np.ndarray:
    """Mean of the rows of x (stamped t_ref [ns]) within +-width/2 of each t [ns]; NaN outside the data.

    A window holding no sample takes the nearest one (a slower IMU than magnetometer).
    """
    c = np.concatenate([np.zeros((1, x.shape[1])), np.cumsum(x, axis=0)])
    lo = np.searchsorted(t_ref, t - width_ns / 2, side="left")
    hi = np.searchsorted(t_ref, t + width_ns / 2, side="right")
    near = np.clip(np.searchsorted(t_ref, t), 0, len(t_ref) - 1)
    empty = hi <= lo
    lo = np.where(empty, near, lo)
    hi = np.where(empty, near + 1, hi)
    out = (c[hi] - c[lo]) / (hi - lo)[:, None]
    out[(t < t_ref[0]) | (t > t_ref[-1])] = np.nan
    return out


def _mag_clock_offset(lg: Log, stream: str) -> float:
    """Seconds to add to the magnetometer's stamps to put them on the IMU clock (0 if aligned or unknown)."""
    if "align" in lg.meta or stream != "mag":
        return 0.0
    from gins.align.pipeline import estimate_offsets

    sub = Log(streams={"imu": lg["imu"], "mag": lg["mag"]}, meta=dict(lg.meta),
              stream_meta={k: dict(v) for k, v in lg.stream_meta.items() if k in ("imu", "mag")}, source=lg.source)
    try:
        est = estimate_offsets(sub, "imu").get("mag")
    except (InputError, ValueError):
        return 0.0
    return float(est.offset_s) if est is not None else 0.0


def _interp_angle(t, tr, deg):
    u = np.unwrap(np.radians(deg))
    return np.degrees(frames.wrap_pi(np.interp(t, tr, u, left=np.nan, right=np.nan)))


def place_and_date(lg: Log, lat=None, lon=None, date=None):
    """Position [deg] and date for the geomagnetic model: given, else the log's first GPS fix."""
    if date is None:
        date = dt.datetime.fromtimestamp(lg.t0() / NS, dt.UTC).replace(tzinfo=None)
    if lat is None or lon is None:
        if "gps" in lg and len(lg["gps"]):
            g = lg["gps"]
            ok = np.isfinite(g["lat"]) & np.isfinite(g["lon"])
            if ok.any():
                lat = float(g["lat"][ok].iloc[0]) if lat is None else lat
                lon = float(g["lon"][ok].iloc[0]) if lon is None else lon
    if lat is None or lon is None:
        return None
    return lat, lon, geomag.parse_date(date)


def field_and_declination(lg: Log, field_norm=None, lat=None, lon=None, date=None, prof_mag=None):
    """(F [T], declination [deg], where they came from)."""
    where = place_and_date(lg, lat, lon, date)
    decl = None
    if "declination_deg" in lg.meta:
        decl = float(lg.meta["declination_deg"])
    if field_norm is not None:
        F, src = float(field_norm), "given"
        if where and decl is None:
            decl = geomag.declination_deg(geomag.field_enu(where[0], where[1], 0.0, where[2]))
        return F, decl, src
    if where:
        B = geomag.field_enu(where[0], where[1], 0.0, where[2])
        if decl is None:
            decl = geomag.declination_deg(B)
        return float(np.linalg.norm(B)), decl, f"IGRF-14 at {where[0]:.4f}, {where[1]:.4f} on {where[2].date()}"
    if prof_mag and "field_norm_T" in prof_mag:
        return float(prof_mag["field_norm_T"]), prof_mag.get("declination_deg", decl), "profile"
    raise InputError(f"{lg.source}: no field norm: give --field-norm TESLA or --lat/--lon/--date "
                     "(the log has no GPS fix)")


def validate(cal: mag.MagCalibration, logs: list[Log], mount="flu", decl_default=None, imu_mount="flu") -> dict:
    """Heading error of the calibration on logs with a reference heading (``ahrs``); the mounts as
    in ``samples``."""
    errs_est, errs_ref = [], []
    for lg in logs:
        lg.require(["mag", "ahrs"], "--validate")
        t, m, _, pitch, roll, _ = samples(lg, use_dip=False, mount=mount, imu_mount=imu_mount)
        a = lg["ahrs"]
        ref = np.radians(_interp_angle(t, a["t"].to_numpy(), a["heading"].to_numpy()))
        decl = float(lg.meta["declination_deg"]) if "declination_deg" in lg.meta else decl_default
        if decl is None:
            where = place_and_date(lg)
            decl = geomag.declination_deg(geomag.field_enu(where[0], where[1], 0.0, where[2])) if where else 0.0
        psi = mag.heading(m, pitch, roll, cal.hard_iron, cal.soft_iron, decl * DEG, mount)
        ok = np.isfinite(psi) & np.isfinite(ref)
        errs_est.append(psi[ok])
        errs_ref.append(ref[ok])
    est, ref = np.concatenate(errs_est), np.concatenate(errs_ref)
    if len(est) == 0:
        raise InputError("--validate: no samples with both a magnetometer and a reference heading")
    return mag.heading_errors(est, ref)
