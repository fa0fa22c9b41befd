"""Run one of the three filters on a log: the library API behind ``gins process``.

>>> from gins.io import read_log
>>> from gins import profile
>>> from gins.nav.filters import run_filter
>>> res = run_filter(read_log("trolley.mcap"), profile.load("calibration/estimated.toml"), "ekf-rk4")
>>> res.nav.head()

``run`` is the same filter over a log of any length in bounded memory: it reads the log a window
at a time (``gins.nav.windows``), writes the solution's streams to a sink as they are made, and
keeps the smoother's records in scratch tables (``gins.nav.smoothing``); ``run_filter`` runs it on
a log in memory and collects the solution in memory.
"""

from __future__ import annotations

import importlib.util
import logging
import sys
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from gins import frames, geomag, kernels
from gins.errors import InputError
from gins.io.frame import Frame
from gins.io.spill import Scratch
from gins.io.streams import Log
from gins.nav import dives, engine, heading_aiding, inputs, smoothing, update_terms, windows
from gins.nav.aiding import AidingData, heading_bias_std, log_date
from gins.nav.attitude import euler_jacobians
from gins.nav.consider import Consider, DiveFlight
from gins.nav.diagnostics import Counts, Divergence, NisWindows, chi2_ppf, nis_columns
from gins.nav.fixes import GPS_MODES, aids, held_out, valid_fixes
from gins.nav.initial_alignment import circular_mean, coarse_level
from gins.nav.measurements import REGISTRY
from gins.nav.measurements.base import MP_AOA, MP_AOA_FULL_PITCH, MP_DECLINATION, MP_DIRECTION_STD, MP_SIZE
from gins.nav.measurements.gps import CODE as GPS_CODE
from gins.nav.output import FORWARD, NAV, MemorySink
from gins.nav.state import StateLayout, ins_layout
from gins.profile import axis_values
from gins.units import DEG, NS

if TYPE_CHECKING:   # pandas is imported where a DataFrame is made: a run on a Parquet folder needs none
    import pandas as pd

log = logging.getLogger(__name__)

FILTERS = {"ekf-rk4": engine.MODE_EKF_RK4, "ekf": engine.MODE_EKF, "kf-rk4": engine.MODE_KF_RK4}


@dataclass
class Options:
    """Filter settings; the defaults are what a glider or trolley log needs."""

    substeps: int = 1
    states: int = 15
    cov_dt: float = 0.1                 # s, covariance propagation interval (or at each measurement)
    gate_probability: float = 0.9999    # chi-square innovation gate
    align_s: float = 10.0               # s of data for the initial levelling and heading
    tilt_band_g: float = 0.05           # specific force within this fraction of g: tilt measured
    heading_std_deg: float | None = None
    heading_aiding: str = "auto"        # mag | ahrs | none | auto (gins.nav.heading_aiding)
    tilt_dynamic_std: float | None = None   # m/s^2 allowance for vehicle accelerations (every tilt epoch)
    tilt_model_std: float | tuple | None = None   # m/s^2 allowance where the speed log compensates them, one
                                            # or per body axis (x, y, z); None: per filter kind
                                            # (TILT_MODEL_STD), unless tilt_dynamic_std is given
    speed_std: float | None = None
    depth_std: float | None = None
    init_lat: float | None = None
    init_lon: float | None = None
    init_heading: float | None = None   # deg
    init_pos_std: float = 5.0
    init_vel_std: float = 0.2
    init_tilt_std_deg: float = 1.0
    init_heading_std_deg: float = 5.0
    use: tuple[str, ...] = ("heading", "tilt", "dr_velocity", "depth", "gps")
    keep_cov: bool = False
    gps: str = "auto"                   # auto | aid | reference (see gins.nav.fixes)
    holdout: tuple[tuple[float, float], ...] = ()   # (T0, T1) [s from the log start]: fixes withheld
    current: bool | None = None         # CURRENT block; None: on when fixes aid and the log has speed
    speed_scale: bool | None = None     # SPEED_SCALE block; None: with the current, when the AOA block is off
    aoa_state: bool | None = None       # AOA block (estimated angle of attack); None: with the current, for a
                                        # log with depth whose profile gives no [flight] aoa_deg
    declination_deg: float | None = None   # None: IGRF at the log's place and date
    aoa_deg: float | None = None        # None: the profile's [flight] aoa_deg, else 0
    smooth: bool = False                # RTS smoother (nav = smoothed, forward kept apart)
    recover_after: int = 10             # rejections in a row of one sensor before its blocks inflate
    curvature_noise: bool = True        # the IMU interpolation's missed curvature as model noise
                                        # (engine.interpolation_noise; off only to measure what it buys)
    keep_updates: tuple[str, ...] = ()  # measurement kinds (e.g. "tilt") whose used updates' terms y,
                                        # H P- H^T, R the result keeps (NavResult.updates; gins.nav.update_terms)


@dataclass
class NavResult:
    """A filter's solution. ``nav`` is the smoothed solution when smoothing, ``forward`` the filter's;
    ``dives`` the per-dive table (None without dives; a ``gins.io.frame.Frame`` from ``run``, a
    DataFrame from ``run_filter``). A run that wrote its streams to a sink
    (``run``) has ``nav`` None; ``rows`` is the solution's length and ``last`` its last row."""

    nav: pd.DataFrame | None
    counts: dict
    warnings: list[str] = field(default_factory=list)
    covariances: np.ndarray | None = None
    meta: dict = field(default_factory=dict)
    forward: pd.DataFrame | None = None
    dives: pd.DataFrame | Frame | None = None
    rows: int = 0
    last: pd.Series | dict | None = None
    updates: dict = field(default_factory=dict)   # {kind: update_terms.UpdateTerms} of Options.keep_updates


MIN_GM_T_S = 1.0   # s: a Gauss-Markov bias faster than this is white noise to the filter


def _default_mems() -> dict:
    """``gins.sim.defaults.DEFAULT_MEMS``, the default sensor constants, without importing the
    simulator: its scipy.signal and scipy.stats would take some 45 MB of a run's bounded memory
    (the module itself needs only numpy)."""
    mod = sys.modules.get("gins.sim.defaults")
    if mod is None:
        spec = importlib.util.spec_from_file_location("gins.sim.defaults",
                                                      Path(__file__).resolve().parents[1] / "sim" / "defaults.py")
        mod = importlib.util.module_from_spec(spec)
        spec.loader.exec_module(mod)
    return mod.DEFAULT_MEMS


def imu_mount(prof: dict) -> np.ndarray:
    """The profile's ``[imu] mount`` C_s^b (sensor to body), the identity (FLU) when absent."""
    spec = prof.get("imu", {}).get("mount", "flu") if isinstance(prof.get("imu"), dict) else "flu"
    try:
        return frames.mount_matrix(spec)
    except ValueError as exc:
        raise InputError(f"profile imu.mount: {exc}") from None


def body_axes(values: np.ndarray, mount: np.ndarray, std: bool) -> np.ndarray:
    """Per-sensor-axis constants (3,) as per-body-axis ones through the mount C_s^b: a std's
    variance is the diagonal of ``C diag(v^2) C^T`` (exact for the presets, whose axes map onto
    the body's one to one; the off-diagonal part of a general rotation is dropped), a time
    constant the same weighted mean."""
    w = np.asarray(mount) ** 2
    v = np.asarray(values, dtype=float)
    return np.sqrt(w @ v**2) if std else w @ v


def check_profile(prof: dict, filters) -> None:
    """Raise ``InputError`` if ``prof`` cannot run ``filters`` (names such as ``ekf-rk4``, ``dr``):
    the INS filters need the IMU noise constants. Cheap: callers check before any work is done."""
    if any(f != "dr" for f in filters):
        _noise(prof)


def _noise(prof: dict, warnings: list[str] | None = None):
    """The IMU noise constants (T, K1, K2, K3, turn-on bias std) per sensor, each (3,), on the body
    axes (the profile gives them on the sensor's: ``body_axes`` through the ``[imu] mount``).

    A Gauss-Markov time constant shorter than ``MIN_GM_T_S`` (an Allan fit can return one when the
    bias instability is weak) is stiff for the covariance integration and indistinguishable from
    white noise at the filter's steps: its part is folded into the white noise (PSD K1^2, since the
    process's variance is K1^2 / 2T over a correlation T) and the state keeps only the random walk."""
    try:
        g, a = prof["imu"]["gyro"], prof["imu"]["accel"]
    except (KeyError, TypeError):
        raise InputError("profile lacks [imu.gyro] / [imu.accel] noise constants") from None
    DEFAULT_MEMS = _default_mems()
    mount = imu_mount(prof)

    vals = {}
    for name, sec, key in (("g", g, "gyro"), ("a", a, "accel")):
        T, K1, K2, K3 = (np.array(axis_values(sec, k, where=f"imu.{key}")) for k in ("T", "K1", "K2", "K3"))
        fast = T < MIN_GM_T_S
        if fast.any():
            K3 = np.where(fast, np.sqrt(K3**2 + K1**2), K3)
            K1 = np.where(fast, 0.0, K1)
            T = np.where(fast, 1e6, T)
            if warnings is not None:
                axes = ", ".join("xyz"[i] for i in np.flatnonzero(fast))
                warnings.append(f"profile imu.{key}.T on {axes} is below {MIN_GM_T_S:g} s: that Gauss-Markov part "
                                "is treated as white noise")
        if "bias_init_std" not in sec:
            # an Allan fit says nothing of the turn-on bias (it changes from run to run)
            log.info("profile has no imu.%s.bias_init_std: using the default MEMS prior", key)
        b0 = np.array(axis_values(sec, "bias_init_std", DEFAULT_MEMS["imu"][key]["bias_init_std"]))
        vals[name] = (body_axes(T, mount, False), *(body_axes(k, mount, True) for k in (K1, K2, K3, b0)))
    return vals


def _declination(lg: Log, prof: dict, opts: Options, lat, lon, warnings: list[str]) -> float:
    """Declination [rad]: --declination, else the log's ``declination_deg`` when it has no date
    (``time_base`` boot), else IGRF at the log's place and date.

    A profile's ``declination_deg`` records where the magnetometer was calibrated and is never
    applied to a log elsewhere; it is reported when it differs from the log's by more than 0.5 deg."""
    if opts.declination_deg is not None:
        return float(opts.declination_deg) * DEG
    if str(lg.meta.get("time_base", "")).startswith("boot") and "declination_deg" in lg.meta:
        # no date (a PX4 log without GPS time): IGRF would be evaluated in 1970; the log's own
        # declination (the autopilot's) is what its attitude used, so the two compare like for like
        d = float(lg.meta["declination_deg"])
        warnings.append(f"the log has no date (time since boot): declination {d:.2f} deg from the log "
                        f"({lg.meta.get('declination_source', 'its metadata')}), not IGRF; give --declination")
        return d * DEG
    try:
        d = geomag.declination_deg(geomag.field_enu(np.degrees(lat), np.degrees(lon), 0.0, log_date(lg)))
    except InputError as exc:
        d = float(lg.meta.get("declination_deg", 0.0))
        warnings.append(f"no geomagnetic model here ({exc}): declination {d:.2f} deg "
                        f"({'from the log' if 'declination_deg' in lg.meta else 'assumed'}); give --declination")
    site = prof.get("mag", {}).get("declination_deg")
    if site is not None and abs(frames.wrap_180(float(site) - d)) > 0.5:
        warnings.append(f"the profile's declination_deg = {float(site):.2f} (its calibration site) is not applied: "
                        f"IGRF gives {d:.2f} deg at this log's place and date")
    return d * DEG


def _initial_position(lg: Log, opts: Options, fixes: pd.DataFrame | None, t_start: int):
    """The initial position at the IMU's first valid sample ``t_start`` [ns]: (lat, lon [rad],
    h [m], horizontal std [m], vertical std [m] or None).

    Horizontal: ``--init-lat/--init-lon`` (std ``opts.init_pos_std``), else the fix nearest in
    time to ``t_start`` (before or after it), which must be within ``INIT_FIX_WINDOW_S``; its std
    is the fix's ``h_std`` when given, else ``opts.init_pos_std``, at least 1 cm. ``fixes`` are
    the fixes the run may use (held-out ones removed). Without such a fix: the log's home position
    (``_home``, e.g. a PX4 log's), std ``opts.init_pos_std``.

    Height: -depth of the depth sample nearest ``t_start`` when it is finite and within
    ``INIT_FIX_WINDOW_S`` (std 1 m); a log with a depth stream never takes its height from a fix
    (h = 0 when no depth sample is near). A log without depth takes the fix's ``alt`` (0 when
    absent) with its ``v_std`` as the std when positive; with the option's position it stays 0.
    A vertical std of None leaves the choice to the caller (``_setup``: max(horizontal, 1 m)).

    Raises ``InputError`` when neither an option, a fix within the window nor a home position gives it."""
    h = 0.0
    h_std = None
    if "depth" in lg and len(lg["depth"]) and "depth" in lg["depth"].columns:
        dp = lg["depth"]
        i = int(np.argmin(np.abs(dp["t"].to_numpy() - t_start)))
        if abs(int(dp["t"].iloc[i]) - t_start) <= INIT_FIX_WINDOW_S * NS and np.isfinite(dp["depth"].iloc[i]):
            h = -float(dp["depth"].iloc[i])
            h_std = 1.0
    if opts.init_lat is not None and opts.init_lon is not None:
        return opts.init_lat * DEG, opts.init_lon * DEG, h, opts.init_pos_std, h_std
    if fixes is not None:
        dt_ = np.abs(fixes["t"].to_numpy() - t_start)
        i = int(np.argmin(dt_))
        if dt_[i] <= INIT_FIX_WINDOW_S * NS:
            r = fixes.iloc[i]
            std = float(r["h_std"]) if "h_std" in fixes.columns and np.isfinite(r["h_std"]) else opts.init_pos_std
            if "depth" not in lg:
                h = float(r["alt"]) if "alt" in fixes.columns and np.isfinite(r["alt"]) else 0.0
                if "v_std" in fixes.columns and np.isfinite(r["v_std"]) and r["v_std"] > 0:
                    h_std = float(r["v_std"])
            return float(r["lat"]) * DEG, float(r["lon"]) * DEG, h, max(std, 0.01), h_std
        if _home(lg) is None:
            raise InputError(f"{lg.source}: no GPS fix within {INIT_FIX_WINDOW_S:.0f} s of the IMU's start "
                             f"(the nearest is {dt_[i] / NS:.0f} s away); give --init-lat and --init-lon")
    home = _home(lg)
    if home is not None:
        return home[0] * DEG, home[1] * DEG, h, opts.init_pos_std, h_std
    raise InputError(f"{lg.source}: no initial position: the log has no GPS fix; give --init-lat and --init-lon")


def _home(lg: Log) -> tuple[float, float] | None:
    """The log's home position (lat, lon [deg]) from its metadata (``home_lat``/``home_lon``, as
    ``gins import ulog`` records a PX4 home position), None without a valid one."""
    try:
        lat, lon = float(lg.meta["home_lat"]), float(lg.meta["home_lon"])
    except (KeyError, TypeError, ValueError):
        return None
    if np.isfinite(lat) and np.isfinite(lon) and abs(lat) <= 90 and abs(lon) <= 180:
        return lat, lon
    return None


INIT_FIX_WINDOW_S = 120.0


def usable_depth(lg: Log) -> bool:
    """The log has a depth stream with at least one finite depth."""
    if "depth" not in lg.streams or "depth" not in lg["depth"].columns:
        return False
    return bool(np.isfinite(lg["depth"]["depth"].to_numpy(dtype=float)).any())


def _layout(opts: Options, lg: Log, prof: dict, fixes_aid: bool, heading_bias: bool = False) -> StateLayout:
    """The state's blocks. With fixes aiding and a speed log: CURRENT; then either the angle of attack
    (AOA, when the profile gives none and depth pins the vertical) or the speed scale (SPEED_SCALE,
    when the angle is given). Not both by default: on a dive of one heading they trade off along the
    vertical channel (measured: 2.4 deg and -8% for a truth of 0 and 0), and an unknown angle fed
    into the speed scale through the vertical spoils the horizontal speed (DAC 2.5 cm/s off).
    HEADING_BIAS with the magnetometer heading when ``heading_bias`` (its prior std is not 0)."""
    has_speed = "speed" in lg and "dr_velocity" in opts.use
    current = opts.current if opts.current is not None else (fixes_aid and has_speed)
    aoa_known = opts.aoa_deg is not None or "aoa_deg" in prof.get("flight", {})
    has_depth = usable_depth(lg)
    aoa = opts.aoa_state if opts.aoa_state is not None else (current and not aoa_known)
    aoa = aoa and has_depth and has_speed
    # without depth the vertical is free: a scale fed by it runs away (measured: -58% +- 1.4%)
    scale = opts.speed_scale if opts.speed_scale is not None else (current and not aoa and has_depth)
    extra = (("CURRENT",) if current else ()) + (("SPEED_SCALE",) if scale and has_speed else ()) \
        + (("AOA",) if aoa else ())
    # the magnetometer heading's systematic error (calibration, mount, field model): a state, not
    # white noise at every sample
    if heading_bias and "heading" in opts.use and "mag" in lg:
        extra += ("HEADING_BIAS",)
    return ins_layout(opts.states, extra)


def _initial_state(lay: StateLayout, psi0, pitch0, roll0, lat0, lon0, h0, aoa0) -> np.ndarray:
    x0 = np.zeros(lay.n_nom)
    x0[lay.n("ATT")] = frames.euler_to_quat(psi0, pitch0, roll0)
    x0[lay.n("POS")] = lat0, lon0, h0
    if lay.has("AOA"):
        x0[lay.n("AOA")] = aoa0
    return x0


def bias_time_constants(lay: StateLayout, nz: dict) -> tuple[np.ndarray, np.ndarray]:
    """The time constants [s] (3,) of the BA and BG blocks, for the accelerometer and the gyro.

    The simulator's bias (and the profile's model, docs/sensor-models.md#imu-error-model) is a constant turn-on bias
    plus a random walk plus a Gauss-Markov part. With 21 states BA/BG are the Gauss-Markov part
    (its T; nominal and error decay alike) and BA_RW/BG_RW the turn-on bias with its random walk;
    with 15 states BA/BG are the whole bias, the turn-on bias does not decay: T = inf, a random
    walk (see ``_prior_and_noise``)."""
    if lay.has("BA_RW"):
        return nz["a"][0].astype(float), nz["g"][0].astype(float)
    return np.full(3, np.inf), np.full(3, np.inf)


def _prior_and_noise(lay: StateLayout, nz: dict, opts: Options, aid: dict, pos_std, h_std, C0,
                     heading_bias_std: float = 0.0):
    """P0 and the continuous noise densities q (per error state) of each block
    (``heading_bias_std`` [rad]: the HEADING_BIAS prior, ``AidingData.heading_bias_std``)."""
    Ta, K1a, K2a, K3a, b0a = nz["a"]
    Tg, K1g, K2g, K3g, b0g = nz["g"]
    n = lay.n_err
    P0 = np.zeros((n, n))
    q = np.zeros(n)
    e = lay.e
    P0[e("POS"), e("POS")] = np.diag([pos_std**2, pos_std**2, h_std**2])
    P0[e("VEL"), e("VEL")] = np.eye(3) * opts.init_vel_std**2
    # attitude prior in Euler terms, mapped to phi through the inverse Jacobian
    # euler_jacobians, the kernel the solution table loads anyway (one compiled kernel fewer to load)
    Jinv = np.linalg.inv(kernels.impl(euler_jacobians)(np.ascontiguousarray(C0, dtype=np.float64)[None])[0])
    Pe = np.diag([(opts.init_heading_std_deg * DEG) ** 2, (opts.init_tilt_std_deg * DEG) ** 2,
                  (opts.init_tilt_std_deg * DEG) ** 2])
    P0[e("ATT"), e("ATT")] = Jinv @ Pe @ Jinv.T
    q[e("VEL")] = K3a**2
    q[e("ATT")] = K3g**2
    if lay.has("BA_RW"):
        P0[e("BA"), e("BA")] = np.diag(K1a**2 / (2 * Ta))
        P0[e("BG"), e("BG")] = np.diag(K1g**2 / (2 * Tg))
        P0[e("BA_RW"), e("BA_RW")] = np.diag(b0a**2)
        P0[e("BG_RW"), e("BG_RW")] = np.diag(b0g**2)
        q[e("BA")] = (K1a / Ta) ** 2
        q[e("BG")] = (K1g / Tg) ** 2
        q[e("BA_RW")] = K2a**2
        q[e("BG_RW")] = K2g**2
    else:
        # one random-walk state per axis: the turn-on bias, the Gauss-Markov part's variance in
        # the prior and its driving noise K1^2/T^2 (its increments over times short against T)
        # as more random walk
        P0[e("BA"), e("BA")] = np.diag(b0a**2 + K1a**2 / (2 * Ta))
        P0[e("BG"), e("BG")] = np.diag(b0g**2 + K1g**2 / (2 * Tg))
        q[e("BA")] = (K1a / Ta) ** 2 + K2a**2
        q[e("BG")] = (K1g / Tg) ** 2 + K2g**2
    if lay.has("CURRENT"):
        # the initial velocity prior is the vehicle's through the water: over the ground it carries the
        # (unknown) current too, so the two priors are correlated and the velocity prior says nothing of it
        var_c = float(aid.get("current_std", CURRENT_STD)) ** 2
        ve = np.arange(lay.n_err)[e("VEL")][:2]
        ce = np.arange(lay.n_err)[e("CURRENT")]
        P0[ce, ce] = var_c
        P0[ve, ve] += var_c
        P0[ve, ce] = P0[ce, ve] = var_c
        q[e("CURRENT")] = float(aid.get("current_rw", CURRENT_RW)) ** 2
    if lay.has("SPEED_SCALE"):
        P0[e("SPEED_SCALE"), e("SPEED_SCALE")] = float(aid.get("speed_scale_std", SPEED_SCALE_STD)) ** 2
        q[e("SPEED_SCALE")] = float(aid.get("speed_scale_rw", SPEED_SCALE_RW)) ** 2
    if lay.has("AOA"):
        P0[e("AOA"), e("AOA")] = (float(aid.get("aoa_std_deg", AOA_STD_DEG)) * DEG) ** 2
        q[e("AOA")] = (float(aid.get("aoa_rw_deg", AOA_RW_DEG)) * DEG) ** 2
    if lay.has("HEADING_BIAS"):
        P0[e("HEADING_BIAS"), e("HEADING_BIAS")] = heading_bias_std**2
        q[e("HEADING_BIAS")] = (float(aid.get("heading_bias_rw_deg", 0.0)) * DEG) ** 2
    return P0, q


# documented defaults of the [aiding] keys for the optional blocks
CURRENT_STD = 0.3        # m/s, prior of each current component
CURRENT_RW = 1e-4        # m/s/sqrt(s): about 0.6 cm/s drift in an hour
SPEED_SCALE_STD = 0.05   # prior of the speed scale-factor error
SPEED_SCALE_RW = 1e-6    # 1/sqrt(s)
DIRECTION_STD_DEG = 1.0  # deg: the water-relative direction's noise (sideslip, angle-of-attack error)
AOA_FULL_PITCH_DEG = 10.0
AOA_STD_DEG = 3.0        # deg, prior of an estimated angle of attack about the profile's aoa_deg (or 0)
AOA_GIVEN_STD_DEG = 0.5  # deg, the uncertainty of a profile's aoa_deg without its aoa_std_deg
AOA_RW_DEG = 1e-3        # deg/sqrt(s)


def _touch_matrix(lay: StateLayout) -> np.ndarray:
    """(n_kinds, n_err) the states each measurement kind's gating recovery inflates: its registry
    blocks, less a systematic error of the sensor itself (``MeasurementModel.systematic``: the
    magnetometer heading's HEADING_BIAS, a random constant; inflated by a recovery it stays free,
    and the heading with it: 26 deg of heading error on the README's two-dive mission)."""
    touch = np.zeros((len(REGISTRY), lay.n_err), dtype=np.bool_)
    for m in REGISTRY:
        for b in m.blocks:
            if b in m.systematic:
                continue
            if lay.has(b):
                touch[m.code, lay.e(b)] = True
    return touch


def _measurement_params(decl: float, opts: Options, prof: dict) -> np.ndarray:
    mp = np.zeros(MP_SIZE)
    mp[MP_DECLINATION] = decl
    aoa = opts.aoa_deg if opts.aoa_deg is not None else float(prof.get("flight", {}).get("aoa_deg", 0.0))
    mp[MP_AOA] = abs(aoa) * DEG
    mp[MP_AOA_FULL_PITCH] = AOA_FULL_PITCH_DEG * DEG
    mp[MP_DIRECTION_STD] = float(prof.get("aiding", {}).get("direction_std_deg", DIRECTION_STD_DEG)) * DEG
    return mp


@dataclass
class _Setup:
    """What a run has decided before the engine starts."""

    consts: inputs.LogConstants
    fixes: pd.DataFrame | None       # every valid fix
    fixes_aid: pd.DataFrame | None   # the fixes used as measurements
    lay: StateLayout
    lat0: float
    lon0: float
    h0: float
    pos_std: float
    h_std: float
    decl: float
    nz: dict
    warnings: list[str]
    heading_bias_std: float = 0.0   # rad, the HEADING_BIAS prior


def _setup(inp: inputs.FilterInput, prof: dict, filt: str, opts: Options) -> _Setup:
    lg = inp.view
    if filt not in FILTERS:
        raise InputError(f"unknown filter {filt!r} (ekf-rk4, ekf, kf-rk4)")
    if opts.states not in (15, 21):
        raise InputError("--states must be 15 or 21")
    if opts.gps not in GPS_MODES:
        raise InputError(f"--gps must be one of {', '.join(GPS_MODES)}")
    lg.require(["imu"], f"the {filt} filter")
    if not any(s in lg for s in ("mag", "speed", "depth")):
        lg.require(["mag", "speed"], f"the {filt} filter (aiding)")
    warnings: list[str] = []
    if inp.imu.n < 2:
        raise InputError(f"{lg.source}: fewer than two valid IMU samples")
    c = inputs.scan(inp, prof)
    if inp.imu_dropped:
        warnings.append(f"{inp.imu_dropped} IMU samples with NaN, out-of-range values or stamps not after the "
                        "previous skipped")
    for d, at in inputs.imu_gaps(inp, c):
        warnings.append(f"IMU gap of {d:.2f} s at t = {at:.1f} s: propagated across it")
    fixes = valid_fixes(lg)
    kept = fixes
    if fixes is not None and opts.holdout:
        out = held_out(fixes["t"].to_numpy(), opts.holdout, lg.t0())
        if not out.any():
            warnings.append("--holdout-gps: no fix inside the window(s); nothing withheld")
        kept = fixes[~out] if (~out).any() else None
    fixes_aid = kept if ("gps" in opts.use and aids(opts.gps, fixes) and kept is not None) else None
    # a held-out fix never enters the solution, the initial position included
    lat0, lon0, h0, pos_std, h_std = _initial_position(lg, opts, kept, c.t_first)
    decl = _declination(lg, prof, opts, lat0, lon0, warnings)
    hb_std = heading_bias_std(lg, prof, lat0, lon0)
    lay = _layout(opts, lg, prof, fixes_aid is not None, hb_std > 0)
    if lay.has("CURRENT") and not usable_depth(lg):
        warnings.append("no usable depth: the angle of attack and the speed scale are not estimated (their "
                        "uncertainty is carried into the current's)")
    return _Setup(c, fixes, fixes_aid, lay, lat0, lon0, h0, pos_std,
                  h_std if h_std is not None else max(pos_std, 1.0), decl, _noise(prof, warnings), warnings, hb_std)


def _initial_attitude(inp: inputs.FilterInput, opts: Options, su: _Setup, win: windows.Windows,
                      from_ahrs: bool = False):
    """Pitch and roll from the mean specific force of the first ``align_s`` seconds; heading from
    the magnetometer over the first max(align_s, 3 of its intervals), else its first heading; from
    the ``ahrs`` stream (``heading_aiding.initial_heading``) when ``from_ahrs`` or without a
    magnetometer. Returns (heading, pitch, roll [rad], where the heading came from)."""
    c = su.consts
    n_align = inp.imu.search("t", c.t_first + opts.align_s * NS, "right")
    pitch0, roll0 = coarse_level(inp.imu.read(0, n_align, ["accel"])["accel"])
    if opts.init_heading is not None:
        return opts.init_heading * DEG, pitch0, roll0, "--init-heading"
    if from_ahrs or inp.mag is None or inp.mag.n == 0:
        psi = heading_aiding.initial_heading(inp.view, su.decl, c.t_first, opts.align_s)
        if psi is not None:
            return psi, pitch0, roll0, "ahrs"
    if inp.mag is None or inp.mag.n == 0:
        raise InputError(f"{inp.view.source}: no magnetometer nor ahrs heading for the initial heading; "
                         "give --init-heading")
    t_lim = c.t_first + max(opts.align_s, 3 * c.mag_ok_interval_ns / NS) * NS
    first = (0, inp.mag.search("t", t_lim, "right")) if inp.windowed else (0, inp.mag.n)
    mh = win.aiding(None, None, first).mag_heading()
    sel = mh.t <= t_lim
    if sel.any() or not inp.windowed:
        return circular_mean(mh.psi[sel] if sel.any() else mh.psi[:1]), pitch0, roll0, "mag"
    psi = np.zeros(0)
    if c.mag_first_ok >= 0:   # no heading in the first seconds: the first one
        psi = win.aiding(None, None, (c.mag_first_ok, c.mag_first_ok + 1)).mag_heading().psi[:1]
    return circular_mean(psi), pitch0, roll0, "mag"


def _run_aiding(inp: inputs.FilterInput, prof: dict, opts: Options, su: _Setup) -> AidingData:
    """The run's ``AidingData`` of the whole log's small streams (no IMU samples): the noise levels
    every window shares."""
    one = np.zeros((1, 3))
    return AidingData(inp.view, prof, opts, np.zeros(1, np.int64), one, one, su.decl, su.lat0, su.lon0,
                      su.nz["a"][3], su.fixes_aid)


# m/s^2: the tilt's allowance where the speed log compensates the vehicle's acceleration, per
# filter kind: what the filter's own model leaves out (docs/navigation.md, tilt). ekf and kf-rk4
# need the 0.03 that absorbs their first-order step's and open loop's errors at 1 Hz; ekf-rk4's
# measurement is consistent with 5e-4 on the simulated trolley (tests/nav/test_consistency_estimated.py:
# tilt NIS 2.938 in its band), but a real vehicle's compensated tilt misses far more (the Husky
# bag: NIS 8.1 at 0.03; at 5e-4, 337 of 396 tilt updates gated, pitch / roll 0.27 / 0.34 ->
# 0.34 / 0.41 deg): 0.03, a safe value, until a profile gives its own (``[aiding] tilt_model_std``)
TILT_MODEL_STD = {"ekf-rk4": 0.03, "ekf": 0.03, "kf-rk4": 0.03}


def _with_tilt_model(opts: Options, filt: str, aid: dict) -> Options:
    """``opts`` with ``tilt_model_std`` set: as given; else ``tilt_dynamic_std`` when the option
    gives it (one allowance everywhere); else the profile's ``[aiding.tilt_model_std_by_filter]``
    value for ``filt`` (``gins calibrate aiding``'s estimate for that filter kind), else its
    ``[aiding] tilt_model_std``, else its ``tilt_dynamic_std`` (one allowance everywhere); else
    ``TILT_MODEL_STD[filt]``."""
    if opts.tilt_model_std is not None:
        v = opts.tilt_model_std
    elif opts.tilt_dynamic_std is not None:
        v = opts.tilt_dynamic_std
    elif filt in aid.get("tilt_model_std_by_filter", {}):
        v = aid["tilt_model_std_by_filter"][filt]
    elif "tilt_model_std" in aid:
        v = aid["tilt_model_std"]
    elif "tilt_dynamic_std" in aid:
        v = aid["tilt_dynamic_std"]
    else:
        v = TILT_MODEL_STD[filt]
    return replace(opts, tilt_model_std=tilt_axes(v))


def tilt_axes(v) -> tuple[float, float, float]:
    """A tilt allowance [m/s^2] given as one number or per body axis (x, y, z) as three."""
    a = np.broadcast_to(np.asarray(v, dtype=float), (3,))
    return (float(a[0]), float(a[1]), float(a[2]))


def _with_log_noise(opts: Options, lg: Log, aid: dict) -> tuple[Options, dict]:
    """``opts`` with the speed log's and the depth's white noise, when neither the option nor the
    profile gives it, estimated from the log's own records (``gins.calib.aiding_noise``: second
    differences), and where each level came from."""
    from gins.calib.aiding_noise import WHITE_CORRELATION, WHITE_TOLERANCE, second_difference_correlation, white_std

    src, new = {}, {}
    for key, stream in (("speed_std", "speed"), ("depth_std", "depth")):
        est = rho = None
        if stream in lg.streams and stream in lg[stream].columns:
            t, x = lg[stream]["t"].to_numpy(), lg[stream][stream].to_numpy(dtype=float)
            est = white_std(t, x)
            rho = second_difference_correlation(t, x) if est is None else None
        if getattr(opts, key) is not None:
            src[key] = "option"
        elif key in aid:
            src[key] = "profile [aiding]"
        elif est is not None:
            new[key], src[key] = est, "estimated from the log (second differences)"
        elif rho is not None and abs(rho - WHITE_CORRELATION) > WHITE_TOLERANCE:
            src[key] = (f"default (the {stream} record is not white noise on a signal: its second differences' "
                        f"lag-1 correlation {rho:+.2f}, white noise {WHITE_CORRELATION:+.2f})")
        else:
            src[key] = "default"
    return replace(opts, **new), src


def run_filter(lg: Log, prof: dict, filt: str = "ekf-rk4", opts: Options | None = None) -> NavResult:
    """Run ``filt`` (ekf-rk4 | ekf | kf-rk4) on an aligned log with a calibration profile.

    With ``opts.smooth`` the result's ``nav`` is the RTS-smoothed solution and ``forward`` the
    filter's; every ``*_std`` column comes from the covariance of the solution it sits beside.
    """
    sink = MemorySink()
    inp = inputs.from_log(lg)
    with Scratch() as scratch:
        res = run(inp, prof, filt, opts, sink, scratch)
    res.nav = sink.frames["nav"]
    res.forward = sink.frames.get("forward")
    res.dives = sink.frames.get("dives")   # a DataFrame (``run``'s is a ``Frame``)
    return res


def run(inp: inputs.FilterInput, prof: dict, filt: str, opts: Options | None, sink, scratch: Scratch,
        window: int | None = None, max_epochs: int | None = None, rows: int | None = None,
        block: int | None = None, progress=None, smoother_progress=None) -> NavResult:
    """Run ``filt`` over ``inp``, a window at a time, writing the solution to ``sink`` as it is made.

    The sink gets the forward solution's chunks under ``FORWARD`` (named ``forward`` when a smoothed
    solution follows under ``NAV``, else ``nav``, in ``sink.finish``) and the per-dive table;
    the smoother's records go into ``scratch``'s tables. ``window`` (IMU intervals), ``max_epochs``
    (aiding epochs per engine chunk), ``rows`` (rows per chunk of the smoothed solution) and
    ``block`` (epochs per block of the backward pass; None: the modules' defaults) bound the
    memory; the solution does not depend on them. ``progress(fraction)``, when given, is called
    after each chunk of the forward pass with the fraction of the log's time span done;
    ``smoother_progress(fraction)`` as the smoother's backward pass (the first half) and its
    smoothed rows (the second) are made.
    """
    # a small log before the compile cache is warm: the kernels as Python (gins.kernels)
    with kernels.kernels_for(inp.imu.n, engine.run_chunk):
        return _run(inp, prof, filt, opts, sink, scratch, window, max_epochs, rows, block, progress,
                    smoother_progress)


def _run(inp: inputs.FilterInput, prof: dict, filt: str, opts: Options | None, sink, scratch: Scratch,
         window: int | None, max_epochs: int | None, rows: int | None, block: int | None, progress,
         smoother_progress) -> NavResult:
    """``run``'s work."""
    opts = opts or Options()
    window = window or windows.WINDOW
    max_epochs = max_epochs or windows.MAX_EPOCHS
    rows = rows or smoothing.ROWS
    block = block or smoothing.BLOCK
    inp = inputs.with_imu_mount(inp, imu_mount(prof))   # the IMU in the body frame from here on
    opts, aiding_record = heading_aiding.with_heading_aiding(opts, inp.view, prof)
    su = _setup(inp, prof, filt, opts)
    lay, c, view = su.lay, su.consts, inp.view
    opts, noise_from = _with_log_noise(opts, view, prof.get("aiding", {}))
    opts = _with_tilt_model(opts, filt, prof.get("aiding", {}))
    run_aid = _run_aiding(inp, prof, opts, su)
    heading_std = run_aid.heading_std
    win = windows.Windows(inp, c, windows.Setting(prof, opts, su.decl, su.lat0, su.lon0, su.nz["a"][3],
                                                  su.fixes_aid, heading_std))
    psi0, pitch0, roll0, psi0_from = _initial_attitude(inp, opts, su, win, aiding_record["used"] == "ahrs")
    mp = _measurement_params(su.decl, opts, prof)
    x0 = _initial_state(lay, psi0, pitch0, roll0, su.lat0, su.lon0, su.h0, mp[MP_AOA])
    P0, q_psd = _prior_and_noise(lay, su.nz, opts, prof.get("aiding", {}), su.pos_std, su.h_std,
                                 frames.euler_to_dcm(psi0, pitch0, roll0),
                                 su.heading_bias_std if lay.has("HEADING_BIAS") else 0.0)
    gates = np.array([chi2_ppf(opts.gate_probability, m.dof) for m in REGISTRY])
    T_a, T_g = bias_time_constants(lay, su.nz)
    model = engine.EngineModel(q_psd, T_a, T_g, lay.nom, lay.err,
                               FILTERS[filt], int(opts.substeps), float(opts.cov_dt), gates, _touch_matrix(lay),
                               int(opts.recover_after), mp, bool(opts.curvature_noise))
    state = engine.EngineState.initial(x0, P0, inp.imu.read(0, 1, ["accel"])["accel"][0], len(REGISTRY))
    closed = FILTERS[filt] != engine.MODE_KF_RK4
    dvs = _segment_dives(view, su)
    t0 = c.t_first
    # the engine records each epoch for the smoother, and for the update terms (update_terms)
    record = bool(opts.smooth) or bool(opts.keep_updates)
    rec = smoothing.Records(lay, scratch, closed) if opts.smooth else None
    met = scratch.table("outcomes", {"row": np.int64, "kind": np.int64, "nis": np.float64, "acc": np.int8},
                        index=("row",)) if opts.smooth else None
    terms = update_terms.Collector(opts.keep_updates, lay.nom, lay.err, mp) if opts.keep_updates else None
    counts, nisw, divg = Counts(), NisWindows(), Divergence(_vmax(view))
    closure = np.full((len(dvs), 2), np.nan)
    closed_dive = np.zeros(len(dvs), dtype=bool)
    flight = DiveFlight(dvs) if (dvs and lay.has("CURRENT")) else None
    nine = np.r_[lay.e("POS"), lay.e("VEL"), lay.e("ATT")]
    covs, last, n_rows = [], None, 0

    def take(ch: windows.Chunk) -> None:
        """A chunk's solution rows to the sink, its measurements to the tallies, its records kept."""
        nonlocal last, n_rows
        states = ch.out if closed else kernels.impl(engine.apply_corrections)(ch.out, lay.nom, lay.err, ch.dx_out)
        cols = solution_columns(ch.t_ns, states, ch.cov, lay,
                                nis_columns(len(states), ch.r0, ch.m_row, ch.m_kind, ch.m_nis, ch.m_acc))
        sink.write(FORWARD, cols)
        t_rows = (ch.t_ns - t0) / NS
        divg.feed_states(t_rows, states[:, lay.n("VEL")], np.isfinite(states).all(axis=1))
        counts.feed(ch.m_kind, ch.m_acc)
        nisw.feed(ch.m_t, ch.m_kind, ch.m_nis)
        divg.feed(ch.m_t, ch.m_acc)
        _closures(dvs, closure, closed_dive, t0, ch)
        if flight is not None:
            flight.feed(cols)
        if rec is not None:
            rec.add(ch.r0, t_rows, ch.out, ch.cov, ch.dx_out, ch.hist)
            met.append({"row": ch.m_row, "kind": ch.m_kind, "nis": ch.m_nis, "acc": ch.m_acc})
        if terms is not None:
            terms.feed(ch)
        if opts.keep_cov:
            covs.append(ch.covs[:, nine][:, :, nine])
        last = cols
        n_rows += len(states)

    with _Behind() as behind:   # each chunk taken while the kernel runs the next
        for ch in windows.forward(inp, win, model, state, record, bool(opts.keep_cov), window, max_epochs):
            behind.submit(kernels.carried(take), ch)
            if progress is not None:
                progress(min(1.0, (ch.t_ns[-1] - t0) / max(c.t_last - t0, 1)))
        behind.join()
    last = last_row(last) if last is not None else None
    if counts.total.sum() == 0:
        raise InputError(f"{view.source}: no usable aiding measurements (mag heading, tilt, DR speed, depth, GPS)")
    recov = state.recoveries
    cnt = counts.as_dict(recov)
    warnings = su.warnings + _recovery_warnings(recov) + nisw.warnings()
    diverged_at = divg.time()
    if diverged_at is not None:
        warnings.append(f"the solution diverged at t = {diverged_at:.0f} s")
    smooth = opts.smooth and diverged_at is None and rec.ep.n > 1
    if opts.smooth and diverged_at is not None:
        warnings.append("not smoothed: the forward solution diverged")
    meta = {"filter": filt, "states": opts.states, "substeps": opts.substeps, "declination_deg": su.decl / DEG,
            "initial": {"lat_deg": su.lat0 / DEG, "lon_deg": su.lon0 / DEG, "h_m": su.h0, "heading_deg": psi0 / DEG,
                        "pitch_deg": pitch0 / DEG, "roll_deg": roll0 / DEG, "heading_from": psi0_from},
            "heading_aiding": aiding_record, "heading_source": aiding_record["used"], "counts": cnt,
            "imu_rate_hz": c.imu_rate_hz, "blocks": list(lay.blocks),
            "gps": "aid" if su.fixes_aid is not None else "reference", "holdout_s": [list(w) for w in opts.holdout],
            "smoothed": bool(smooth), "diverged": diverged_at is not None, "diverged_at_s": diverged_at,
            "recoveries": {m.name: {"count": int(recov[m.code, 0]), "first_t_s": float(recov[m.code, 1])}
                           for m in REGISTRY if recov[m.code, 0] > 0},
            "aoa_deg": float(mp[MP_AOA] / DEG),
            "noise": {"heading_std_deg": heading_std / DEG, "speed_std": run_aid.speed_std,
                      "depth_std": run_aid.depth_std, "tilt_dynamic_std": run_aid.tilt_dynamic_std,
                      "tilt_model_std": [float(a) for a in run_aid.tilt_model_std],
                      "from": noise_from,
                      **({"heading_bias_std_deg": su.heading_bias_std / DEG}
                         if lay.has("HEADING_BIAS") else {})}}
    sink.finish(FORWARD, "forward" if smooth else "nav", meta)
    sm = None
    cons = _consider(lay, prof, opts)
    meta["consider"] = {"speed_scale_std": cons.scale_std, "aoa_std_deg": cons.aoa_std / DEG}
    if smooth:
        widen = (lambda df: cons.widen(df, flight)) if flight is not None else None
        sm, last = _smooth(inp, lay, rec, met, dvs, scratch, sink, t0, rows, block, widen, smoother_progress)
        sink.finish(NAV, "nav", meta)
    div_ns = None if diverged_at is None else t0 + int(round(diverged_at * NS))
    dives_df = _dive_table(view, lay, dvs, closure, flight, sm, last, cons, div_ns) if dvs else None
    if dives_df is not None:
        sink.table("dives", dives_df, meta)
    nav_cov = np.concatenate(covs) if opts.keep_cov else None
    return NavResult(None, cnt, warnings, nav_cov, meta, None, dives_df, n_rows, last,
                     terms.result() if terms is not None else {})


class _Behind:
    """Work done one step behind the caller, in order, by a thread of its own: ``submit(f, *args)``
    waits for the piece before, then starts this one; ``join`` waits for the last. The engine's
    kernel lets go of the GIL, so that a chunk's solution table and tallies are made while the
    kernel runs the next chunk (the same work in the same order: the same numbers). A piece's
    error is raised by the next ``submit`` or ``join``; leaving the ``with`` block waits for the
    piece in flight."""

    def __init__(self) -> None:
        from concurrent.futures import ThreadPoolExecutor

        self._pool = ThreadPoolExecutor(1, thread_name_prefix="gins-chunks")
        self._pending = None

    def submit(self, f, *args) -> None:
        self.join()
        self._pending = self._pool.submit(f, *args)

    def join(self) -> None:
        if self._pending is not None:
            pending, self._pending = self._pending, None
            pending.result()

    def __enter__(self) -> _Behind:
        return self

    def __exit__(self, *exc) -> None:
        self._pool.shutdown(wait=True)
        self._pending = None


def _smooth(inp, lay: StateLayout, rec: smoothing.Records, met, dvs, scratch: Scratch, sink, t0: int, rows: int,
            block: int, widen=None, progress=None):
    """The backward pass and the smoothed solution, a chunk of rows at a time, into ``sink``
    (each chunk through ``widen``, the consider stds, when given; ``progress(fraction)``: the
    backward pass the first half, the rows the second)."""
    report = progress if progress is not None else (lambda f: None)
    group_of, cols, nom = None, np.zeros(0, np.int64), np.zeros(0, np.int64)
    if dvs and lay.has("CURRENT"):
        def group_of(t):
            return dives.epoch_groups(t0 + np.round(t * NS).astype(np.int64), dvs)
        cols = np.arange(lay.n_err)[lay.e("CURRENT")]
        nom = np.arange(lay.n_nom)[lay.n("CURRENT")]
    sm = smoothing.backward(rec, scratch, group_of, cols, nom, len(dvs), block, lambda f: report(0.5 * f))
    last = None
    n_rows = max(rec.nominal.n, 1)
    for r0, t_ns, states, cov in smoothing.smoothed_rows(rec, sm, inp.imu, t0, rows):
        i0, i1 = met.search("row", r0, "left"), met.search("row", r0 + len(states) - 1, "right")
        m = met.read(i0, i1)
        cols = solution_columns(t_ns, states, cov, lay, nis_columns(len(states), r0, m["row"], m["kind"], m["nis"],
                                                                    m["acc"]))
        if widen is not None:
            widen(cols)
        sink.write(NAV, cols)
        last = cols
        report(0.5 + 0.5 * (r0 + len(states)) / n_rows)
    return sm, last_row(last) if last is not None else None


def _consider(lay: StateLayout, prof: dict, opts: Options) -> Consider:
    """The flight constants the state leaves out, with their stds (``gins.nav.consider``): the speed
    scale (``[aiding] speed_scale_std``) when it is not estimated, the angle of attack (the
    profile's ``[flight] aoa_std_deg``, else ``AOA_GIVEN_STD_DEG`` for a given angle and
    ``AOA_STD_DEG`` for none) when it is not."""
    if not lay.has("CURRENT"):
        return Consider()
    aid, fl = prof.get("aiding", {}), prof.get("flight", {})
    scale = 0.0 if lay.has("SPEED_SCALE") else float(aid.get("speed_scale_std", SPEED_SCALE_STD))
    given = opts.aoa_deg is not None or "aoa_deg" in fl
    aoa = 0.0 if lay.has("AOA") else float(fl.get("aoa_std_deg", AOA_GIVEN_STD_DEG if given else AOA_STD_DEG)) * DEG
    return Consider(scale, aoa)


def _counts(kind_m, acc, recov) -> dict:
    c = Counts()
    c.feed(kind_m, acc)
    return c.as_dict(recov)


def _recovery_warnings(recov) -> list[str]:
    out = []
    for m in REGISTRY:
        if recov[m.code, 0] > 0:
            out.append(f"{m.name}: updates rejected repeatedly; the covariance of {', '.join(m.blocks)} was inflated "
                       f"and the sensor re-admitted {int(recov[m.code, 0])} time(s), first at "
                       f"t = {recov[m.code, 1]:.0f} s")
    return out


def _vmax(lg: Log) -> float:
    """The fastest logged speed [m/s] (0 without a speed log)."""
    if "speed" in lg.streams and "speed" in lg["speed"].columns and len(lg["speed"]):
        return float(np.nanmax(np.abs(lg["speed"]["speed"].to_numpy(dtype=float)), initial=0.0))
    return 0.0


def _closures(dvs, closure, done, t0: int, ch: windows.Chunk) -> None:
    """The forward filter's miss (the innovation, east and north [m]) at the first fix at or after
    each dive's coming up."""
    if done.all():
        return
    fix = np.flatnonzero(ch.m_kind == GPS_CODE)
    if not len(fix):
        return
    tg = t0 + np.round(ch.m_t[fix] * NS).astype(np.int64)
    for i, d in enumerate(dvs):
        if not done[i]:
            after = np.flatnonzero(tg >= d.t_up)
            if len(after):
                closure[i] = ch.m_innov[fix[after[0]], :2]
                done[i] = True


def _segment_dives(lg: Log, su: _Setup) -> list:
    if "depth" not in lg.streams or "depth" not in lg["depth"].columns:
        return []
    dp = lg["depth"]
    fx = su.fixes["t"].to_numpy() if su.fixes is not None else None
    return dives.segment(dp["t"].to_numpy(), dp["depth"].to_numpy(dtype=float), fx)


def _dive_table(lg, lay, dvs, closure, flight, smooth, last, cons: Consider, diverged_t_ns: int | None) -> Frame:
    """The per-dive table: DAC (the mean smoothed current over the underwater part, its std from
    the smoothed cross-covariances; without the smoother the forward current once the surfacing
    fix is in), widened by the flight constants the state leaves out (``gins.nav.consider``);
    distance through the water; the forward filter's closure. Nothing for a dive that ends after
    the solution diverged."""
    k = len(dvs)
    dac = np.full((k, 2), np.nan)
    dac_std = np.full((k, 2), np.nan)
    if lay.has("CURRENT") and smooth is not None and smooth.group_cov is not None:
        has = smooth.group_count > 0
        dac[has] = smooth.group_mean[has]
        dac_std[has] = np.sqrt(np.maximum(np.diagonal(smooth.group_cov, axis1=1, axis2=2)[has], 0))
    elif lay.has("CURRENT"):
        dac, dac_std = flight.current_after()
    if lay.has("CURRENT"):
        dac_std = np.hypot(dac_std, cons.current_std(flight))
    if diverged_t_ns is not None:
        gone = np.array([d.t_end >= diverged_t_ns for d in dvs])
        dac[gone], dac_std[gone], closure[gone] = np.nan, np.nan, np.nan
    dist = np.full(k, np.nan)
    if "speed" in lg.streams and "speed" in lg["speed"].columns:
        sp = lg["speed"]
        scale = 1.0
        if lay.has("SPEED_SCALE"):
            scale = 1.0 + float(last["speed_scale"])
        dist = np.array([dives.through_water_distance(sp["t"].to_numpy(), sp["speed"].to_numpy(dtype=float) * scale,
                                                d.t_down, d.t_up) for d in dvs])
    return Frame(dives.table_columns(dvs, dac, dac_std, dist, closure))


def last_row(table) -> pd.Series | dict:
    """The last row of a solution chunk: a DataFrame's as a Series, ``solution_columns``' arrays'
    as a dict (column -> value)."""
    if isinstance(table, dict):
        return {c: v[-1] for c, v in table.items()}
    return table.iloc[-1]


def solution_table(t_ns, states, cov, lay: StateLayout, extra: dict | None = None) -> pd.DataFrame:
    """``solution_columns`` as a DataFrame."""
    import pandas as pd

    return pd.DataFrame(solution_columns(t_ns, states, cov, lay, extra))


def solution_columns(t_ns, states, cov, lay: StateLayout, extra: dict | None = None) -> dict[str, np.ndarray]:
    """The solution's columns (name -> array, in the table's order) from the nominal states and the
    covariance summaries (engine.summarize), then the columns ``extra`` (the NIS columns): what the
    sinks write column by column, with no table in between."""
    n = lay.n_err
    q = states[:, lay.n("ATT")]
    pos = states[:, lay.n("POS")]
    vel = states[:, lay.n("VEL")]
    C = frames.quat_to_dcm(q)
    h, p, r = frames.dcm_to_euler(C)
    d = {"t": t_ns, "lat": np.degrees(pos[:, 0]), "lon": np.degrees(pos[:, 1]), "alt": pos[:, 2],
         "v_e": vel[:, 0], "v_n": vel[:, 1], "v_u": vel[:, 2],
         "heading": np.degrees(h), "pitch": np.degrees(p), "roll": np.degrees(r)}
    sd = np.sqrt(np.maximum(cov[:, :n], 0))
    sp, sv = sd[:, lay.e("POS")], sd[:, lay.e("VEL")]
    d.update({"lat_std": sp[:, 1], "lon_std": sp[:, 0], "alt_std": sp[:, 2],
              "v_e_std": sv[:, 0], "v_n_std": sv[:, 1], "v_u_std": sv[:, 2]})
    # Euler-angle std from the full phi covariance through the exact Jacobian
    J = kernels.impl(euler_jacobians)(np.ascontiguousarray(C))
    var_e = _diag_sandwich(J, cov[:, n:n + 9].reshape(-1, 3, 3))
    d.update({"heading_std": np.degrees(np.sqrt(np.maximum(var_e[:, 0], 0))),
              "pitch_std": np.degrees(np.sqrt(np.maximum(var_e[:, 1], 0))),
              "roll_std": np.degrees(np.sqrt(np.maximum(var_e[:, 2], 0)))})
    ba, bg = states[:, lay.n("BA")], states[:, lay.n("BG")]
    if lay.has("BA_RW"):
        ba = ba + states[:, lay.n("BA_RW")]
        bg = bg + states[:, lay.n("BG_RW")]
    sba = np.sqrt(np.maximum(cov[:, n + 9:n + 12], 0))
    sbg = np.sqrt(np.maximum(cov[:, n + 12:n + 15], 0))
    for i, a in enumerate("xyz"):
        d[f"ba_{a}"] = ba[:, i]
        d[f"bg_{a}"] = bg[:, i]
        d[f"ba_{a}_std"] = sba[:, i]
        d[f"bg_{a}_std"] = sbg[:, i]
    if lay.has("CURRENT"):
        c, sc = states[:, lay.n("CURRENT")], sd[:, lay.e("CURRENT")]
        d.update({"current_e": c[:, 0], "current_n": c[:, 1], "current_e_std": sc[:, 0], "current_n_std": sc[:, 1]})
    if lay.has("SPEED_SCALE"):
        d["speed_scale"] = states[:, lay.n("SPEED_SCALE")][:, 0]
        d["speed_scale_std"] = sd[:, lay.e("SPEED_SCALE")][:, 0]
    if lay.has("AOA"):
        d["aoa"] = np.degrees(states[:, lay.n("AOA")][:, 0])
        d["aoa_std"] = np.degrees(sd[:, lay.e("AOA")][:, 0])
    d.update(extra or {})
    return d


def _diag_sandwich(J: np.ndarray, P: np.ndarray) -> np.ndarray:
    """The diagonals (n, 3) of ``J P J^T`` for (n, 3, 3) stacks: ``np.einsum("nij,njk,nik->ni", J,
    P, J)`` to the bit (the same products, (J_ij P_jk) J_ik, summed in the same order) at half its cost."""
    out = np.empty((len(J), 3))
    for i in range(3):
        acc = None
        for j in range(3):
            for k in range(3):
                term = J[:, i, j] * P[:, j, k] * J[:, i, k]
                acc = term if acc is None else acc + term
        out[:, i] = acc
    return out
