"""Run one of the three filters on a log: the library API behind ``gins process``.

>>> from gins.io import read_log
>>> from gins import profile
>>> from gins.nav.filters import run_filter
>>> res = run_filter(read_log("trolley.mcap"), profile.load("calibration/estimated.toml"), "ekf-rk4")
>>> res.nav.head()
"""

from __future__ import annotations

import logging
from dataclasses import dataclass, field

import numpy as np
import pandas as pd
from scipy.stats import chi2

from gins import frames, geomag
from gins.errors import InputError
from gins.io.streams import Log
from gins.nav import engine
from gins.nav.aiding import AidingData, interval_ns, log_date
from gins.nav.attitude import euler_jacobian, euler_jacobians
from gins.nav.initial_alignment import circular_mean, coarse_level
from gins.nav.measurements import BY_CODE, REGISTRY, Measurements
from gins.nav.measurements.base import MP_DECLINATION, MP_SIZE
from gins.nav.state import StateLayout, ins_layout
from gins.profile import axis_values
from gins.units import DEG, NS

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


def _declination(lg: Log, prof: dict, lat, lon):
    mp = prof.get("mag", {})
    if "declination_deg" in mp:
        return float(mp["declination_deg"]) * DEG
    if "declination_deg" in lg.meta:
        return float(lg.meta["declination_deg"]) * DEG
    return geomag.declination_deg(geomag.field_enu(np.degrees(lat), np.degrees(lon), 0.0, log_date(lg))) * DEG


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


def _measurements(aiding: AidingData, use) -> list[tuple[int, Measurements]]:
    """Each registered model's measurements, for the models in ``use``."""
    out = []
    for model in REGISTRY:
        if model.name in use:
            ms = model.prepare(aiding)
            if ms is not None and len(ms.t):
                out.append((model.code, ms))
    return out


def _merge(blocks: list[tuple[int, Measurements]], t0: int):
    """All measurements in time order: (t [s from t0], kind, z, R)."""
    t_all = np.concatenate([ms.t for _, ms in blocks])
    order = np.argsort(t_all, kind="stable")
    t_m = (t_all[order] - t0) / NS
    kind = np.concatenate([np.full(len(ms.t), code, dtype=np.int64) for code, ms in blocks])[order]
    z = np.ascontiguousarray(np.concatenate([ms.z for _, ms in blocks])[order])
    R = np.ascontiguousarray(np.concatenate([ms.R for _, ms in blocks])[order])
    return t_m, kind, z, R


def _initial_state(lay: StateLayout, psi0, pitch0, roll0, lat0, lon0, h0) -> np.ndarray:
    x0 = np.zeros(lay.n_nom)
    x0[lay.n("ATT")] = frames.euler_to_quat(psi0, pitch0, roll0)
    x0[lay.n("POS")] = lat0, lon0, h0
    return x0


def _prior_and_noise(lay: StateLayout, nz: dict, opts: Options, pos_std, C0) -> tuple[np.ndarray, np.ndarray]:
    """P0 and the continuous noise densities q (per error state) of each block."""
    Ta, K1a, K2a, K3a, b0a = nz["a"]
    Tg, K1g, K2g, K3g, b0g = nz["g"]
    n = lay.n_err
    P0 = np.zeros((n, n))
    q = np.zeros(n)
    e = lay.e
    P0[e("POS"), e("POS")] = np.diag([pos_std**2, pos_std**2, max(pos_std, 1.0) ** 2])
    P0[e("VEL"), e("VEL")] = np.eye(3) * opts.init_vel_std**2
    # attitude prior in Euler terms, mapped to phi through the inverse Jacobian
    Jinv = np.linalg.inv(euler_jacobian(C0))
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
        P0[e("BA"), e("BA")] = np.diag(b0a**2 + K1a**2 / (2 * Ta))
        P0[e("BG"), e("BG")] = np.diag(b0g**2 + K1g**2 / (2 * Tg))
        q[e("BA")] = (K1a / Ta) ** 2 + K2a**2
        q[e("BG")] = (K1g / Tg) ** 2 + K2g**2
    return P0, q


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
    for i in np.flatnonzero(d > 5 * med)[:5]:
        warnings.append(f"IMU gap of {d[i]:.2f} s at t = {t[i]:.1f} s: propagated across it")
    lat0, lon0, h0, pos_std = _initial_position(lg, opts)
    decl = _declination(lg, prof, lat0, lon0)
    nz = _noise(prof)
    aiding = AidingData(lg, prof, opts, t_ns, gyro, accel, decl, lat0, lon0, nz["a"][3])
    blocks = _measurements(aiding, opts.use)
    if not blocks:
        raise InputError(f"{lg.source}: no usable aiding measurements (mag heading, tilt, DR speed, depth)")
    t_m, kind_m, z_m, R_m = _merge(blocks, t0)
    # --- initial state
    w = t_ns <= t_ns[0] + opts.align_s * NS
    pitch0, roll0 = coarse_level(accel[w])
    mh = aiding.mag_heading()
    if opts.init_heading is not None:
        psi0 = opts.init_heading * DEG
    else:
        if mh is None:
            raise InputError(f"{lg.source}: no magnetometer for the initial heading; give --init-heading")
        sel = mh.t <= t_ns[0] + max(opts.align_s, 3 * interval_ns(mh.t) / NS) * NS
        psi0 = circular_mean(mh.psi[sel] if sel.any() else mh.psi[:1])
    lay = ins_layout(opts.states)
    x0 = _initial_state(lay, psi0, pitch0, roll0, lat0, lon0, h0)
    P0, q_psd = _prior_and_noise(lay, nz, opts, pos_std, frames.euler_to_dcm(psi0, pitch0, roll0))
    gates = chi2.ppf(opts.gate_probability, [1, 2, 3])
    mp = np.zeros(MP_SIZE)
    mp[MP_DECLINATION] = decl
    states, pdiag, nis, accepted, covs = engine.run(
        t, gyro, accel, t_m, kind_m, z_m, R_m, x0, P0, q_psd, nz["a"][0].astype(float), nz["g"][0].astype(float),
        lay.nom, lay.err, FILTERS[filt], int(opts.substeps), float(opts.cov_dt), gates, bool(opts.keep_cov), mp)
    nav = _nav_table(t_ns, states, pdiag, lay)
    counts = {}
    ep = np.clip(np.searchsorted(t, t_m, side="left"), 0, len(t) - 1)
    for model in REGISTRY:
        sel = kind_m == model.code
        counts[model.name] = {"used": int((accepted[sel] == 1).sum()), "rejected": int((accepted[sel] == 0).sum()),
                              "total": int(sel.sum())}
        # per-epoch NIS and accepted flags: the last measurement of each kind within the epoch
        col = np.full(len(t), np.nan)
        flag = np.full(len(t), -1, dtype=np.int8)
        col[ep[sel]] = nis[sel]
        flag[ep[sel]] = accepted[sel]
        nav[f"nis_{model.name}"] = col
        nav[f"accepted_{model.name}"] = flag
    warnings += _divergence(t_m, kind_m, nis)
    meta = {"filter": filt, "states": opts.states, "substeps": opts.substeps, "declination_deg": decl / DEG,
            "initial": {"lat_deg": lat0 / DEG, "lon_deg": lon0 / DEG, "h_m": h0, "heading_deg": psi0 / DEG,
                        "pitch_deg": pitch0 / DEG, "roll_deg": roll0 / DEG}, "counts": counts,
            "imu_rate_hz": 1.0 / med, "blocks": list(lay.blocks)}
    nav_cov = None
    if opts.keep_cov:
        nine = np.r_[lay.e("POS"), lay.e("VEL"), lay.e("ATT")]
        nav_cov = covs[:, nine][:, :, nine]
    return NavResult(nav, counts, warnings, nav_cov, meta)


def _divergence(t_m, kind_m, nis, window_s: float = 60.0) -> list[str]:
    """Spans where the mean NIS per degree of freedom stays above its 99.9% band."""
    out = []
    dof = np.array([BY_CODE[k].dof for k in range(len(BY_CODE))])[kind_m]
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


def _nav_table(t_ns, states, pdiag, lay: StateLayout) -> pd.DataFrame:
    q = states[:, lay.n("ATT")]
    pos = states[:, lay.n("POS")]
    vel = states[:, lay.n("VEL")]
    h, p, r = frames.quat_to_euler(q)
    d = {"t": t_ns, "lat": np.degrees(pos[:, 0]), "lon": np.degrees(pos[:, 1]), "alt": pos[:, 2],
         "v_e": vel[:, 0], "v_n": vel[:, 1], "v_u": vel[:, 2],
         "heading": np.degrees(h), "pitch": np.degrees(p), "roll": np.degrees(r)}
    sd = np.sqrt(np.maximum(pdiag, 0))
    sp, sv = sd[:, lay.e("POS")], sd[:, lay.e("VEL")]
    d.update({"lat_std": sp[:, 1], "lon_std": sp[:, 0], "alt_std": sp[:, 2],
              "v_e_std": sv[:, 0], "v_n_std": sv[:, 1], "v_u_std": sv[:, 2]})
    # Euler-angle std through the exact Jacobian (diagonal of phi covariance: an approximation)
    C = frames.quat_to_dcm(q)
    J = euler_jacobians(np.ascontiguousarray(C))
    var_phi = pdiag[:, lay.e("ATT")]
    var_e = np.einsum("nij,nj->ni", J**2, var_phi)
    d.update({"heading_std": np.degrees(np.sqrt(var_e[:, 0])), "pitch_std": np.degrees(np.sqrt(var_e[:, 1])),
              "roll_std": np.degrees(np.sqrt(var_e[:, 2]))})
    ba, bg = states[:, lay.n("BA")], states[:, lay.n("BG")]
    sba, sbg = sd[:, lay.e("BA")], sd[:, lay.e("BG")]
    if lay.has("BA_RW"):
        ba = ba + states[:, lay.n("BA_RW")]
        bg = bg + states[:, lay.n("BG_RW")]
        sba = np.hypot(sba, sd[:, lay.e("BA_RW")])
        sbg = np.hypot(sbg, sd[:, lay.e("BG_RW")])
    for i, a in enumerate("xyz"):
        d[f"ba_{a}"] = ba[:, i]
        d[f"bg_{a}"] = bg[:, i]
        d[f"ba_{a}_std"] = sba[:, i]
        d[f"bg_{a}_std"] = sbg[:, i]
    return pd.DataFrame(d)
