"""The log's aiding sensors made ready for the measurement models: the magnetometer heading, IMU
window means at aiding stamps, the speed at given times, and the noise levels of the run."""

from __future__ import annotations

import datetime as dt
import functools
import logging
from dataclasses import dataclass

import numpy as np

from gins import frames, geomag
from gins.calib import mag as magcal
from gins.errors import InputError
from gins.io.streams import Log, stream_units
from gins.units import DEG, G0, NS

log = logging.getLogger(__name__)

TILT_DYNAMIC_STD = 0.03  # m/s^2: default [aiding] tilt_dynamic_std
SPEED_FIT_HALF_S = 1.5   # s: half the span of the speed log's fit (``AidingData.speed_fit``)


@dataclass
class MagHeading:
    t: np.ndarray            # ns
    psi: np.ndarray          # true heading [rad] from the accelerometer tilt (NaN where |f| is not ~g)
    field_body: np.ndarray   # calibrated field in the body frame (k, 3) [T or counts]


def interval_ns(t: np.ndarray) -> float:
    """The median sampling interval [ns] (1 s for fewer than two stamps)."""
    d = np.diff(t)
    return float(np.median(d)) if len(d) else float(NS)


def _window(t_imu, t, width_ns):
    """The rows [lo, hi) of the IMU samples in the window of ``width_ns`` centred on each t (both
    ends included; at least one sample)."""
    lo = np.searchsorted(t_imu, t - width_ns / 2, side="left")
    hi = np.searchsorted(t_imu, t + width_ns / 2, side="right")
    hi = np.maximum(hi, lo + 1)
    lo = np.minimum(lo, len(t_imu) - 1)
    hi = np.minimum(hi, len(t_imu))
    return lo, hi


def window_mean(t_imu, x, t, width_ns):
    """Mean of IMU samples x (n, 3) over a window of ``width_ns`` centred on each t."""
    c = np.concatenate([[np.zeros(3)], np.cumsum(x, axis=0)])
    lo, hi = _window(t_imu, t, width_ns)
    n = (hi - lo)[:, None]
    return (c[hi] - c[lo]) / np.maximum(n, 1)


def window_lead_ns(t_imu, t, width_ns) -> np.ndarray:
    """How far [ns] (k,) each stamp t lies after the middle of the IMU samples its window mean
    takes (the midpoint of their first and last stamps: their mean time for even sampling), in
    exact integers: the window mean is the specific force at that middle, not at t."""
    lo, hi = _window(t_imu, t, width_ns)
    a, b = t_imu[lo], t_imu[hi - 1]
    return (t - a) - (b - a) // 2


def speed_fit_half_ns(tilt_window_ns: float) -> float:
    """Half the span [ns] of ``AidingData.speed_fit``: ``SPEED_FIT_HALF_S``, or half the tilt
    window [ns] if wider."""
    return max(SPEED_FIT_HALF_S * NS, tilt_window_ns / 2)


def window_count(t_imu, t, width_ns) -> np.ndarray:
    """The number of IMU samples (k,) each ``window_mean`` averages."""
    lo, hi = _window(t_imu, t, width_ns)
    return np.maximum(hi - lo, 1)


class AidingData:
    """Everything the measurement models read, computed once per run.

    Parameters
    ----------
    lg, prof, opts
        The aligned log, the calibration profile and the filter options.
    t_imu, gyro, accel
        The valid IMU samples [ns], [rad/s], [m/s^2].
    declination
        Magnetic declination [rad] at the log's place and date.
    accel_white
        The accelerometers' white-noise densities K3 (3,) [m/s^2/sqrt(Hz)].
    """

    def __init__(self, lg: Log, prof: dict, opts, t_imu, gyro, accel, declination: float, lat, lon,
                 accel_white: np.ndarray, fixes=None):
        self.log, self.prof, self.opts = lg, prof, opts
        self.t_imu, self.gyro, self.accel = t_imu, gyro, accel
        self.declination = declination
        self.lat, self.lon = lat, lon
        self.aid = prof.get("aiding", {})
        self.imu_interval_ns = interval_ns(t_imu)
        self._accel_white = accel_white
        self._fixes = fixes

    def gps_aiding_fixes(self):
        """The GPS fixes chosen to aid the filter (None: they only score it)."""
        return self._fixes

    # --- noise levels: option, else profile [aiding], else the documented default
    def _level(self, opt, key, default):
        return float(opt if opt is not None else self.aid.get(key, default))

    @functools.cached_property
    def heading_std(self) -> float:
        """Magnetic heading noise [rad]: the option or profile, else from the sensor model."""
        if self.opts.heading_std_deg is not None:
            return self.opts.heading_std_deg * DEG
        if "heading_std_deg" in self.aid:
            return float(self.aid["heading_std_deg"]) * DEG
        return heading_noise(self.log, self.prof, self.lat, self.lon)


    @property
    def speed_std(self) -> float:
        return self._level(self.opts.speed_std, "speed_std", 0.02)

    @property
    def depth_std(self) -> float:
        return self._level(self.opts.depth_std, "depth_std", 0.05)

    @property
    def tilt_dynamic_std(self) -> float:
        """The tilt's allowance [m/s^2] for the vehicle's accelerations where the speed log does not
        compensate them (``tilt.body_acceleration``)."""
        return self._level(self.opts.tilt_dynamic_std, "tilt_dynamic_std", TILT_DYNAMIC_STD)

    @property
    def tilt_model_std(self) -> np.ndarray:
        """The tilt's allowance (3,) [m/s^2] per body axis (x, y, z) where the speed log compensates
        the vehicle's acceleration: the filter's own model error (``filters.TILT_MODEL_STD``, set per
        filter kind by the run, or the profile's); ``tilt_dynamic_std`` when the run has not set it."""
        v = self.opts.tilt_model_std
        return np.broadcast_to(np.asarray(v if v is not None else self.tilt_dynamic_std, dtype=float), (3,)).copy()

    # --- derived series
    @functools.cache  # noqa: B019 - one AidingData per run
    def mag_heading(self) -> MagHeading | None:
        """True magnetic heading [rad] at each mag sample, tilt from the averaged accelerometer."""
        lg = self.log
        if "mag" not in lg or len(lg["mag"]) == 0:
            return None
        mg = lg["mag"]
        t = mg["t"].to_numpy()
        h_body = self.field_body(mg)
        f = window_mean(self.t_imu, self.accel, t, self.mag_window_ns(t))
        g = np.linalg.norm(f, axis=1)
        pitch, roll = frames.level_from_specific_force(f)
        psi = frames.tilt_compensated_heading(h_body, pitch, roll, self.declination)
        psi = np.where(np.abs(g / G0 - 1) < self.opts.tilt_band_g, psi, np.nan)
        ok = np.isfinite(h_body).all(axis=1)
        return MagHeading(t[ok], psi[ok], h_body[ok])

    def field_body(self, mg) -> np.ndarray:
        """The calibrated field in the body frame of the magnetometer rows ``mg`` (``field_body``)."""
        return field_body(mg, self.log.stream_meta.get("mag"), self.prof)

    def mag_window_ns(self, t: np.ndarray) -> float:
        """The window [ns] of the accelerometer mean that levels each magnetometer sample: the
        median interval of the magnetometer stamps ``t`` (a run over part of a log gives the whole
        log's)."""
        return interval_ns(t)

    @functools.cache  # noqa: B019
    def tilt_epochs(self) -> np.ndarray:
        """The stamps of the tilt measurements: the magnetometer's, else 1 Hz."""
        mh = self.mag_heading()
        if mh is not None and len(mh.t) > 1:
            return mh.t
        t0 = self.t_imu[0]
        return t0 + np.arange(0, int((self.t_imu[-1] - t0) / NS) + 1) * NS

    @property
    def tilt_window_ns(self) -> float:
        t = self.tilt_epochs()
        return interval_ns(t) if len(t) > 1 else float(NS)

    def accel_white_var(self, t) -> np.ndarray:
        """Variance (k, 3) of the accelerometer white noise in the tilt window mean at each stamp t
        [ns] [(m/s^2)^2]: the per-sample variance K3^2 / dt over the number of samples the mean
        takes (both ends of the window count: two at a window of one IMU interval)."""
        n_in = window_count(self.t_imu, t, self.tilt_window_ns)
        return self._accel_white[None, :] ** 2 * (NS / self.imu_interval_ns) / n_in[:, None]

    def imu_window_mean(self, t, which: str) -> np.ndarray:
        """Mean gyro or accel over the tilt window centred on each stamp t [ns]."""
        x = self.accel if which == "accel" else self.gyro
        return window_mean(self.t_imu, x, t, self.tilt_window_ns)

    def imu_window_lead_ns(self, t) -> np.ndarray:
        """``window_lead_ns`` of the tilt windows at the stamps t [ns]."""
        return window_lead_ns(self.t_imu, np.asarray(t, dtype=np.int64), self.tilt_window_ns)

    def speed_fit(self, t) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """The speed record's least-squares parabola (a line through two samples) over the samples
        within ``speed_fit_half_ns`` of each stamp t [ns] (finite samples of magnitude <= 10 m/s;
        negative ones kept, so that the noise about 0 at rest averages out): (speed [m/s], its rate
        [m/s^2] at t, and their variances for the run's white speed noise ``speed_std``). The
        parabola's curvature keeps a start's or a stop's speed ramp out of the rate (a line over
        +-2.5 s put 0.02 m/s^2 into it on the trolley's 10 s ramps); at the middle of a symmetric
        span the rate's variance is a line's, sigma^2 / sum tau^2. Where fewer than two samples (or
        all at one stamp) fall inside: the nearest earlier speed, a rate of 0 and infinite
        variances (no compensation: the caller's allowance is all there is)."""
        t = np.asarray(t, dtype=np.int64)
        k = len(t)
        s0 = self.speed_at(t)
        none = np.full(k, np.inf)
        lg = self.log
        if "speed" not in lg or len(lg["speed"]) == 0 or not k:
            return s0, np.zeros(k), none, none
        sp = lg["speed"]
        ts = sp["t"].to_numpy()
        sv = sp["speed"].to_numpy(dtype=float)
        ok = np.isfinite(sv) & (np.abs(sv) <= 10)
        ts, sv = ts[ok], sv[ok]
        half = speed_fit_half_ns(self.tilt_window_ns)
        lo = np.searchsorted(ts, t - half, side="left")
        hi = np.searchsorted(ts, t + half, side="right")
        m = int(np.max(hi - lo, initial=0))
        if m < 2:
            return s0, np.zeros(k), none, none
        idx = lo[:, None] + np.arange(m)[None, :]
        inside = idx < hi[:, None]
        idx = np.minimum(idx, len(ts) - 1)
        w = inside.astype(float)
        tau = np.where(inside, (ts[idx] - t[:, None]) / NS, 0.0)   # s from each stamp
        y = np.where(inside, sv[idx], 0.0)
        n = w.sum(axis=1)
        quad = (n >= 3).astype(float)   # a parabola from three samples, else a line
        X = np.stack([w, tau * w, tau * tau * w * quad[:, None]], axis=-1)   # (k, m, 3)
        A = np.einsum("kmi,kmj->kij", X, X)
        A[:, 2, 2] += 1.0 - quad          # a line: the curvature's row made the identity's
        det = np.linalg.det(A)
        good = (n >= 2) & (np.abs(det) > 1e-12)
        A[~good] = np.eye(3)
        Ainv = np.linalg.inv(A)
        c = np.einsum("kij,kj->ki", Ainv, np.einsum("kmi,km->ki", X, y))
        s2 = self.speed_std ** 2
        speed = np.where(good, c[:, 0], s0)
        rate = np.where(good, c[:, 1], 0.0)
        var_speed = np.where(good, s2 * Ainv[:, 0, 0], np.inf)
        var_rate = np.where(good, s2 * Ainv[:, 1, 1], np.inf)
        return speed, rate, var_speed, var_rate


    def speed_at(self, t) -> np.ndarray:
        """Speed [m/s] at times t from the speed stream (nearest earlier sample), 0 without one."""
        lg = self.log
        if "speed" not in lg or len(lg["speed"]) == 0:
            return np.zeros(len(t))
        sp = lg["speed"]
        ts = sp["t"].to_numpy()
        i = np.clip(np.searchsorted(ts, t, side="right") - 1, 0, len(ts) - 1)
        v = np.abs(sp["speed"].to_numpy(dtype=float)[i])
        return np.where(np.isfinite(v), v, 0.0)


def field_body(mg, stream_meta: dict | None, prof: dict) -> np.ndarray:
    """The calibrated magnetic field in the body frame (k, 3) [T or counts] of the magnetometer
    rows ``mg`` (a DataFrame with mag_x, mag_y, mag_z), with the profile's [mag] hard and soft
    iron (in the stream's units) and mount."""
    mp = prof.get("mag", {})
    units = stream_units("mag", mg.columns, stream_meta).get("mag_x", "T")
    b = mp.get("hard_iron_counts" if units == "counts" else "hard_iron_T", [0.0, 0.0, 0.0])
    W = np.asarray(mp.get("soft_iron", np.eye(3)), dtype=float)
    mount = frames.mount_matrix(mp.get("mount", "flu"))
    m = mg[["mag_x", "mag_y", "mag_z"]].to_numpy(dtype=float)
    return magcal.apply(m, b, W) @ mount.T


def log_date(lg: Log) -> dt.datetime:
    return dt.datetime.fromtimestamp(lg.t0() / NS, dt.UTC).replace(tzinfo=None)


HEADING_BIAS_STD_DEG = 0.1   # deg: a profile without its calibration's field error
DEFAULT_MAG_NOISE_T = 1e-7   # T per axis: a profile with neither noise_T nor the calibration's residual


def _horizontal_field(lg: Log, lat, lon) -> float | None:
    """|B_h| [T] of the IGRF field at the log's place and date (None outside the model)."""
    try:
        B = geomag.field_enu(np.degrees(lat), np.degrees(lon), 0.0, log_date(lg))
    except InputError:
        return None
    return float(np.hypot(B[0], B[1]))


def mag_noise_T(mag: dict) -> float:
    """The magnetometer's white noise per axis [T]: ``[mag] noise_T``; else the calibration's norm
    residual (``norm_residual_pct`` of ``field_norm_T``: the noise along the field, which is the
    noise per axis for an isotropic one); else ``DEFAULT_MAG_NOISE_T``."""
    if "noise_T" in mag:
        return float(mag["noise_T"])
    if "norm_residual_pct" in mag and "field_norm_T" in mag:
        return float(mag["norm_residual_pct"]) / 100 * float(mag["field_norm_T"])
    return DEFAULT_MAG_NOISE_T


def heading_noise(lg: Log, prof: dict, lat, lon) -> float:
    """Magnetic heading white noise [rad] from the sensor model: the field noise across the
    horizontal field, noise / |B_h| (the tilt comes from the filter, whose error is in H; the
    systematic part is the HEADING_BIAS state's, ``heading_bias_std``)."""
    bh = _horizontal_field(lg, lat, lon)
    if bh is None:
        return 1.0 * DEG
    return mag_noise_T(prof.get("mag", {})) / bh


def heading_bias_std(lg: Log, prof: dict, lat, lon) -> float:
    """The heading's systematic error std [rad]: ``[aiding] heading_bias_std_deg`` (the whole of
    it); else the root sum of squares of what a calibration sees and what it cannot:

    - the calibration's error, ``[mag] field_error_T`` (the rms field error its parameter
      covariance gives, ``gins calibrate mag``) over |B_h| at the log's place (lat, lon [rad]),
      else ``HEADING_BIAS_STD_DEG``;
    - the field model's declination error, ``[aiding] declination_std_deg`` (default 0);
    - the magnetometer mount's yaw error, ``[mag] mount_yaw_std_deg`` (default 0).

    A rotation of the field about gravity changes neither its norm nor its dip, so neither of the
    last two is in the calibration's covariance; both default to 0 because on simulated logs the
    field is the model's and the mount exact (for a real vehicle: docs/navigation.md#heading-magnetometer-heading).
    0 in all: the profile knows the heading has none (no HEADING_BIAS block)."""
    aid, mag = prof.get("aiding", {}), prof.get("mag", {})
    if "heading_bias_std_deg" in aid:
        return float(aid["heading_bias_std_deg"]) * DEG
    bh = _horizontal_field(lg, lat, lon)
    cal = (float(mag["field_error_T"]) / bh if ("field_error_T" in mag and bh is not None)
           else HEADING_BIAS_STD_DEG * DEG)
    return float(np.sqrt(cal**2 + (float(aid.get("declination_std_deg", 0.0)) * DEG) ** 2
                         + (float(mag.get("mount_yaw_std_deg", 0.0)) * DEG) ** 2))
