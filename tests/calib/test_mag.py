"""Magnetometer calibration on simulated tumbles, refusals, and the real Seaglider SG167."""

from __future__ import annotations

import json

import numpy as np
import pytest

from gins import frames
from gins.calib import mag
from gins.errors import InputError
from gins.io import write_log
from gins.sim import simulate
from gins.sim.defaults import SIM_TRUTH


def _tumble(scenario: str, noise_frac=0.01, outlier_frac=0.02, seed=0, duration=600):
    prof = json.loads(json.dumps(SIM_TRUTH))
    lg0 = simulate(scenario, duration=10, seed=seed)
    F = json.loads(lg0.meta["sim.mag"])["field_norm_T"]
    prof["mag"]["noise_T"] = noise_frac * F
    prof["mag"]["lsb_T"] = 0.0
    lg = simulate(scenario, duration=duration, seed=seed, profile=prof, clock_delays={})
    rng = np.random.default_rng(seed + 100)
    df = lg["mag"].copy()
    k = rng.choice(len(df), int(outlier_frac * len(df)), replace=False)
    df.loc[k, ["mag_x", "mag_y", "mag_z"]] = rng.uniform(-3, 3, (len(k), 3)) * F
    lg.add("mag", df)
    return lg, F


def _truth_check(lg, cal):
    W = np.array(SIM_TRUTH["mag"]["soft_iron"])
    b = np.array(SIM_TRUTH["mag"]["hard_iron_T"])
    clean = lg["mag_clean"][["mag_x", "mag_y", "mag_z"]].to_numpy()
    meas = clean @ np.linalg.inv(W).T + b  # the distorted field without noise
    tr = lg["truth"]
    t = lg["mag_clean"]["t"].to_numpy()
    idx = np.searchsorted(tr["t"].to_numpy(), t)
    p, r, h = (np.radians(tr[c].to_numpy()[idx]) for c in ("pitch", "roll", "heading"))
    decl = np.radians(json.loads(lg.meta["sim.mag"])["declination_deg"])
    psi = mag.heading(meas, p, r, cal.hard_iron, cal.soft_iron, decl)
    err = frames.wrap_180(np.degrees(psi - h))
    return np.abs(cal.hard_iron - b).max(), np.sqrt(np.mean(err**2))


@pytest.mark.parametrize(("scenario", "use_dip"), [("mag-tumble", False), ("mag-tumble", True), ("mag-glider", True)])
def test_simulated_tumbles_recover_truth(scenario, use_dip):
    from gins.calib import mag_log

    lg, F = _tumble(scenario, duration=1800 if scenario == "mag-glider" else 600)  # default durations
    _, m, g, _, _, _ = mag_log.samples(lg, use_dip=use_dip)
    cal = mag.calibrate(m, F, g)
    b_err, h_rms = _truth_check(lg, cal)
    print(f"{scenario} dip={use_dip}: b error {b_err * 1e6:.3f} uT, heading {h_rms:.3f} deg RMS, {cal.model}")
    assert cal.model == "symmetric", cal.reason
    # glider coverage (pitch +-30, roll +-20 deg) sees the vertical axis poorly: without the
    # bootstrap bias correction the 1% noise leaves ~0.1 uT in b_z
    assert b_err < 0.1e-6, f"hard iron off by {b_err * 1e6:.3f} uT"
    assert h_rms < 0.1, f"heading {h_rms:.3f} deg RMS"
    assert cal.n - cal.inliers >= 0.015 * cal.n  # the outliers were found
    assert abs(cal.norm_residual_pct - 100 * 0.01 / np.sqrt(1)) < 0.5


def test_glider_coverage_needs_the_dip_constraint_or_steps_down():
    from gins.calib import mag_log

    lg, F = _tumble("mag-glider", noise_frac=0.003, outlier_frac=0.0)
    _, m, g, _, _, _ = mag_log.samples(lg, use_dip=True)
    with_dip = mag.calibrate(m, F, g)
    assert with_dip.coverage < 0.8 and with_dip.dip_std_deg is not None
    b_err, h_rms = _truth_check(lg, with_dip)
    assert b_err < 0.1e-6 and h_rms < 0.1


def test_refusals(tmp_path, run):
    rng = np.random.default_rng(0)
    F = 50e-6
    # rotation about z only: the samples lie in a plane
    a = rng.uniform(0, 2 * np.pi, 500)
    planar = np.stack([F * 0.5 * np.cos(a), F * 0.5 * np.sin(a), np.full_like(a, -F * 0.86)], -1)
    planar += rng.standard_normal(planar.shape) * 1e-8
    with pytest.raises(InputError, match="one plane"):
        mag.calibrate(planar, F)
    with pytest.raises(InputError, match="at least"):
        mag.calibrate(planar[:20], F)
    u = rng.standard_normal((500, 3))
    u /= np.linalg.norm(u, axis=1, keepdims=True)
    with pytest.raises(InputError, match="inconsistent"):
        mag.calibrate(u * F * 10, F)   # data ten times the field: wrong units
    lg, F = _tumble("mag-tumble", duration=60)
    write_log(lg, tmp_path / "t.mcap")
    code, _, err = run("calibrate", "mag", tmp_path / "t.mcap", "-o", tmp_path / "p.toml", "--field-norm", F * 3)
    assert code == 2 and "inconsistent" in err
    code, _, err = run("calibrate", "mag", tmp_path / "nothere.mcap", "-o", tmp_path / "p.toml")
    assert code == 2 and "nothere" in err


def test_cli_json_profile_and_validation(tmp_path, run):
    lg, F = _tumble("mag-tumble", duration=300)
    write_log(lg, tmp_path / "tumble.mcap")
    val = simulate("trolley-rect", duration=330, seed=9, clock_delays={})
    write_log(val, tmp_path / "val.mcap")
    out = tmp_path / "prof.toml"
    start = json.loads(lg.meta["sim.start"])
    code, stdout, err = run("calibrate", "mag", tmp_path / "tumble.mcap", "-o", out, "--json",
                            "--lat", start["lat_deg"], "--lon", start["lon_deg"], "--date", lg.meta["sim.date"],
                            "--validate", tmp_path / "val.mcap", "--plot", tmp_path / "m.png")
    assert code == 0, err
    d = json.loads(stdout)
    assert set(d) >= {"hard_iron_T", "soft_iron", "field_norm_T", "norm_residual_pct", "model", "inliers",
                      "coverage", "validation"}
    assert np.allclose(d["hard_iron_T"], SIM_TRUTH["mag"]["hard_iron_T"], atol=1e-7)
    assert d["validation"]["n"] > 300 and d["validation"]["heading_rms_deg"] < 1.2  # AHRS itself: 0.7 deg RMS
    assert (tmp_path / "m.png").stat().st_size > 10_000
    from gins import profile

    p = profile.load(out)
    assert p["mag"]["model"] == "symmetric" and len(p["mag"]["soft_iron"]) == 3


def test_real_seaglider(realdata, run, tmp_path):
    """Calibrate on SG167 dives 93-95, validate on 96-97 against the glider's own compass."""
    d = realdata / "seaglider-sg167"
    cal_files = [d / f"p16700{n}.nc" for n in (93, 94, 95)]
    val_files = [d / f"p16700{n}.nc" for n in (96, 97)]
    args = ["calibrate", "mag", *cal_files, "-o", tmp_path / "sg.toml", "--json"]
    for v in val_files:
        args += ["--validate", v]
    code, stdout, err = run(*args)
    assert code == 0, err
    res = json.loads(stdout)
    rms = res["validation"]["heading_rms_deg"]
    print(f"SG167 validation heading RMS {rms:.3f} deg, mean {res['validation']['heading_mean_deg']:.3f}")
    assert rms < 0.5
    # the uncalibrated heading (raw counts as they are) is several degrees off
    from gins.calib import mag_log
    from gins.io.importers.seaglider import read_dives

    lv = read_dives(val_files)
    t, m, _, p, r, _ = mag_log.samples(lv, use_dip=False)
    psi = mag.heading(m, p, r, np.zeros(3), np.eye(3), np.radians(float(lv.meta["declination_deg"])))
    raw = mag.heading_errors(psi, np.radians(lv["ahrs"]["heading"].to_numpy()))
    assert raw["heading_rms_deg"] > 2.0


def test_import_seaglider(realdata, run, tmp_path):
    d = realdata / "seaglider-sg167"
    code, out, err = run("import", "seaglider", d / "p1670093.nc", d / "p1670094.nc", "-o", tmp_path / "sg.mcap")
    assert code == 0, err
    from gins.io import read_log

    lg = read_log(tmp_path / "sg.mcap")
    assert {"mag", "ahrs", "depth", "gps", "speed", "dr"} <= set(lg.streams)
    assert json.loads(lg.stream_meta["mag"]["units"])["mag_x"] == "counts"
    assert np.all(np.diff(lg["mag"]["t"].to_numpy()) > 0)
    bad = tmp_path / "x.nc"
    bad.write_bytes(b"CDF\x01garbage")
    code, _, err = run("import", "seaglider", bad, "-o", tmp_path / "y.mcap")
    assert code == 2 and "x.nc" in err


def _synthetic_tumble(seed, n=600, noise=0.01, dip_deg=60.0, F=50e-6):
    """Uniformly random attitudes; m = A h + b + noise, and the exact gravity-up direction."""
    from gins.frames import quat_to_dcm

    rng = np.random.default_rng(seed)
    q = rng.standard_normal((n, 4))
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    C = quat_to_dcm(q)   # body -> nav
    dip = np.radians(dip_deg)
    h = np.einsum("nji,j->ni", C, F * np.array([0.0, np.cos(dip), -np.sin(dip)]))
    up = np.einsum("nji,j->ni", C, np.array([0.0, 0.0, 1.0]))
    W = np.array(SIM_TRUTH["mag"]["soft_iron"])
    b = np.array(SIM_TRUTH["mag"]["hard_iron_T"])
    return h @ np.linalg.inv(W).T + b + noise * F * rng.standard_normal(h.shape), up, b


@pytest.mark.slow
def test_reported_covariance_matches_the_scatter_over_seeds():
    """The hard iron's reported std against its spread over 100 noise draws (no dip: 0.1 s a fit).

    Measured: reported/empirical 1.03-1.11 per axis; the covariance of the pre-bootstrap
    fit from the Huber-modified Jacobian with the raw-residual sigma gave 1.12-1.38.
    """
    bs, stds = [], []
    for seed in range(100):
        m, _, _ = _synthetic_tumble(seed)
        cal = mag.calibrate(m, 50e-6)
        bs.append(cal.hard_iron)
        stds.append(np.sqrt(np.diag(cal.covariance)[:3]))
    ratio = np.mean(stds, axis=0) / np.std(bs, axis=0, ddof=1)
    print("reported/empirical std of b:", ratio)
    # the empirical std of 100 draws is itself uncertain by 7% (1 sigma)
    assert np.all((ratio > 0.85) & (ratio < 1.18)), ratio


def _shaken(seed):
    """A tumble whose accelerometer also feels 2 m/s^2 random kicks 40% of the time (1 s blocks)."""
    lg, F = _tumble("mag-tumble", noise_frac=0.003, outlier_frac=0.0, seed=seed)
    imu = lg["imu"].copy()
    rng = np.random.default_rng(seed)
    n, blk = len(imu), 100
    kick = np.repeat(rng.standard_normal((n // blk + 1, 3)) * 2.0, blk, axis=0)[:n]
    on = np.repeat(rng.random(n // blk + 1) < 0.4, blk)[:n]
    for i, a in enumerate("xyz"):
        imu[f"accel_{a}"] += np.where(on, kick[:, i], 0.0)
    lg.add("imu", imu)
    return lg, F


@pytest.mark.parametrize("gated", [True, False])
def test_dip_constraint_only_where_the_specific_force_is_gravity(gated):
    """Measured dip std 0.202-0.205 deg gated, 0.233-0.246 deg with every sample (seeds 0-2)."""
    from gins.calib import mag_log

    lg, F = _shaken(0)
    _, m, g, _, _, _ = mag_log.samples(lg, use_dip=True, band=mag_log.GRAVITY_BAND if gated else np.inf)
    assert (np.isnan(g).any(axis=1).mean() > 0.2) == gated
    cal = mag.calibrate(m, F, g)
    b_err, h_rms = _truth_check(lg, cal)
    assert b_err < 0.02e-6 and h_rms < 0.03
    assert (cal.dip_std_deg < 0.22) == gated, cal.dip_std_deg


@pytest.mark.parametrize("aligned", [True, False])
def test_gravity_on_the_magnetometer_clock(aligned, monkeypatch):
    """Magnetometer stamped 0.25 s late: the gravity direction is taken at the mag sample's time
    on the IMU clock. Measured dip std 1.5-1.7 deg with the estimated offset (-0.16 s: the
    estimator's own error), 4.4 deg without."""
    from gins.calib import mag_log

    prof = json.loads(json.dumps(SIM_TRUTH))
    F = json.loads(simulate("mag-tumble", duration=10, seed=0).meta["sim.mag"])["field_norm_T"]
    prof["mag"]["noise_T"] = 0.003 * F
    prof["mag"]["lsb_T"] = 0.0
    lg = simulate("mag-tumble", duration=600, seed=0, profile=prof, clock_delays={"mag": 0.25})
    if not aligned:
        monkeypatch.setattr(mag_log, "_mag_clock_offset", lambda lg, stream: 0.0)
    notes: list[str] = []
    _, m, g, _, _, _ = mag_log.samples(lg, use_dip=True, notes=notes)
    assert any("clock offset" in n for n in notes) == aligned
    cal = mag.calibrate(m, F, g)
    assert (cal.dip_std_deg < 2.5) == aligned, cal.dip_std_deg


@pytest.mark.parametrize("imu_mount", ["frd"])
def test_imu_mount_gives_the_body_frame_calibration(imu_mount, monkeypatch):
    """The tumble's IMU recorded in FRD (or RFU) axes with its ``[imu] mount`` saying so gives the
    FLU log's gravity, pitch, roll and calibration; read without the mount (the accelerometer taken
    as the body's, as before) the dip constraint points the wrong way and the fit is off. (The
    clocks are one: the magnetometer's offset estimate is not what is tested here.)"""
    from gins.calib import mag_log

    monkeypatch.setattr(mag_log, "_mag_clock_offset", lambda lg, stream: 0.0)
    lg, F = _tumble("mag-tumble", noise_frac=0.003, outlier_frac=0.0, duration=200)
    _, m, g, pitch, roll, _ = mag_log.samples(lg, use_dip=True)
    ref = mag.calibrate(m, F, g)
    C = frames.mount_matrix(imu_mount)                 # C_s^b: the sensor's axes are C^T of the body's
    imu = lg["imu"].copy()
    for kind in ("gyro", "accel"):
        cols = [f"{kind}_{a}" for a in "xyz"]
        imu[cols] = imu[cols].to_numpy() @ C           # rows: (C^T v_b)^T = v_b^T C
    lg.add("imu", imu)
    _, m2, g2, pitch2, roll2, _ = mag_log.samples(lg, use_dip=True, imu_mount=imu_mount)
    assert np.array_equal(np.isnan(g2), np.isnan(g))
    ok = np.isfinite(g).all(axis=1)
    assert np.abs(g2[ok] - g[ok]).max() < 1e-12 * np.abs(g[ok]).max()
    assert np.abs(pitch2 - pitch).max() < 1e-12 and np.abs(frames.wrap_pi(roll2 - roll)).max() < 1e-12
    cal = mag.calibrate(m2, F, g2)
    assert np.abs(cal.hard_iron - ref.hard_iron).max() < 1e-12
    assert np.abs(cal.soft_iron - ref.soft_iron).max() < 1e-9
    _, _, g_raw, _, _, _ = mag_log.samples(lg, use_dip=True)       # the mount ignored
    wrong = mag.calibrate(m, F, g_raw)
    print(f"{imu_mount}: dip std {ref.dip_std_deg:.3f} deg; mount ignored: b off by "
          f"{np.abs(wrong.hard_iron - ref.hard_iron).max() * 1e6:.3f} uT, dip std {wrong.dip_std_deg} deg")
    assert wrong.dip_std_deg is None or wrong.dip_std_deg > 10 * ref.dip_std_deg


def test_noise_and_field_error_match_the_truth_over_seeds():
    """``noise`` (the robust norm residual) against the simulated noise per axis, and
    ``field_error`` (the rms calibrated-field error the parameter covariance predicts) against the
    rms error of each fit's calibrated field computed from the true b and W, over 40 draws (no
    dip: 0.1 s a fit). The filter's heading noise and heading-bias prior rest on these two."""
    W = np.array(SIM_TRUTH["mag"]["soft_iron"])
    b = np.array(SIM_TRUTH["mag"]["hard_iron_T"])
    F, frac = 50e-6, 0.01
    u = mag.fibonacci_sphere(200)
    raw = b + (F * u) @ np.linalg.inv(W).T    # noiseless raw samples of field F u
    noise, predicted, actual = [], [], []
    for seed in range(40):
        m, _, _ = _synthetic_tumble(seed, noise=frac, F=F)
        cal = mag.calibrate(m, F)
        noise.append(cal.noise)
        predicted.append(mag.field_error(cal))
        err = (raw - cal.hard_iron) @ cal.soft_iron.T - F * u
        actual.append(np.mean(err**2))
    noise_ratio = np.mean(noise) / (frac * F)
    err_ratio = np.sqrt(np.mean(np.square(predicted)) / np.mean(actual))
    print(f"noise/true {noise_ratio:.3f}; predicted/actual field error {err_ratio:.3f}")
    assert abs(noise_ratio - 1) < 0.015   # measured 0.997
    # the empirical mean square of 40 draws is uncertain by about 12% in its root
    assert 0.8 < err_ratio < 1.25
