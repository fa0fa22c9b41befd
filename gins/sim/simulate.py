"""``simulate``: a scenario, a sensor profile and a seed -> a log with ground truth."""

from __future__ import annotations

import datetime as dt
import json
import logging

import numpy as np
import pandas as pd

from gins import __version__, earth, frames, geomag
from gins.errors import InputError
from gins.io.streams import Log
from gins.profile import axis_values, digest
from gins.sim import scenarios
from gins.sim.defaults import SIM_TRUTH
from gins.sim.sensors import gauss_markov, imu_axis_errors, quantize
from gins.units import DEG, NS, depth_to_pressure, seconds_to_ns

log = logging.getLogger(__name__)

# stamp = true time + delay [s]; the offset `gins align` estimates is -delay
DEFAULT_CLOCK_DELAYS = {"ahrs": 0.35, "mag": -0.12, "gps": 0.2}
AHRS_CORRELATION_S = 10.0
GPS_CORRELATION_S = 60.0
_COMPONENTS = ["gyro", "accel", "mag", "ahrs", "gps", "speed", "depth", "dropout"]


def _epochs(duration: float, rate: float) -> np.ndarray:
    n = int(np.floor(duration * rate + 1e-9)) + 1
    return np.arange(n) / rate


def simulate(scenario: str, duration: float | None = None, seed: int = 0, imu_rate: float | None = None,
             profile: dict | None = None, start_lat: float | None = None, start_lon: float | None = None,
             date: str = "2026-06-01", clock_delays: dict[str, float] | None = None,
             dropout: float = 0.0, truth_rate: float | None = None, clean: bool = True,
             aiding_rate: float | None = None, current: tuple[float, float] | None = None,
             aoa_deg: float | None = None, speed_scale: float = 1.0,
             ahrs_rms_deg: tuple[float, float] | None = None,
             clock_drift_ppm: dict[str, float] | None = None, dive_depth: float | None = None) -> Log:
    """Simulate a scenario; returns the log (write it with ``gins.io.write_log``).

    Parameters
    ----------
    scenario : one of ``gins.sim.scenarios.SCENARIOS``
    duration : s (scenario default if None)
    seed : random seed; the same arguments give the same log, bit for bit
    imu_rate : Hz (scenario default if None: 1 Hz for the trolley, as in the paper); glider-noimu
        has no IMU and refuses it (its truth is at ``truth_rate``, default 1 Hz)
    profile : sensor constants (docs/profiles.md); the built-in ``SIM_TRUTH`` if None
    start_lat, start_lon : deg; date : YYYY-MM-DD (geomagnetic field, log epoch)
    clock_delays : {stream: s} added to the stamps of ahrs, mag, gps, speed, depth (default
        ``DEFAULT_CLOCK_DELAYS``; none for glider-noimu, one computer's clock); the offset that
        aligns a stream is minus its delay
    dropout : probability that any aiding sample is lost
    truth_rate : Hz of the truth stream (default: the IMU rate; must divide it)
    clean : also write the error-free ``imu_clean`` and ``mag_clean`` streams
    aiding_rate : Hz of the mag and ahrs streams (scenario default if None)
    current : (east, north) m/s of a glider's ocean current (default (0.05, 0.03))
    aoa_deg : a glider's angle of attack [deg]: its glide path is steeper than its pitch by this
        (default 0 for glider-sawtooth, 3 for glider-noimu)
    speed_scale : the speed log reads this times the true speed through the water
    ahrs_rms_deg : (heading, pitch/roll) RMS of the AHRS errors [deg] (scenario default if None)
    clock_drift_ppm : {stream: ppm}: the stream's clock runs fast by this rate, its stamps
        ``t + delay + ppm 1e-6 t`` (t from the log start); `gins align --drift` should find
        drift = -ppm with the offset -delay at the start (recorded as ``sim.clock_drift_ppm``)
    dive_depth : a glider's planned dive depth [m] (default 200; e.g. 20 for dives of ~7 min)
    """
    prof = SIM_TRUTH if profile is None else profile
    if duration is not None and duration <= 0:
        raise InputError("duration must be positive")
    if imu_rate is not None and imu_rate <= 0:
        raise InputError("IMU rate must be positive")
    if not 0 <= dropout < 1:
        raise InputError("dropout must be in [0, 1)")
    glider = scenario in scenarios.GLIDERS
    if not glider and (current is not None or aoa_deg is not None or speed_scale != 1.0 or dive_depth is not None):
        raise InputError("--current, --aoa, --speed-scale and --dive-depth apply to the glider scenarios only")
    if dive_depth is not None and not 10.0 <= dive_depth <= 1000.0:
        raise InputError("dive depth must be in [10, 1000] m")
    if not (0.5 <= speed_scale <= 2.0) or not (aoa_deg is None or 0.0 <= aoa_deg <= 15.0):
        raise InputError("speed scale must be in [0.5, 2] and the angle of attack in [0, 15] deg")
    if scenario == "glider-noimu" and speed_scale != 1.0:
        raise InputError("glider-noimu has no speed log: --speed-scale does not apply")
    if scenario == "glider-noimu" and imu_rate is not None:
        raise InputError("glider-noimu has no IMU: --imu-rate does not apply (--truth-rate sets the truth's rate)")
    if scenario == "glider-noimu" and truth_rate is not None:
        if truth_rate <= 0:
            raise InputError("truth rate must be positive")
        imu_rate, truth_rate = truth_rate, None   # the truth's epochs are the (absent) IMU's
    sc = scenarios.build(scenario, duration, imu_rate, start_lat, start_lon, current=current, aoa_deg=aoa_deg,
                         dive_depth=dive_depth)
    if ahrs_rms_deg is not None:
        if len(ahrs_rms_deg) != 2 or min(ahrs_rms_deg) < 0:
            raise InputError("AHRS RMS must be two non-negative angles (heading, pitch/roll) [deg]")
        sc.ahrs_rms_deg = (float(ahrs_rms_deg[0]), float(ahrs_rms_deg[1]))
    drift_ppm = dict(clock_drift_ppm or {})

    def stamp_of(name: str, tt: np.ndarray) -> np.ndarray:
        """The stream's stamps [ns] of true times tt [s from the start]: delay and drift."""
        x = tt + delays.get(name, 0.0)
        if name in drift_ppm:
            x = x + drift_ppm[name] * 1e-6 * tt
        return t0_ns + seconds_to_ns(x)
    if aiding_rate is not None:
        if aiding_rate <= 0:
            raise InputError("aiding rate must be positive")
        sc.rates.update({k: aiding_rate for k in ("mag", "ahrs") if k in sc.rates})
    traj = sc.trajectory
    T = traj.duration
    if clock_delays is None:
        clock_delays = DEFAULT_CLOCK_DELAYS if sc.clock_delays is None else sc.clock_delays
    delays = dict(clock_delays)
    day = geomag.parse_date(date)
    t0_ns = int(dt.datetime(day.year, day.month, day.day, 12, tzinfo=dt.UTC).timestamp()) * NS
    rngs = dict(zip(_COMPONENTS, (np.random.default_rng(s) for s in
                                  np.random.SeedSequence(seed).spawn(len(_COMPONENTS))), strict=True))
    lg = Log()

    # --- IMU and truth at the IMU epochs
    t = _epochs(T, sc.imu_rate)
    st = traj.state(t)
    dt_imu = 1.0 / sc.imu_rate
    imu_cols, bias_cols = {}, {}
    for sensor, key, prefix in (("gyro", "gyro", "bg"), ("accel", "accel", "ba")) if sc.has_imu else ():
        try:
            p = prof["imu"][sensor]
        except KeyError:
            raise InputError(f"profile lacks [imu.{sensor}]") from None
        Ts, K1, K2, K3 = (axis_values(p, k, where=f"imu.{sensor}") for k in ("T", "K1", "K2", "K3"))
        b0 = axis_values(p, "bias_init", [0.0] * 3)
        lsb = float(p.get("lsb", 0.0))
        for i, ax in enumerate("xyz"):
            bias, eta = imu_axis_errors(len(t), dt_imu, Ts[i], K1[i], K2[i], K3[i], b0[i], rngs[sensor])
            imu_cols[f"{key}_{ax}"] = quantize(st[key][:, i] + bias + eta, lsb)
            bias_cols[f"{prefix}_{ax}"] = bias
    t_ns = t0_ns + seconds_to_ns(t)
    if sc.has_imu:
        lg.add("imu", pd.DataFrame({"t": t_ns, **imu_cols}), frame_id="base_link")
    if clean and sc.has_imu:
        lg.add("imu_clean", pd.DataFrame({"t": t_ns, **{f"{k}_{ax}": st[k][:, i] for k in ("gyro", "accel")
                                                         for i, ax in enumerate("xyz")}}))
    step = 1
    if truth_rate is not None:
        step = int(round(sc.imu_rate / truth_rate))
        if step < 1 or abs(sc.imu_rate / step - truth_rate) > 1e-9:
            raise InputError(f"truth rate {truth_rate} Hz must divide the IMU rate {sc.imu_rate} Hz")
    sel = slice(None, None, step)
    truth = {"t": t_ns[sel], "lat": np.degrees(st["lat"][sel]), "lon": np.degrees(st["lon"][sel]),
             "alt": st["alt"][sel], "v_e": st["v"][sel, 0], "v_n": st["v"][sel, 1], "v_u": st["v"][sel, 2],
             "heading": np.degrees(st["heading"][sel]), "pitch": np.degrees(st["pitch"][sel]),
             "roll": np.degrees(st["roll"][sel])}
    truth.update({k: v[sel] for k, v in bias_cols.items()})
    if glider:
        truth["current_e"] = np.full(len(truth["t"]), traj.current_n[0])
        truth["current_n"] = np.full(len(truth["t"]), traj.current_n[1])
        truth["speed"] = st["speed"][sel]                                   # through the water, along the path
        truth["glide_angle"] = np.degrees(traj.glide_angle(t[sel])[0])      # deg, negative descending
    lg.add("truth", pd.DataFrame(truth), frame_id="map")

    # --- magnetometer: the IGRF field, turned into the sensor frame, then distorted
    lat0, lon0 = np.degrees(traj.lat0), np.degrees(traj.lon0)
    b_enu = geomag.field_enu(lat0, lon0, traj.h0, day)
    mag_meta = {}
    if "mag" in sc.rates:
        tm = _epochs(T, sc.rates["mag"])
        (psi, th, ph), _ = traj.attitude(tm)
        C = frames.euler_to_dcm(psi, th, ph)
        m_body = np.einsum("nji,j->ni", C, b_enu)
        mp = prof.get("mag", {})
        R_sb = frames.mount_matrix(mp.get("mount", "flu"))
        m_sensor = m_body @ R_sb  # m_s = R_sb^T m_b
        W = np.asarray(mp.get("soft_iron", np.eye(3)), dtype=float)
        A = np.linalg.inv(W)
        b = np.asarray(mp.get("hard_iron_T", [0.0, 0.0, 0.0]), dtype=float)
        noise = float(mp.get("noise_T", 0.0))
        meas = m_sensor @ A.T + b + noise * rngs["mag"].standard_normal(m_sensor.shape)
        meas = quantize(meas, float(mp.get("lsb_T", 0.0)))
        keep = _kept(len(tm), dropout, rngs["dropout"])
        stamp = stamp_of("mag", tm)
        lg.add("mag", pd.DataFrame({"t": stamp[keep], "mag_x": meas[keep, 0], "mag_y": meas[keep, 1],
                                    "mag_z": meas[keep, 2]}), frame_id="mag_link")
        if clean:
            lg.add("mag_clean", pd.DataFrame({"t": t0_ns + seconds_to_ns(tm), "mag_x": m_body[:, 0],
                                              "mag_y": m_body[:, 1], "mag_z": m_body[:, 2]}))
        mag_meta = {"field_enu_T": b_enu.tolist(), "field_norm_T": float(np.linalg.norm(b_enu)),
                    "declination_deg": geomag.declination_deg(b_enu),
                    "inclination_deg": geomag.inclination_deg(b_enu)}

    # --- AHRS reference: the true attitude plus correlated errors of the stated RMS
    if "ahrs" in sc.rates:
        ta = _epochs(T, sc.rates["ahrs"])
        (psi, th, ph), _ = traj.attitude(ta)
        dta = 1.0 / sc.rates["ahrs"]
        sh, stl = (x * DEG for x in sc.ahrs_rms_deg)
        r = rngs["ahrs"]
        e_h = gauss_markov(len(ta), dta, AHRS_CORRELATION_S, sh, r)
        e_p = gauss_markov(len(ta), dta, AHRS_CORRELATION_S, stl, r)
        e_r = gauss_markov(len(ta), dta, AHRS_CORRELATION_S, stl, r)
        h, p_, r_ = frames.wrap_2pi(psi + e_h), th + e_p, ph + e_r
        q = frames.euler_to_quat(h, p_, r_)
        h2, p2, r2 = frames.quat_to_euler(q)
        keep = _kept(len(ta), dropout, rngs["dropout"])
        stamp = stamp_of("ahrs", ta)
        lg.add("ahrs", pd.DataFrame({"t": stamp[keep], "heading": np.degrees(h2[keep]),
                                     "pitch": np.degrees(p2[keep]), "roll": np.degrees(r2[keep]),
                                     "qw": q[keep, 0], "qx": q[keep, 1], "qy": q[keep, 2],
                                     "qz": q[keep, 3]}), frame_id="base_link", heading_reference="true")

    # --- GPS: correlated position errors of the stated RMS; at the surface only for a glider
    if "gps" in sc.rates:
        tg = _epochs(T, sc.rates["gps"])
        pos = traj.position(tg)
        dtg = 1.0 / sc.rates["gps"]
        r = rngs["gps"]
        sig_h = sc.gps_h_rms / np.sqrt(2)
        e = np.stack([gauss_markov(len(tg), dtg, GPS_CORRELATION_S, s, r)
                      for s in (sig_h, sig_h, sc.gps_v_rms)], -1)
        rn, re = earth.radii(pos[:, 0])
        lat = pos[:, 0] + e[:, 1] / (rn + pos[:, 2])
        lon = pos[:, 1] + e[:, 0] / ((re + pos[:, 2]) * np.cos(pos[:, 0]))
        alt = pos[:, 2] + e[:, 2]
        keep = _kept(len(tg), dropout, rngs["dropout"])
        if sc.gps_when == "surface":
            keep &= pos[:, 2] > -0.3
        stamp = stamp_of("gps", tg)
        fix = 2 if sc.gps_h_rms < 1.0 else 0
        lg.add("gps", pd.DataFrame({"t": stamp[keep], "lat": np.degrees(lat[keep]),
                                    "lon": np.degrees(lon[keep]), "alt": alt[keep],
                                    "fix": np.full(int(keep.sum()), fix, np.int8),
                                    # per axis, as NavSatFix's position_covariance is
                                    "h_std": np.full(int(keep.sum()), sig_h),
                                    "v_std": np.full(int(keep.sum()), sc.gps_v_rms)}), frame_id="gps")

    aid = prof.get("aiding", {})
    if "speed" in sc.rates:
        ts = _epochs(T, sc.rates["speed"])
        u, _ = traj.speed(ts)
        meas = speed_scale * u + float(aid.get("speed_std", 0.01)) * rngs["speed"].standard_normal(len(ts))
        keep = _kept(len(ts), dropout, rngs["dropout"])
        lg.add("speed", pd.DataFrame({"t": stamp_of("speed", ts[keep]),
                                      "speed": meas[keep]}),
               frame_id="base_link")
    if sc.has_depth:
        td = _epochs(T, sc.rates["depth"])
        depth = -traj.position(td)[:, 2]
        meas = depth + float(aid.get("depth_std", 0.02)) * rngs["depth"].standard_normal(len(td))
        p = depth_to_pressure(meas)
        keep = _kept(len(td), dropout, rngs["dropout"])
        lg.add("depth", pd.DataFrame({"t": stamp_of("depth", td[keep]),
                                      "pressure": p[keep],
                                      "depth": meas[keep]}), frame_id="base_link")

    lg.meta.update({
        "gins.version": __version__,
        "sim.scenario": sc.name, "sim.seed": str(seed), "sim.duration_s": repr(T),
        "sim.imu_rate_hz": repr(sc.imu_rate) if sc.has_imu else "none", "sim.truth_rate_hz": repr(sc.imu_rate / step),
        "sim.date": day.date().isoformat(),
        "sim.start": json.dumps({"lat_deg": lat0, "lon_deg": lon0, "h_m": traj.h0}),
        "sim.clock_delay_s": json.dumps({k: v for k, v in delays.items() if k in lg.streams}),
        "sim.true_offsets_s": json.dumps({k: -v for k, v in delays.items() if k in lg.streams}),
        "sim.rates_hz": json.dumps(sc.rates), "sim.ahrs_rms_deg": json.dumps(list(sc.ahrs_rms_deg)),
        "sim.gps_rms_m": json.dumps({"horizontal": sc.gps_h_rms, "vertical": sc.gps_v_rms}),
        "sim.mag": json.dumps(mag_meta), "sim.dropout": repr(dropout),
        "sim.profile": prof.get("meta", {}).get("name", "custom"), "sim.profile_hash": digest(prof),
        "sim.notes": json.dumps(sc.notes),
    })
    if glider:
        lg.meta["sim.glider"] = json.dumps({"current_en": list(traj.current_n[:2]), "aoa_deg": traj.aoa / DEG,
                                            "speed_scale": speed_scale, "imu": sc.has_imu,
                                            "speed_log": "speed" in lg.streams})
    if drift_ppm:
        lg.meta["sim.clock_drift_ppm"] = json.dumps({k: v for k, v in drift_ppm.items() if k in lg.streams})
    return lg


def _kept(n: int, dropout: float, rng: np.random.Generator) -> np.ndarray:
    if dropout <= 0:
        return np.ones(n, dtype=bool)
    return rng.random(n) >= dropout
