"""Run one of the three filters on a log: the library API behind ``gins process``.

>>> from gins.io import read_log
>>> from gins import profile
>>> from gins.nav.filters import run_filter
>>> res = run_filter(read_log("trolley.mcap"), profile.load("calibration/estimated.toml"), "ekf-rk4")
>>> res.nav.head()
"""

from __future__ import annotations

import datetime as dt
import logging
from dataclasses import dataclass, field

import numpy as np
import pandas as pd
from scipy.stats import chi2

from gins import frames, geomag
from gins.calib import mag as magcal
from gins.errors import InputError
from gins.io.streams import Log, stream_units
from gins.nav import kernel
from gins.nav.initial_alignment import circular_mean, coarse_level
from gins.nav.measurements import euler_jacobian, euler_jacobians
from gins.profile import axis_values
from gins.units import DEG, NS

log = logging.getLogger(__name__)

FILTERS = {"ekf-rk4": kernel.MODE_EKF_RK4, "ekf": kernel.MODE_EKF, "kf-rk4": kernel.MODE_KF_RK4}
KIND_NAMES = {kernel.HEADING: "heading", kernel.GRAVITY: "tilt", kernel.DR_VELOCITY: "dr_velocity",
              kernel.HEIGHT: "depth"}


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
    tilt_dynamic_std: float | None = None   # m/s^2 allowance for vehicle accelerations
    speed_std: float | None = None
    depth_std: float | None = None
    init_lat: float | None = None
    init_lon: float | None = None
    init_heading: float | None = None   # deg
    init_pos_std: float = 5.0
    init_vel_std: float = 0.2
    init_tilt_std_deg: float = 1.0
    init_heading_std_deg: float = 5.0
    use: tuple[str, ...] = ("heading", "tilt", "dr_velocity", "depth")
    keep_cov: bool = False


@dataclass
class NavResult:
    nav: pd.DataFrame
    counts: dict
    warnings: list[str] = field(default_factory=list)
    covariances: np.ndarray | None = None
    meta: dict = field(default_factory=dict)


def _imu_arrays(lg: Log):
    imu = lg["imu"]
    cols = ["gyro_x", "gyro_y", "gyro_z", "accel_x", "accel_y", "accel_z"]
    miss = [c for c in cols if c not in imu.columns]
    if miss:
        raise InputError(f"{lg.source}: imu stream lacks {', '.join(miss)}")
    t = imu["t"].to_numpy()
    x = imu[cols].to_numpy(dtype=float)
    ok = np.isfinite(x).all(axis=1) & (np.abs(x[:, :3]) < 50).all(axis=1) & (np.abs(x[:, 3:]) < 500).all(axis=1)
    order_ok = np.concatenate([[True], np.diff(t) > 0])
    keep = ok & order_ok
    dropped = int((~keep).sum())
    return t[keep], x[keep, :3], x[keep, 3:], dropped


def _noise(prof: dict):
    try:
        g, a = prof["imu"]["gyro"], prof["imu"]["accel"]
    except (KeyError, TypeError):
        raise InputError("profile lacks [imu.gyro] / [imu.accel] noise constants") from None
    from gins.sim.defaults import DEFAULT_MEMS

    vals = {}
    for name, sec, key in (("g", g, "gyro"), ("a", a, "accel")):
        T, K1, K2, K3 = (np.array(axis_values(sec, k)) for k in ("T", "K1", "K2", "K3"))
        if "bias_init_std" not in sec:
            # an Allan fit says nothing of the turn-on bias (it changes from run to run)
            log.info("profile has no imu.%s.bias_init_std: using the default MEMS prior", key)
        b0 = np.array(axis_values(sec, "bias_init_std", DEFAULT_MEMS["imu"][key]["bias_init_std"]))
        vals[name] = (T, K1, K2, K3, b0)
    return vals


def _mag_heading(lg: Log, prof: dict, t_imu, accel, decl_rad, band):
    """True magnetic heading [rad] at each mag sample, tilt from the averaged accelerometer."""
    if "mag" not in lg or len(lg["mag"]) == 0:
        return None, None, None
    mg = lg["mag"]
    mp = prof.get("mag", {})
    units = stream_units("mag", mg.columns, lg.stream_meta.get("mag")).get("mag_x", "T")
    b = mp.get("hard_iron_counts" if units == "counts" else "hard_iron_T", [0.0, 0.0, 0.0])
    W = np.asarray(mp.get("soft_iron", np.eye(3)), dtype=float)
    mount = frames.mount_matrix(mp.get("mount", "flu"))
    t = mg["t"].to_numpy()
    m = mg[["mag_x", "mag_y", "mag_z"]].to_numpy(dtype=float)
    h_body = magcal.apply(m, b, W) @ mount.T
    f = _window_mean(t_imu, accel, t, _interval(t))
    g = np.linalg.norm(f, axis=1)
    pitch, roll = frames.level_from_specific_force(f)
    psi = frames.tilt_compensated_heading(h_body, pitch, roll, decl_rad)
    psi = np.where(np.abs(g / 9.80665 - 1) < band, psi, np.nan)
    ok = np.isfinite(h_body).all(axis=1)
    return t[ok], psi[ok], h_body[ok]


def _interval(t):
    d = np.diff(t)
    med = float(np.median(d)) if len(d) else NS
    return med


def _window_mean(t_imu, accel, t, width_ns):
    """Mean of IMU samples (specific force or rate) over a window of ``width_ns`` centred on each t."""
    c = np.concatenate([[np.zeros(3)], np.cumsum(accel, axis=0)])
    lo = np.searchsorted(t_imu, t - width_ns / 2, side="left")
    hi = np.searchsorted(t_imu, t + width_ns / 2, side="right")
    hi = np.maximum(hi, lo + 1)
    lo = np.minimum(lo, len(t_imu) - 1)
    hi = np.minimum(hi, len(t_imu))
    n = (hi - lo)[:, None]
    return (c[hi] - c[lo]) / np.maximum(n, 1)


def _speed_at(lg: Log, t) -> np.ndarray:
    """Speed [m/s] at times t from the speed stream (nearest earlier sample), 0 without one."""
    if "speed" not in lg or len(lg["speed"]) == 0:
        return np.zeros(len(t))
    sp = lg["speed"]
    ts = sp["t"].to_numpy()
    i = np.clip(np.searchsorted(ts, t, side="right") - 1, 0, len(ts) - 1)
    v = np.abs(sp["speed"].to_numpy(dtype=float)[i])
    return np.where(np.isfinite(v), v, 0.0)


def _heading_noise(lg: Log, prof: dict, lat, lon) -> float:
    """Magnetic heading noise [rad] from the sensor model: field noise over the horizontal field
    and a 0.1 deg calibration floor (the tilt comes from the filter, whose error is in H)."""
    date = dt.datetime.fromtimestamp(lg.t0() / NS, dt.UTC).replace(tzinfo=None)
    try:
        B = geomag.field_enu(np.degrees(lat), np.degrees(lon), 0.0, date)
    except InputError:
        return 1.0 * DEG
    bh = float(np.hypot(B[0], B[1]))
    noise = float(prof.get("mag", {}).get("noise_T", 1e-7))
    return float(np.sqrt((noise / bh) ** 2 + (0.1 * DEG) ** 2))


def _declination(lg: Log, prof: dict, lat, lon):
    mp = prof.get("mag", {})
    if "declination_deg" in mp:
        return float(mp["declination_deg"]) * DEG
    if "declination_deg" in lg.meta:
        return float(lg.meta["declination_deg"]) * DEG
    date = dt.datetime.fromtimestamp(lg.t0() / NS, dt.UTC).replace(tzinfo=None)
    return geomag.declination_deg(geomag.field_enu(np.degrees(lat), np.degrees(lon), 0.0, date)) * DEG


def _initial_position(lg: Log, opts: Options):
    if opts.init_lat is not None and opts.init_lon is not None:
        h = 0.0
        if "depth" in lg and len(lg["depth"]):
            h = -float(lg["depth"]["depth"].iloc[0])
        return opts.init_lat * DEG, opts.init_lon * DEG, h, opts.init_pos_std
    if "gps" in lg and len(lg["gps"]):
        g = lg["gps"]
        ok = np.isfinite(g["lat"]) & np.isfinite(g["lon"])
        if "fix" in g.columns:
            ok &= g["fix"] >= 0
        if ok.any():
            r = g[ok].iloc[0]
            std = float(r["h_std"]) if "h_std" in g.columns and np.isfinite(r["h_std"]) else opts.init_pos_std
            h = float(r["alt"]) if "alt" in g.columns and np.isfinite(r["alt"]) else 0.0
            if "depth" in lg and len(lg["depth"]):
                h = -float(lg["depth"]["depth"].iloc[0])
            return float(r["lat"]) * DEG, float(r["lon"]) * DEG, h, max(std, 0.01)
    raise InputError(f"{lg.source}: no initial position: the log has no GPS fix; give --init-lat and --init-lon")


def run_filter(lg: Log, prof: dict, filt: str = "ekf-rk4", opts: Options | None = None) -> NavResult:
    """Run ``filt`` (ekf-rk4 | ekf | kf-rk4) on an aligned log with a calibration profile."""
    opts = opts or Options()
    if filt not in FILTERS:
        raise InputError(f"unknown filter {filt!r} (ekf-rk4, ekf, kf-rk4)")
    if opts.states not in (15, 21):
        raise InputError("--states must be 15 or 21")
    lg.require(["imu"], f"the {filt} filter")
    if not any(s in lg for s in ("mag", "speed", "depth")):
        lg.require(["mag", "speed"], f"the {filt} filter (aiding)")
    warnings: list[str] = []
    t_ns, gyro, accel, dropped_imu = _imu_arrays(lg)
    if len(t_ns) < 2:
        raise InputError(f"{lg.source}: fewer than two valid IMU samples")
    if dropped_imu:
        warnings.append(f"{dropped_imu} IMU samples with NaN, out-of-range values or repeated stamps skipped")
    t0 = int(t_ns[0])
    t = (t_ns - t0) / NS
    d = np.diff(t)
    med = float(np.median(d))
    rate = 1.0 / med
    gaps = np.flatnonzero(d > 5 * med)
    for i in gaps[:5]:
        warnings.append(f"IMU gap of {d[i]:.2f} s at t = {t[i]:.1f} s: propagated across it")
    lat0, lon0, h0, pos_std = _initial_position(lg, opts)
    decl = _declination(lg, prof, lat0, lon0)
    nz = _noise(prof)
    aid = prof.get("aiding", {})
    band = opts.tilt_band_g
    # --- measurements, one block of arrays per kind: (t_ns, z (k, 3), R (k, 3, 3))
    blocks: list[tuple[int, np.ndarray, np.ndarray, np.ndarray]] = []

    def add(kind, tt, z, R):
        if len(tt):
            blocks.append((kind, np.asarray(tt, dtype=np.int64), np.asarray(z, dtype=float), np.asarray(R, float)))

    def diag3(v, k):
        R = np.zeros((k, 3, 3))
        R[:, 0, 0], R[:, 1, 1], R[:, 2, 2] = v[:, 0], v[:, 1], v[:, 2]
        return R

    t_mag, psi_mag, h_mag = _mag_heading(lg, prof, t_ns, accel, decl, band)
    K3a = nz["a"][3]
    sig_dyn = opts.tilt_dynamic_std if opts.tilt_dynamic_std is not None else aid.get("tilt_dynamic_std", 0.03)
    t_tilt = t_mag if t_mag is not None and len(t_mag) > 1 else t_ns[0] + np.arange(0, int(t[-1]) + 1) * NS
    width = _interval(t_tilt) if len(t_tilt) > 1 else NS
    n_in = max(round(width / (med * NS)), 1)
    if opts.heading_std_deg is not None:
        sig_h = opts.heading_std_deg * DEG
    elif "heading_std_deg" in aid:
        sig_h = float(aid["heading_std_deg"]) * DEG
    else:
        sig_h = _heading_noise(lg, prof, lat0, lon0)
    if t_mag is not None and "heading" in opts.use:
        k = len(t_mag)
        add(kernel.HEADING, t_mag, h_mag, diag3(np.tile([sig_h**2, 1.0, 1.0], (k, 1)), k))
    # tilt: the mean specific force over each aiding interval (mag epochs, else 1 Hz); the
    # centripetal acceleration of a turn (rate x speed) is no gravity: it widens the noise
    if "tilt" in opts.use:
        f_mean = _window_mean(t_ns, accel, t_tilt, width)
        w_mean = _window_mean(t_ns, gyro, t_tilt, width)
        spd = _speed_at(lg, t_tilt)
        ok = np.abs(np.linalg.norm(f_mean, axis=1) / 9.80665 - 1) < band
        var = K3a**2 * rate / n_in + sig_dyn**2 + ((np.linalg.norm(w_mean, axis=1) * spd) ** 2)[:, None]
        add(kernel.GRAVITY, t_tilt[ok], f_mean[ok], diag3(var[ok], int(ok.sum())))
    if "speed" in lg and "dr_velocity" in opts.use and t_mag is not None and np.isfinite(psi_mag).sum() > 1:
        sp = lg["speed"]
        ts = sp["t"].to_numpy()
        sv = sp["speed"].to_numpy(dtype=float)
        okp = np.isfinite(psi_mag)
        ps = np.interp(ts, t_mag[okp], np.unwrap(psi_mag[okp]), left=np.nan, right=np.nan)
        th, _ = frames.level_from_specific_force(_window_mean(t_ns, accel, ts, width))
        sig_s = opts.speed_std if opts.speed_std is not None else aid.get("speed_std", 0.02)
        ok = np.isfinite(sv) & np.isfinite(ps) & np.isfinite(th) & (sv >= 0) & (sv <= 10)
        sv, ps, th, ts = sv[ok], ps[ok], th[ok], ts[ok]
        ct, st, cp, spp = np.cos(th), np.sin(th), np.cos(ps), np.sin(ps)
        v = sv[:, None] * np.stack([ct * spp, ct * cp, st], -1)
        J = np.zeros((len(sv), 3, 3))  # d(V_dr)/d(speed, heading, pitch)
        J[:, 0] = np.stack([ct * spp, sv * ct * cp, -sv * st * spp], -1)
        J[:, 1] = np.stack([ct * cp, -sv * ct * spp, -sv * st * cp], -1)
        J[:, 2] = np.stack([st, np.zeros_like(sv), sv * ct], -1)
        R = J @ np.diag([sig_s**2, sig_h**2, (0.5 * DEG) ** 2]) @ np.transpose(J, (0, 2, 1)) + np.eye(3) * 1e-6
        add(kernel.DR_VELOCITY, ts, v, R)
    if "depth" in lg and "depth" in opts.use:
        dp = lg["depth"]
        sig_d = opts.depth_std if opts.depth_std is not None else aid.get("depth_std", 0.05)
        d = dp["depth"].to_numpy(dtype=float)
        ok = np.isfinite(d)
        k = int(ok.sum())
        z = np.zeros((k, 3))
        z[:, 0] = -d[ok]
        add(kernel.HEIGHT, dp["t"].to_numpy()[ok], z, diag3(np.tile([sig_d**2, 1.0, 1.0], (k, 1)), k))
    if not blocks:
        raise InputError(f"{lg.source}: no usable aiding measurements (mag heading, tilt, DR speed, depth)")
    t_all = np.concatenate([b[1] for b in blocks])
    order = np.argsort(t_all, kind="stable")
    t_m = (t_all[order] - t0) / NS
    kind_m = np.concatenate([np.full(len(b[1]), b[0], dtype=np.int64) for b in blocks])[order]
    z_m = np.ascontiguousarray(np.concatenate([b[2] for b in blocks])[order])
    R_m = np.ascontiguousarray(np.concatenate([b[3] for b in blocks])[order])
    # --- initial state
    w = t_ns <= t_ns[0] + opts.align_s * NS
    pitch0, roll0 = coarse_level(accel[w])
    if opts.init_heading is not None:
        psi0 = opts.init_heading * DEG
    else:
        if t_mag is None:
            raise InputError(f"{lg.source}: no magnetometer for the initial heading; give --init-heading")
        sel = t_mag <= t_ns[0] + max(opts.align_s, 3 * _interval(t_mag) / NS) * NS
        psi0 = circular_mean(psi_mag[sel] if sel.any() else psi_mag[:1])
    ns = opts.states
    x0 = np.zeros(16)
    x0[0:4] = frames.euler_to_quat(psi0, pitch0, roll0)
    x0[7], x0[8], x0[9] = lat0, lon0, h0
    Ta, K1a, K2a, K3a, b0a = nz["a"]
    Tg, K1g, K2g, K3g, b0g = nz["g"]
    P0 = np.zeros((ns, ns))
    P0[0:2, 0:2] = np.eye(2) * pos_std**2
    P0[2, 2] = max(pos_std, 1.0) ** 2
    P0[3:6, 3:6] = np.eye(3) * opts.init_vel_std**2
    C0 = frames.euler_to_dcm(psi0, pitch0, roll0)
    # attitude prior in Euler terms, mapped to phi through the inverse Jacobian
    Jinv = np.linalg.inv(euler_jacobian(C0))
    Pe = np.diag([(opts.init_heading_std_deg * DEG) ** 2, (opts.init_tilt_std_deg * DEG) ** 2,
                  (opts.init_tilt_std_deg * DEG) ** 2])
    P0[6:9, 6:9] = Jinv @ Pe @ Jinv.T
    q_psd = np.zeros(ns)
    q_psd[3:6] = K3a**2
    q_psd[6:9] = K3g**2
    if ns == 15:
        P0[9:12, 9:12] = np.diag(b0a**2 + K1a**2 / (2 * Ta))
        P0[12:15, 12:15] = np.diag(b0g**2 + K1g**2 / (2 * Tg))
        q_psd[9:12] = (K1a / Ta) ** 2 + K2a**2
        q_psd[12:15] = (K1g / Tg) ** 2 + K2g**2
    else:
        P0[9:12, 9:12] = np.diag(K1a**2 / (2 * Ta))
        P0[12:15, 12:15] = np.diag(K1g**2 / (2 * Tg))
        P0[15:18, 15:18] = np.diag(b0a**2)
        P0[18:21, 18:21] = np.diag(b0g**2)
        q_psd[9:12] = (K1a / Ta) ** 2
        q_psd[12:15] = (K1g / Tg) ** 2
        q_psd[15:18] = K2a**2
        q_psd[18:21] = K2g**2
    gates = chi2.ppf(opts.gate_probability, [1, 2, 3])
    states, pdiag, nis, accepted, covs = kernel.run(
        t, gyro, accel, t_m, kind_m, z_m, R_m, x0, P0, q_psd, Ta.astype(float), Tg.astype(float),
        FILTERS[filt], int(opts.substeps), float(opts.cov_dt), gates, ns, bool(opts.keep_cov), float(decl))
    nav = _nav_table(t_ns, states, pdiag, ns)
    counts = {}
    for kcode, name in KIND_NAMES.items():
        sel = kind_m == kcode
        counts[name] = {"used": int((accepted[sel] == 1).sum()), "rejected": int((accepted[sel] == 0).sum()),
                        "total": int(sel.sum())}
    # per-epoch NIS and accepted flags: the last measurement of each kind within the epoch
    ep = np.clip(np.searchsorted(t, t_m, side="left"), 0, len(t) - 1)
    for kcode, name in KIND_NAMES.items():
        col = np.full(len(t), np.nan)
        flag = np.full(len(t), -1, dtype=np.int8)
        sel = kind_m == kcode
        col[ep[sel]] = nis[sel]
        flag[ep[sel]] = accepted[sel]
        nav[f"nis_{name}"] = col
        nav[f"accepted_{name}"] = flag
    warnings += _divergence(t, t_m, kind_m, nis)
    meta = {"filter": filt, "states": ns, "substeps": opts.substeps, "declination_deg": decl / DEG,
            "initial": {"lat_deg": lat0 / DEG, "lon_deg": lon0 / DEG, "h_m": h0, "heading_deg": psi0 / DEG,
                        "pitch_deg": pitch0 / DEG, "roll_deg": roll0 / DEG}, "counts": counts,
            "imu_rate_hz": rate}
    return NavResult(nav, counts, warnings, covs if opts.keep_cov else None, meta)


def _divergence(t, t_m, kind_m, nis, window_s: float = 60.0) -> list[str]:
    """Spans where the mean NIS per degree of freedom stays above its 99.9% band."""
    out = []
    dof = np.where(kind_m == kernel.GRAVITY, 3, np.where(kind_m == kernel.DR_VELOCITY, 3, 1))
    ok = np.isfinite(nis)
    if ok.sum() < 10:
        return out
    tm, r, df = t_m[ok], nis[ok] / dof[ok], dof[ok]
    edges = np.arange(tm[0], tm[-1] + window_s, window_s)
    bad = []
    for a, b in zip(edges[:-1], edges[1:], strict=True):
        s = (tm >= a) & (tm < b)
        if s.sum() >= 5:
            k = df[s].sum()
            if r[s].mean() > chi2.ppf(0.999, k) / k:
                bad.append((a, b))
    if bad:
        spans = ", ".join(f"{a:.0f}-{b:.0f} s" for a, b in bad[:5])
        out.append(f"innovations persistently larger than the filter expects (NIS above its 99.9% band) in {spans}"
                   + (f" and {len(bad) - 5} more windows" if len(bad) > 5 else ""))
    return out


def _nav_table(t_ns, states, pdiag, ns) -> pd.DataFrame:
    q = states[:, 0:4]
    h, p, r = frames.quat_to_euler(q)
    d = {"t": t_ns, "lat": np.degrees(states[:, 7]), "lon": np.degrees(states[:, 8]), "alt": states[:, 9],
         "v_e": states[:, 4], "v_n": states[:, 5], "v_u": states[:, 6],
         "heading": np.degrees(h), "pitch": np.degrees(p), "roll": np.degrees(r)}
    sd = np.sqrt(np.maximum(pdiag, 0))
    d.update({"lat_std": sd[:, 1], "lon_std": sd[:, 0], "alt_std": sd[:, 2],
              "v_e_std": sd[:, 3], "v_n_std": sd[:, 4], "v_u_std": sd[:, 5]})
    # Euler-angle std through the exact Jacobian (diagonal of phi covariance: an approximation)
    C = frames.quat_to_dcm(q)
    J = euler_jacobians(np.ascontiguousarray(C))
    var_phi = pdiag[:, 6:9]
    var_e = np.einsum("nij,nj->ni", J**2, var_phi)
    d.update({"heading_std": np.degrees(np.sqrt(var_e[:, 0])), "pitch_std": np.degrees(np.sqrt(var_e[:, 1])),
              "roll_std": np.degrees(np.sqrt(var_e[:, 2]))})
    for i, a in enumerate("xyz"):
        d[f"ba_{a}"] = states[:, 10 + i]
        d[f"bg_{a}"] = states[:, 13 + i]
        d[f"ba_{a}_std"] = sd[:, 9 + i] if ns == 15 else np.hypot(sd[:, 9 + i], sd[:, 15 + i])
        d[f"bg_{a}_std"] = sd[:, 12 + i] if ns == 15 else np.hypot(sd[:, 12 + i], sd[:, 18 + i])
    return pd.DataFrame(d)


