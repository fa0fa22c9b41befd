"""The simulator against independent computations and its stated statistics."""

from __future__ import annotations

import json
import tomllib
from pathlib import Path

import numpy as np
import pytest
from scipy.stats import chi2

from gins import earth, frames
from gins.io import read_log, write_log
from gins.sim import simulate
from gins.sim.defaults import SIM_TRUTH
from gins.sim.sensors import allan_variance_model

ROOT = Path(__file__).resolve().parents[2]


def _vee(W):
    return np.stack([W[..., 2, 1], W[..., 0, 2], W[..., 1, 0]], -1)


@pytest.mark.parametrize(("scenario", "rate"), [("trolley-rect", 100), ("glider-sawtooth", 100),
                                               ("mag-tumble", 1000)])
def test_inverse_strapdown_against_finite_differences(scenario, rate):
    """imu_clean equals the rates and specific force differentiated numerically from truth."""
    lg = simulate(scenario, duration=600 if rate == 100 else 60, imu_rate=rate, seed=0)
    tr = lg["truth"]
    t = (tr["t"].to_numpy() - tr["t"].iloc[0]) / 1e9
    lat, lon, h = np.radians(tr["lat"].to_numpy()), np.radians(tr["lon"].to_numpy()), tr["alt"].to_numpy()
    C = frames.euler_to_dcm(*(np.radians(tr[c].to_numpy()) for c in ("heading", "pitch", "roll")))
    dt = t[1] - t[0]
    k = slice(1, -1)
    Cdot = (C[2:] - C[:-2]) / (2 * dt)
    w_nb = _vee(np.einsum("nji,njk->nik", C[k], Cdot))
    # velocity from the positions (ECEF differences rotated to ENU), independent of the v columns
    x = earth.lla_to_ecef(lat, lon, h)
    v_e = np.stack([earth.ecef_to_enu_matrix(a, b) @ d for a, b, d in
                    zip(lat[k], lon[k], (x[2:] - x[:-2]) / (2 * dt), strict=True)])
    v_cols = tr[["v_e", "v_n", "v_u"]].to_numpy()
    assert np.abs(v_e - v_cols[k]).max() < 1e-6
    dv = (v_cols[2:] - v_cols[:-2]) / (2 * dt)
    w_ie = earth.earth_rate_n(lat[k])
    w_en = earth.transport_rate_n(lat[k], h[k], v_cols[k])
    w_ib = w_nb + np.einsum("nji,nj->ni", C[k], w_ie + w_en)
    g = np.zeros_like(dv)
    g[:, 2] = -earth.gravity(lat[k], h[k])
    f_b = np.einsum("nji,nj->ni", C[k], dv + np.cross(2 * w_ie + w_en, v_cols[k]) - g)
    clean = lg["imu_clean"]
    gyro = clean[["gyro_x", "gyro_y", "gyro_z"]].to_numpy()[k]
    acc = clean[["accel_x", "accel_y", "accel_z"]].to_numpy()[k]
    assert np.abs(gyro - w_ib).max() < 1e-5   # rad/s; central differences at 100 Hz
    assert np.abs(acc - f_b).max() < 1e-5     # m/s^2


def _oavar(y, m):
    """Overlapping Allan variance of rate samples y at cluster size m (direct formula)."""
    x = np.concatenate([[0.0], np.cumsum(y)])
    d = x[2 * m:] - 2 * x[m:-m] + x[: -2 * m]
    return np.mean(d**2) / (2 * m**2)


def test_static_allan_matches_model():
    """At tau = 1, 10, 100 s the simulated AVAR lies in the model's chi-square band."""
    rate = 100.0
    fails, checks = 0, 0
    for seed in (11, 12):
        lg = simulate("static-bench", duration=7200, imu_rate=rate, seed=seed, clean=False, truth_rate=1)
        imu = lg["imu"]
        n = len(imu)
        for sensor, key in (("gyro", "gyro"), ("accel", "accel")):
            p = SIM_TRUTH["imu"][sensor]
            for i, ax in enumerate("xyz"):
                y = imu[f"{key}_{ax}"].to_numpy()
                y = y - y.mean()
                for tau in (1.0, 10.0, 100.0):
                    m = int(tau * rate)
                    model = allan_variance_model(tau, p["T"][i], p["K1"][i], p["K2"][i], p["K3"][i])
                    model += (p.get("lsb", 0.0) ** 2 / 12) / (tau * rate)   # quantization is white
                    edf = n / m - 1   # non-overlapping count: a conservative (wide) band
                    lo, hi = chi2.ppf([0.005, 0.995], edf) / edf
                    est = _oavar(y, m)
                    checks += 1
                    fails += not (lo <= est / model <= hi)
    assert fails <= 2, f"{fails} of {checks} outside their 99% bands"


def test_mag_on_ellipsoid_and_ahrs_gps_rms():
    lg = simulate("trolley-line", duration=14400, seed=3)
    meta = json.loads(lg.meta["sim.mag"])
    W = np.array(SIM_TRUTH["mag"]["soft_iron"])
    b = np.array(SIM_TRUTH["mag"]["hard_iron_T"])
    m = lg["mag"][["mag_x", "mag_y", "mag_z"]].to_numpy()
    norm = np.linalg.norm((m - b) @ W.T, axis=1)
    res = norm - meta["field_norm_T"]
    assert abs(res.mean()) < 1e-8 and res.std() < 1.5 * SIM_TRUTH["mag"]["noise_T"]
    raw = np.linalg.norm(m, axis=1) - meta["field_norm_T"]
    assert np.abs(raw).mean() > 20 * res.std()   # the distortion is really there
    # AHRS error RMS against truth at the true sample times (stamps minus the delay)
    delay = json.loads(lg.meta["sim.clock_delay_s"])
    tr = lg["truth"]
    ah = lg["ahrs"]
    t_true = ah["t"].to_numpy() - int(round(delay["ahrs"] * 1e9))
    idx = np.searchsorted(tr["t"].to_numpy(), t_true)
    assert np.array_equal(tr["t"].to_numpy()[idx], t_true)
    eh = frames.wrap_180(ah["heading"].to_numpy() - tr["heading"].to_numpy()[idx])
    ep = ah["pitch"].to_numpy() - tr["pitch"].to_numpy()[idx]
    rms_h, rms_p = np.sqrt(np.mean(eh**2)), np.sqrt(np.mean(ep**2))
    assert abs(rms_h / 0.7 - 1) < 0.15 and abs(rms_p / 0.4 - 1) < 0.15
    gps = lg["gps"]
    t_true = gps["t"].to_numpy() - int(round(delay["gps"] * 1e9))
    idx = np.searchsorted(tr["t"].to_numpy(), t_true)
    lat0 = np.radians(tr["lat"].iloc[0])
    en = earth.lla_to_enu(np.radians(gps["lat"].to_numpy()), np.radians(gps["lon"].to_numpy()),
                          gps["alt"].to_numpy(), lat0, np.radians(tr["lon"].iloc[0]), tr["alt"].iloc[0])
    en_t = earth.lla_to_enu(np.radians(tr["lat"].to_numpy()[idx]), np.radians(tr["lon"].to_numpy()[idx]),
                            tr["alt"].to_numpy()[idx], lat0, np.radians(tr["lon"].iloc[0]), tr["alt"].iloc[0])
    e = en - en_t
    h_rms = np.sqrt(np.mean(e[:, 0] ** 2 + e[:, 1] ** 2))
    assert abs(h_rms / 0.25 - 1) < 0.3


def test_glider_mission_shape():
    lg = simulate("glider-sawtooth", duration=3600, seed=1)
    tr = lg["truth"]
    depth = -tr["alt"].to_numpy()
    assert 195 < depth.max() < 205 and depth.min() > -0.01
    assert abs(np.abs(tr["pitch"]).max() - 26) < 0.1
    gps = lg["gps"]
    t_g = gps["t"].to_numpy() - int(0.2e9)
    d_at_fix = np.interp(t_g, tr["t"].to_numpy(), depth)
    assert len(gps) > 100 and d_at_fix.max() < 0.3   # GPS only at the surface
    dep = lg["depth"]
    assert np.abs(np.interp(dep["t"], tr["t"], depth) - dep["depth"]).std() < 0.05
    sp = lg["speed"]["speed"].to_numpy()
    assert abs(np.median(sp[sp > 0.2]) - 0.3) < 0.01
    # over the ground the current adds to the through-water velocity
    v = tr[["v_e", "v_n"]].to_numpy()
    assert abs(v[depth < 0.01].mean(axis=0) - [0.05, 0.03]).max() < 0.01


def test_reproducible_bytes(tmp_path, run):
    a, b, c = tmp_path / "a.mcap", tmp_path / "b.mcap", tmp_path / "c.mcap"
    for p, seed in ((a, 7), (b, 7), (c, 8)):
        code, out, err = run("simulate", "trolley-rect", "-o", p, "--seed", seed, "--duration", 120)
        assert code == 0, err
    assert a.read_bytes() == b.read_bytes()
    assert a.read_bytes() != c.read_bytes()
    lg = read_log(a)
    assert {"imu", "imu_clean", "truth", "mag", "mag_clean", "ahrs", "gps", "speed"} <= set(lg.streams)
    assert json.loads(lg.meta["sim.true_offsets_s"]) == {"ahrs": -0.35, "mag": 0.12, "gps": -0.2}


def test_cli_errors(tmp_path, run):
    code, _, err = run("simulate", "trolley-line", "-o", tmp_path / "x.mcap", "--profile", tmp_path / "none.toml")
    assert code == 2 and "none.toml" in err
    bad = tmp_path / "bad.toml"
    bad.write_text("[imu\n")
    code, _, err = run("simulate", "trolley-line", "-o", tmp_path / "x.mcap", "--profile", bad)
    assert code == 2 and "bad.toml" in err and "TOML" in err
    code, _, err = run("simulate", "trolley-line", "-o", tmp_path / "x.mcap", "--duration", -5)
    assert code == 2 and "duration" in err
    code, _, err = run("simulate", "static-bench", "-o", tmp_path / "x.mcap", "--duration", 10,
                       "--truth-rate", 3)
    assert code == 2 and "divide" in err
    code, _, err = run("simulate", "nowhere", "-o", tmp_path / "x.mcap")
    assert code == 2


def test_dropouts_and_custom_profile(tmp_path):
    prof = json.loads(json.dumps(SIM_TRUTH))
    prof["imu"]["gyro"]["K3"] = [0.0, 0.0, 0.0]
    prof["imu"]["gyro"]["K1"] = [0.0, 0.0, 0.0]
    prof["imu"]["gyro"]["K2"] = [0.0, 0.0, 0.0]
    prof["imu"]["gyro"]["bias_init"] = [0.0, 0.0, 0.0]
    prof["imu"]["gyro"]["lsb"] = 0.0
    lg = simulate("trolley-line", duration=200, seed=0, profile=prof, dropout=0.3)
    assert np.allclose(lg["imu"]["gyro_z"], lg["imu_clean"]["gyro_z"], atol=0, rtol=0)
    assert 0.55 < len(lg["mag"]) / len(lg["mag_clean"]) < 0.85


def test_calibration_truth_file_matches_builtin():
    with open(ROOT / "calibration" / "sim-truth.toml", "rb") as f:
        assert tomllib.load(f) == SIM_TRUTH


def test_sample_logs_small_and_documented():
    logs = sorted((ROOT / "sample_logs").glob("*.mcap"))
    names = {p.stem for p in logs}
    assert {"static-bench", "mag-tumble", "trolley-line", "trolley-rect", "glider-sawtooth"} <= names
    assert sum(p.stat().st_size for p in logs) < 20e6
    readme = (ROOT / "sample_logs" / "README.md").read_text()
    for n in names:
        assert f"{n}.mcap" in readme
    lg = read_log(ROOT / "sample_logs" / "static-bench.mcap")
    assert abs(len(lg["imu"]) - 360001) <= 1  # 2 h at 50 Hz


def test_parquet_output(tmp_path, run):
    code, _, err = run("simulate", "trolley-line", "-o", tmp_path / "pq", "--duration", 60)
    assert code == 0, err
    assert (tmp_path / "pq" / "imu.parquet").is_file()
    write_log(read_log(tmp_path / "pq"), tmp_path / "x.mcap")


# --- glider-noimu: a glider without an IMU or a speed log (issue 12)

def _noimu(**kw):
    return simulate("glider-noimu", seed=kw.pop("seed", 1), **{"current": (0.1, 0.05), "aoa_deg": 2.5, **kw})


def test_glider_noimu_streams_and_rates():
    lg = _noimu()
    assert set(lg.streams) == {"ahrs", "depth", "gps", "truth"}          # no imu, no speed, no mag
    for name in ("ahrs", "depth"):
        dt = np.diff(lg[name]["t"].to_numpy()) / 1e9
        assert np.allclose(dt, 4.0)
    assert json.loads(lg.meta["sim.clock_delay_s"]) == {}                 # one clock
    tr = lg["truth"]
    assert {"current_e", "current_n", "speed", "glide_angle"} <= set(tr.columns)
    assert np.allclose(tr["current_e"], 0.1) and np.allclose(tr["current_n"], 0.05)
    g = json.loads(lg.meta["sim.glider"])
    assert g["aoa_deg"] == pytest.approx(2.5) and g["imu"] is False and g["speed_log"] is False
    # three dives, a few fixes at each surfacing, none underwater
    depth = -tr["alt"].to_numpy()
    t_tr = tr["t"].to_numpy()
    gps = lg["gps"]
    assert np.interp(gps["t"], t_tr, depth).max() < 0.3
    tg = gps["t"].to_numpy() / 1e9
    groups = np.split(tg, np.flatnonzero(np.diff(tg) > 600) + 1)
    assert len(groups) == 4 and all(3 <= len(g) <= 15 for g in groups)
    dives = np.flatnonzero(np.diff((depth > 1).astype(int)) == 1)
    assert len(dives) == 3 and 215 < depth.max() < 221   # 200 m planned at 26 deg of pitch; the path is 28.5
    # the attitude errors: heading 0.7 deg, pitch 0.2 deg RMS (stamps on the truth's clock)
    ah = lg["ahrs"]
    idx = np.searchsorted(t_tr, ah["t"].to_numpy())
    assert np.array_equal(t_tr[idx], ah["t"].to_numpy())
    eh = frames.wrap_180(ah["heading"].to_numpy() - tr["heading"].to_numpy()[idx])
    ep = ah["pitch"].to_numpy() - tr["pitch"].to_numpy()[idx]
    assert 0.5 < np.sqrt(np.mean(eh**2)) < 0.9 and 0.14 < np.sqrt(np.mean(ep**2)) < 0.26


def test_glider_noimu_truth_is_self_consistent():
    """The truth's positions integrate from its speed, glide angle, heading and current (an
    independent trapezoid at 1 Hz and the geodesy of earth.lla_to_enu), and its path is the pitch
    turned by the angle of attack wherever |pitch| >= 10 deg."""
    lg = _noimu()
    tr = lg["truth"]
    t = (tr["t"].to_numpy() - tr["t"].iloc[0]) / 1e9
    lat, lon, h = (np.radians(tr["lat"].to_numpy()), np.radians(tr["lon"].to_numpy()), tr["alt"].to_numpy())
    en = earth.lla_to_enu(lat, lon, h, lat[0], lon[0], h[0])
    sp, g = tr["speed"].to_numpy(), np.radians(tr["glide_angle"].to_numpy())
    hd = np.radians(tr["heading"].to_numpy())
    ve = sp * np.cos(g) * np.sin(hd) + tr["current_e"].to_numpy()
    vn = sp * np.cos(g) * np.cos(hd) + tr["current_n"].to_numpy()

    def cum(v):
        return np.concatenate([[0.0], np.cumsum((v[1:] + v[:-1]) / 2 * np.diff(t))])

    # measured: 0.11 m east, 0.12 m north over 3 h, 2.8 km through the water and 1.2 km of current; 1.2 mm
    # vertical
    assert np.abs(cum(ve) - en[:, 0]).max() < 0.25 and np.abs(cum(vn) - en[:, 1]).max() < 0.25
    assert np.abs(cum(sp * np.sin(g)) - (h - h[0])).max() < 0.003
    assert cum(sp)[-1] > 2500 and np.hypot(*en[-1, :2]) > 1000
    p = tr["pitch"].to_numpy()
    m = np.abs(p) >= 10
    assert np.abs(np.abs(g[m]) - np.radians(np.abs(p[m]) + 2.5)).max() < np.radians(4e-4)
    assert np.all(np.sign(g[m]) == np.sign(p[m]))


def test_glider_noimu_speed_is_the_flight_models():
    """Fed the truth's depth and pitch, the flight model (fixed 2.5 deg) gives the truth's speed where
    the pitch is steady over its depth-rate window (2e-6 measured) and is within 0.09 of its sigma
    wherever it gives one (a pitch change in the window: up to 1.3% off); fed the noisy streams,
    the median error is 0.05% and 95% are within 2 sigma (the sim has no vertical water motion)."""
    from gins.nav.flight_model import FlightParams, flight_speed, window_spread

    lg = _noimu()
    tr = lg["truth"]
    t = (tr["t"].to_numpy() - tr["t"].iloc[0]) / 1e9
    sel = slice(None, None, 4)
    pitch = tr["pitch"].to_numpy()[sel]
    fs = flight_speed(t[sel], -tr["alt"].to_numpy()[sel], pitch, FlightParams(aoa_deg=2.5))
    k = np.isfinite(fs.speed)
    truth = tr["speed"].to_numpy()[sel]
    steady = k & (window_spread(t[sel], pitch, 60.0) <= 0.01)
    assert k.mean() > 0.7 and steady.sum() > 0.95 * k.sum()
    assert np.abs(fs.speed[steady] / truth[steady] - 1).max() < 1e-5
    assert np.max(np.abs(fs.speed[k] - truth[k]) / fs.speed_std[k]) < 0.2
    dp, ah = lg["depth"], lg["ahrs"]
    td = (dp["t"].to_numpy() - tr["t"].iloc[0]) / 1e9
    assert np.array_equal(dp["t"].to_numpy(), ah["t"].to_numpy())
    fs = flight_speed(td, dp["depth"].to_numpy(), ah["pitch"].to_numpy(), FlightParams(aoa_deg=2.5, depth_std_m=0.02))
    k = np.isfinite(fs.speed)
    err = fs.speed[k] - np.interp(td[k], t, tr["speed"].to_numpy())
    assert k.mean() > 0.7 and abs(np.median(err)) < 0.003 * 0.3
    assert np.mean(np.abs(err) < 2 * fs.speed_std[k]) > 0.95


def test_glider_noimu_cli(tmp_path, run):
    out = tmp_path / "g.mcap"
    code, stdout, err = run("simulate", "glider-noimu", "-o", out, "--duration", 4000, "--aoa", 3.5,
                            "--current=-0.05,0.02", "--seed", 3)
    assert code == 0, err
    assert "glider-noimu" in stdout
    lg = read_log(out)
    assert set(lg.streams) == {"ahrs", "depth", "gps", "truth"}
    g = json.loads(lg.meta["sim.glider"])
    assert g["aoa_deg"] == pytest.approx(3.5) and g["current_en"] == [-0.05, 0.02]
    assert np.allclose(lg["truth"]["current_e"], -0.05) and "speed" in lg["truth"].columns
    code, _, err = run("simulate", "glider-noimu", "-o", tmp_path / "x.mcap", "--duration", 600, "--truth-rate", 4)
    assert code == 0, err
    assert abs(np.median(np.diff(read_log(tmp_path / "x.mcap")["truth"]["t"].to_numpy())) - 0.25e9) < 1
    for bad, word in ((["--imu-rate", 10], "no IMU"), (["--speed-scale", 1.1], "no speed log"),
                      (["--aoa", 20], "angle of attack")):
        code, _, err = run("simulate", "glider-noimu", "-o", tmp_path / "y.mcap", "--duration", 600, *bad)
        assert code == 2 and word in err and not (tmp_path / "y.mcap").exists()
    code, _, err = run("simulate", "trolley-line", "-o", tmp_path / "z.mcap", "--aoa", 2)
    assert code == 2 and "glider" in err


def test_channel_steps_only_where_under_way():
    """A channel evaluates each smooth step only over the sorted times it is under way (a day-long
    glider mission has hundreds of steps over millions of samples): the same values and
    derivatives, bit for bit, as every step over every time (the order the unsorted times take).
    Steps start before the first time and end after the last, and a time falls exactly on a step's
    start and on its end."""
    from gins.sim.trajectory import Channel

    rng = np.random.default_rng(7)
    ch = Channel(0.3, rate=1e-4).sine(0.01, 1 / 97)
    for t0 in np.sort(rng.uniform(-200, 5200, 60)):
        ch.step(t0, float(rng.uniform(0.5, 90)), float(rng.normal()))
    t0, dur, _ = ch.steps[30]
    t = np.sort(np.concatenate([[0.0, 0.0, t0, t0 + dur], rng.uniform(-10, 5100, 20_000), [5100.0]]))
    assert np.all(np.diff(t) >= 0)   # sorted: the path under test (unsorted times take every step)
    order = rng.permutation(len(t))
    assert not np.all(np.diff(t[order]) >= 0)
    v, d = ch(t)
    v_all, d_all = ch(t[order])   # not sorted: every step over every time
    np.testing.assert_array_equal(v[order], v_all)
    np.testing.assert_array_equal(d[order], d_all)
