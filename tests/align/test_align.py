"""Alignment: cleaning, offsets against known simulated delays, resampling, CLI, real Slocum clocks."""

from __future__ import annotations

import json

import numpy as np
import pandas as pd
import pytest

from gins.align import align
from gins.align.clean import clean_stream
from gins.align.offsets import two_clock_offset
from gins.align.pipeline import estimate_offsets
from gins.align.resample import resample, slerp, tag_epochs
from gins.io import read_log, write_log
from gins.sim import simulate

COVERAGE_SCENARIO = "mag-glider"
COVERAGE_KW = {"duration": 200, "ahrs_rms_deg": (0.7, 0.4)}   # the paper's AHRS errors, 10 Hz
DRIFT_TOL_PPM = 1.0        # measured error 0.05 ppm, std 0.54 ppm
DRIFT_END_TOL_S = 0.0015    # measured 0.63 and 0.46 ms at the two ends (187 ms before the fix)
GPS_STD_MAX_S = 0.085       # measured 0.042 s


# |estimate - truth| [s] measured for these logs (ahrs, mag), tolerance about twice that
MEASURED = {("trolley-rect", 1): (0.0011, 0.0025), ("trolley-rect", 2): (0.0104, 0.0063),
            ("mag-glider", 3): (0.0001, 0.0001)}


@pytest.mark.parametrize(("scenario", "seed"), list(MEASURED))
def test_offsets_recovered(scenario, seed):
    """AHRS 0.35 s late, magnetometer 0.12 s early: within twice the measured error, inside the band."""
    lg = simulate(scenario, seed=seed)
    truth = json.loads(lg.meta["sim.true_offsets_s"])
    r = align(lg, estimate=True)
    for name, measured in zip(("ahrs", "mag"), MEASURED[(scenario, seed)], strict=True):
        est, std = r.summary["offsets_s"][name], r.summary["offset_std_s"][name]
        assert abs(est - truth[name]) < 2 * max(measured, 1e-3), (name, est, truth[name])
        assert abs(est - truth[name]) < 3 * std, (name, est, std, truth[name])
    # applied: the aligned AHRS stamps are the true sample times (within the estimate's error)
    ah = r.log["ahrs"]
    t_true = lg["ahrs"]["t"].to_numpy() - int(0.35e9)
    assert np.abs(ah["t"].to_numpy() - t_true).max() < 2 * max(MEASURED[(scenario, seed)][0], 1e-3) * 1e9


def test_offsets_clean_fast_aiding():
    """A nearly noiseless 50 Hz AHRS and magnetometer, IMU 100 Hz: within 5 ms (the goal), both."""
    lg = simulate("trolley-rect", duration=300, seed=4, imu_rate=100, aiding_rate=50, ahrs_rms_deg=(0.01, 0.01),
                  clean=False)
    truth = json.loads(lg.meta["sim.true_offsets_s"])
    s = align(lg, estimate=True).summary
    for name in ("ahrs", "mag"):
        assert abs(s["offsets_s"][name] - truth[name]) < 0.005, (name, s["offsets_s"][name])
    assert "least squares" in s["offset_methods"]["ahrs"]


@pytest.mark.parametrize("rates", [{}, {"imu_rate": 50, "aiding_rate": 50, "duration": 120}])
def test_offset_std_covers_the_error(rates):
    """Over 20 seeds (paper-level AHRS errors), AHRS and magnetometer at 10 Hz and at 50 Hz:
    |error| < 2 std in at least 18, and the normalized errors' RMS between 0.5 and 1.5 (a std too
    wide fails as well as one too narrow). Measured: at 10 Hz over 200 s, AHRS RMS 6.8 ms (mean std
    6.5 ms, the lag's Cramer-Rao bound 6.15 ms), 19 of 20, RMS of error/std 1.09; magnetometer 2.2 ms
    (std 2.0 ms), 19 of 20, 1.00; at 50 Hz over 120 s, AHRS 9.1 ms (std 8.0 ms, bound 8.0 ms), 19 of
    20, 1.13; magnetometer 1.1 ms (std 1.9 ms), 20 of 20, 0.58."""
    z: dict[str, list] = {}
    for seed in range(20):
        lg = simulate(COVERAGE_SCENARIO, seed=seed, clean=False, **{**COVERAGE_KW, **rates})
        truth = json.loads(lg.meta["sim.true_offsets_s"])
        s = align(lg, estimate=True).summary
        for name in ("ahrs", "mag"):
            z.setdefault(name, []).append((s["offsets_s"][name] - truth[name]) / s["offset_std_s"][name])
    for name, v in z.items():
        v = np.abs(np.array(v))
        assert np.count_nonzero(v < 2) >= 18, (name, np.round(v, 2))
        assert 0.5 < np.sqrt(np.mean(v**2)) < 1.5, (name, np.round(v, 2))


def test_ahrs_std_honest_against_the_lag_bound():
    """The paper's AHRS errors at 50 Hz on a 250 s trolley rectangle (two turns), 10 seeds, the AHRS
    alone estimated: every reported std at least 0.8 of the lag's Cramer-Rao bound (an honest std is
    not below it: ``gins.sim.bounds``), their mean at most 1.5 of it (one too wide fails), |error| <
    2 std in at least 9 and the RMS of error/std within 0.6-1.25. Measured: std/bound 0.93-1.35
    (mean 1.04), RMS of error/std 0.86, 10 of 10. Before (the whitened heading and tilt residuals
    pooled into one variance, the bin means' lag-1 correlation left out): std/bound 0.61-3.33, 7 of 10
    below 0.7, RMS of error/std 1.34, 8 of 10."""
    from gins.sim.bounds import ahrs_lag_crb_s

    ratio, z = [], []
    for seed in range(10):
        lg = simulate("trolley-rect", duration=250, seed=seed, imu_rate=100, aiding_rate=50, clean=False)
        truth = json.loads(lg.meta["sim.true_offsets_s"])
        e = estimate_offsets(lg, given={"mag": truth["mag"], "gps": truth["gps"]})["ahrs"]
        ratio.append(e.std_s / ahrs_lag_crb_s(lg))
        z.append((e.offset_s - truth["ahrs"]) / e.std_s)
    ratio, z = np.array(ratio), np.abs(np.array(z))
    assert ratio.min() > 0.8, np.round(ratio, 2)
    assert ratio.mean() < 1.5, np.round(ratio, 2)
    assert np.count_nonzero(z < 2) >= 9, np.round(z, 2)
    assert 0.6 < np.sqrt(np.mean(z**2)) < 1.25, np.round(z, 2)


def test_drift_and_offset_consistent():
    """A 200 ppm AHRS clock over 1800 s: the drift found, and the stamps right at both ends (the
    offset is the one at the reference's first stamp, from the same fit as the drift)."""
    lg = simulate("mag-glider", duration=1800, seed=2, clock_drift_ppm={"ahrs": 200.0}, clean=False)
    r = align(lg, estimate=True, drift=True)
    assert abs(r.summary["drift_ppm"]["ahrs"] + 200) < DRIFT_TOL_PPM, r.summary["drift_ppm"]
    t0 = int(lg["imu"]["t"].iloc[0])
    stamp = lg["ahrs"]["t"].to_numpy()
    true = t0 + (stamp - t0 - 0.35e9) / (1 + 200e-6)
    err = r.log["ahrs"]["t"].to_numpy() - true
    assert abs(err[0]) < DRIFT_END_TOL_S * 1e9 and abs(err[-1]) < DRIFT_END_TOL_S * 1e9, (err[0] / 1e9, err[-1] / 1e9)
    # without --drift no drift is applied
    assert align(lg, estimate=True).summary["drift_ppm"] == {}


def test_lag_at_the_edge_widened_or_refused(caplog):
    """The best lag at the edge of the search: widened (x2, x4) and found, or refused with a message."""
    lg = simulate("mag-glider", duration=300, seed=1, clean=False)
    r = align(lg, estimate=True, max_lag_s=0.1)          # 0.35 s found at the second widening
    assert abs(r.summary["offsets_s"]["ahrs"] + 0.35) < 0.01
    with caplog.at_level("WARNING"):
        r = align(lg, estimate=True, max_lag_s=0.05)     # +-0.2 s at most: refused
    assert "ahrs" not in r.summary["offsets_s"]
    assert "edge of the searched" in caplog.text and "ahrs" in caplog.text


def test_gps_offset_from_the_track(caplog):
    """GPS 0.2 s late on the trolley (continuous fixes): found from fixes vs speed x heading; on the
    glider (fixes at the surface only) skipped with a message."""
    lg = simulate("trolley-rect", duration=480, seed=3, imu_rate=10, aiding_rate=10, clean=False)
    s = align(lg, estimate=True).summary
    est, std = s["offsets_s"]["gps"], s["offset_std_s"]["gps"]
    assert abs(est + 0.2) < 3 * std and std < GPS_STD_MAX_S, (est, std)
    assert "gps fixes" in s["offset_methods"]["gps"]
    lg = simulate("glider-sawtooth", duration=4000, seed=1, imu_rate=2, aiding_rate=1, clean=False)
    with caplog.at_level("WARNING"):
        s = align(lg, estimate=True).summary
    assert "gps" not in s["offsets_s"] and "surface only" in caplog.text


def test_given_offsets_and_sign_convention():
    lg = simulate("trolley-line", duration=120, seed=0)
    r = align(lg, offsets={"ahrs": -0.35, "gps": -0.2})
    assert r.summary["offsets_s"] == {"ahrs": -0.35, "gps": -0.2}
    assert np.array_equal(r.log["ahrs"]["t"].to_numpy(), lg["ahrs"]["t"].to_numpy() - 350_000_000)
    assert "epoch" in r.log["gps"].columns


def test_clean_unsorted_duplicates_and_gaps():
    t = np.arange(100, dtype=np.int64) * 10_000_000
    df = pd.DataFrame({"t": t, "x": np.arange(100.0)})
    messy = pd.concat([df.iloc[:40], df.iloc[39:40], df.iloc[60:], df.iloc[45:50]]).reset_index(drop=True)
    messy.loc[len(messy)] = [int(t[20]), -1.0]  # same stamp, other value
    out, rep = clean_stream(messy)
    assert np.all(np.diff(out["t"].to_numpy()) > 0)
    assert rep["duplicates_exact"] == 1 and rep["duplicates_conflicting"] == 1
    assert rep["non_monotonic"] >= 1
    assert len(rep["gaps"]) == 2  # 40..45 and 50..60
    assert out.loc[out["t"] == t[20], "x"].item() == 20.0  # the first of the conflicting pair is kept


def test_resample_never_across_gaps_or_ends():
    t = np.array([0, 1, 2, 10, 11], dtype=np.int64) * 1_000_000_000
    df = pd.DataFrame({"t": t, "x": [0.0, 1, 2, 10, 11], "heading": [350.0, 10, 30, 50, 70]})
    ref = np.arange(-1, 13, dtype=np.int64) * 1_000_000_000 + 500_000_000
    out, missing = resample(df, ref, max_gap_s=2.0)
    x = out["x"].to_numpy()
    assert np.isnan(x[0]) and np.isnan(x[-1]) and np.isnan(x[4])   # before, after, inside the gap
    assert x[1] == 0.5 and x[11] == 10.5 and np.isnan(x[12])
    assert abs(out["heading"].to_numpy()[1] - 0.0) < 1e-9           # 350 -> 10 through north
    assert missing == int(np.isnan(x).sum())
    assert list(tag_epochs(np.array([0, 5, 10]), np.array([1, 5, 9]))) == [-1, 1, 2]


def test_slerp_midpoint():
    from gins import frames

    q0 = frames.euler_to_quat(0.0, 0.0, 0.0)[None]
    q1 = frames.euler_to_quat(np.radians(90), 0.0, 0.0)[None]
    h, _, _ = frames.quat_to_euler(slerp(q0, q1, np.array([0.5])))
    assert abs(np.degrees(h[0]) - 45) < 1e-9


def test_two_clock_offset():
    rng = np.random.default_rng(0)
    t = np.sort(rng.uniform(0, 3600, 2000)) * 1e9
    other = t - (0.4e9 + 20e-6 * t) + rng.normal(0, 0.01e9, t.size)
    r = two_clock_offset(t.astype(np.int64), other.astype(np.int64))
    assert abs(r["offset_s"] - 0.4) < 0.005 and abs(r["drift_ppm"] - 20) < 1


def test_two_clock_offset_cuts_at_5_mad():
    """30% of the second clock's stamps late by 6-50 sigma: every one of them left out (5 MAD), the
    line unbiased; the cut at 50 MAD kept them all (offset +0.08 s off)."""
    rng = np.random.default_rng(0)
    t = np.sort(rng.uniform(0, 3600, 2000)) * 1e9
    other = t - (0.4e9 + 200e-6 * t) + rng.normal(0, 0.01e9, t.size)
    bad = rng.random(t.size) < 0.3
    other[bad] -= rng.uniform(0.06e9, 0.5e9, bad.sum())
    r = two_clock_offset(t.astype(np.int64), other.astype(np.int64))
    assert r["n_rejected"] == bad.sum()
    assert abs(r["offset_s"] - 0.4) < 0.002 and abs(r["drift_ppm"] - 200) < 1
    assert abs(r["residual_std_s"] - 0.01) < 0.001


def test_cli(tmp_path, run):
    lg = simulate("trolley-rect", seed=5)
    write_log(lg, tmp_path / "in.mcap")
    code, out, err = run("align", tmp_path / "in.mcap", "-o", tmp_path / "al", "--estimate-offsets", "--json",
                         "--interpolate", "ahrs")
    assert code == 0, err
    d = json.loads(out)
    assert set(d) >= {"reference", "offsets_s", "offset_std_s", "drift_ppm", "gaps", "dropped_duplicates"}
    assert abs(d["offsets_s"]["ahrs"] + 0.35) < 0.2
    al = read_log(tmp_path / "al")
    assert np.array_equal(al["ahrs"]["t"].to_numpy(), al["imu"]["t"].to_numpy())  # resampled onto the IMU
    assert json.loads(al.meta["align"])["offsets_s"]["ahrs"] == d["offsets_s"]["ahrs"]
    code, out, err = run("align", tmp_path / "in.mcap", "-o", tmp_path / "al2.mcap", "--offset", "ahrs=-0.35")
    assert code == 0, err
    assert "ahrs" in out and "(given)" in out
    code, _, err = run("align", tmp_path / "in.mcap", "-o", tmp_path / "x", "--estimate-offsets", "--max-lag", "0")
    assert code == 2 and "--max-lag" in err
    code, _, err = run("align", tmp_path / "in.mcap", "-o", tmp_path / "in.mcap")
    assert code == 2 and "overwrite" in err
    code, _, err = run("align", tmp_path / "in.mcap", "-o", tmp_path / "x", "--offset", "ahrs")
    assert code == 2
    code, _, err = run("align", tmp_path / "in.mcap", "-o", tmp_path / "x", "--reference", "sonar")
    assert code == 2 and "sonar" in err


def test_real_slocum_clocks(realdata, run, tmp_path):
    """The science CTD's own clock against the glider's: offset and drift (SG amadeus, 2014)."""
    d = realdata / "slocum-dbdreader"
    code, _, err = run("import", "slocum", d / "amadeus-2014-204-05-000.dbd", d / "amadeus-2014-204-05-000.ebd",
                       "-o", tmp_path / "sl.mcap")
    assert code == 0, err
    lg = read_log(tmp_path / "sl.mcap")
    assert {"ahrs", "depth", "gps", "dr", "ctd"} <= set(lg.streams)
    assert 54 < lg["gps"]["lat"].median() < 55
    code, out, err = run("align", tmp_path / "sl.mcap", "-o", tmp_path / "al", "--json")
    assert code == 0, err
    clk = json.loads(out)["instrument_clocks"]["ctd"]
    print(f"Slocum CTD clock: offset {clk['offset_s']:.3f} s, drift {clk['drift_ppm']:.1f} ppm, "
          f"residual {clk['residual_std_s']:.3f} s over {clk['span_s']:.0f} s")
    assert 0.0 < clk["offset_s"] < 1.5 and abs(clk["drift_ppm"]) < 1000
    bad = tmp_path / "x.dbd"
    bad.write_bytes(b"nonsense")
    code, _, err = run("import", "slocum", bad, "-o", tmp_path / "y.mcap")
    assert code == 2 and "x.dbd" in err


def test_mag_offset_on_a_two_hour_glider_mission():
    """Two dives (7000 s): fitted whole, the gyro integration's drift over two hours went into the
    lag (+5.45 +- 0.23 s, not converged, for a true +0.12 s); by 900 s windows combined,
    measured +0.126 +- 0.019 s."""
    from gins.align.pipeline import estimate_offsets

    lg = simulate("glider-sawtooth", duration=7000, seed=21, aiding_rate=1, truth_rate=1, clean=False,
                  current=(0.10, 0.05), aoa_deg=2.5, speed_scale=1.03)   # the README's mission
    truth = json.loads(lg.meta["sim.true_offsets_s"])["mag"]
    e = estimate_offsets(lg, given={"ahrs": -0.35, "gps": -0.2, "depth": 0.0})["mag"]
    assert abs(e.offset_s - truth) < 3 * e.std_s and e.std_s < 0.04, (e.offset_s, e.std_s, truth)


def test_mag_drift_through_windows():
    """A magnetometer clock 200 ppm fast over an hour (four 900 s windows): the line through the
    windows' offsets, the windows fitted again on stamps corrected by the first line's drift;
    measured -199.35 +- 1.06 ppm and +0.1187 +- 0.0021 s at the anchor (one pass, the windows
    seeing the drift as a misfit: -199.6 +- 6.7 ppm, +0.1196 +- 0.0140 s)."""
    from gins.align.pipeline import estimate_offsets

    lg = simulate("mag-glider", duration=3600, seed=2, clock_drift_ppm={"mag": 200.0}, clean=False)
    e = estimate_offsets(lg, drift=True, given={"ahrs": -0.35})["mag"]
    assert abs(e.drift_ppm + 200.0) < 3 * e.drift_std_ppm and e.drift_std_ppm < 2.5, (e.drift_ppm, e.drift_std_ppm)
    assert abs(e.anchored_offset_s - 0.12) < 3 * e.anchored_std_s and e.anchored_std_s < 0.004, (
        e.anchored_offset_s, e.anchored_std_s)


def test_ahrs_offset_on_a_six_hour_glider_mission():
    """Six hours of dives: fitted whole with one constant gyro bias, the gyro integration's drift
    went into the lag (-7.07 +- 1.17 s, not converged, for a true -0.35 s); by 900 s windows
    combined, measured -0.325 +- 0.025 s."""
    from gins.align.pipeline import estimate_offsets

    lg = simulate("glider-sawtooth", duration=21600, seed=21, aiding_rate=1, truth_rate=1, clean=False,
                  current=(0.10, 0.05), aoa_deg=2.5, speed_scale=1.03)
    truth = json.loads(lg.meta["sim.true_offsets_s"])["ahrs"]
    e = estimate_offsets(lg, given={"mag": 0.12, "gps": -0.2, "depth": 0.0})["ahrs"]
    assert abs(e.offset_s - truth) < 3 * e.std_s and e.std_s < 0.05, (e.offset_s, e.std_s, truth)


def test_ahrs_drift_through_windows():
    """An AHRS clock 200 ppm fast over an hour (four windows): the drift and the offset at the
    anchor from the windows' line, the windows fitted again on drift-corrected stamps; measured
    -199.80 +- 0.21 ppm and -0.35003 +- 0.00042 s (one pass: +- 6.7 ppm, +- 0.0136 s)."""
    from gins.align.pipeline import estimate_offsets

    lg = simulate("mag-glider", duration=3600, seed=2, clock_drift_ppm={"ahrs": 200.0}, clean=False)
    e = estimate_offsets(lg, drift=True, given={"mag": 0.12})["ahrs"]
    assert abs(e.drift_ppm + 200.0) < 3 * e.drift_std_ppm and e.drift_std_ppm < 0.5, (e.drift_ppm, e.drift_std_ppm)
    assert abs(e.anchored_offset_s + 0.35) < 3 * e.anchored_std_s and e.anchored_std_s < 0.001, (
        e.anchored_offset_s, e.anchored_std_s)


def test_depth_offset_from_vertical_motion():
    """Depth stamped 0.8 s late on a glider: the depth rate against speed x IMU pitch finds it."""
    lg = simulate("glider-sawtooth", duration=7200, seed=4,
                  clock_delays={"ahrs": 0.35, "mag": -0.12, "gps": 0.2, "depth": 0.8})
    r = align(lg, estimate=True)
    est, std = r.summary["offsets_s"]["depth"], r.summary["offset_std_s"]["depth"]
    assert abs(est + 0.8) < 3 * std and std < 1.0, (est, std)
    assert "vertical motion" in r.summary["offset_methods"]["depth"]


def test_depth_offset_over_20_seeds():
    """Depth stamped 0.25 s late on 20 short glider logs (20 min, dives to 30 m, IMU 5 Hz): the
    depth fitted against the integrated speed x pitch (differences, white-plus-random-walk GLS).
    Measured: RMS error 61 ms, mean std 42 ms, 17 of 20 within 2 std, 19 within 3 (the rate
    cross-correlation it replaced: RMS 367 ms on the hour-long dive, biased by -0.36 s)."""
    errs, stds = [], []
    for seed in range(20):
        lg = simulate("glider-sawtooth", duration=1200, imu_rate=5, aiding_rate=1, seed=seed, dive_depth=30,
                      clock_delays={"depth": 0.25})
        e = estimate_offsets(lg, given={"ahrs": 0.0, "mag": 0.0, "gps": 0.0})["depth"]
        errs.append(e.offset_s + 0.25)
        stds.append(e.std_s)
    errs, stds = np.array(errs), np.array(stds)
    assert np.sqrt(np.mean(errs**2)) < 0.12
    assert np.mean(np.abs(errs) < 2 * stds) >= 0.75
    assert np.mean(np.abs(errs) < 3 * stds) >= 0.9
    assert stds.max() < 0.1


@pytest.mark.parametrize("miss_s", [8.0, 20.0])
def test_depth_scan_at_its_edge_widened_or_refused(monkeypatch, caplog, miss_s):
    """The depth fit's lag scan (+-3 s around the coarse peak) when the coarse peak misses by more:
    8 s, the scan widened (+-6, +-12 s) and the lag found (measured -0.286 +- 0.053 s for a true
    -0.25 s, as from a coarse peak on the lag); 20 s, beyond +-12 s, refused with a warning naming
    the stream and the lag, no depth offset applied. Before: the scan scored no lag at all (every
    shifted record ran past the track's ends), returned the coarse peak silently."""
    import gins.align.offsets as off

    coarse = off.estimate_offset

    def missing(*args, **kw):
        e = coarse(*args, **kw)
        if e is not None and kw.get("method") == "depth":
            e.offset_s += miss_s
        return e

    monkeypatch.setattr(off, "estimate_offset", missing)
    lg = simulate("glider-sawtooth", duration=1200, imu_rate=5, aiding_rate=1, seed=1, dive_depth=30,
                  clock_delays={"depth": 0.25})
    with caplog.at_level("WARNING"):
        e = estimate_offsets(lg, given={"ahrs": 0.0, "mag": 0.0, "gps": 0.0})
    if miss_s < 12:
        assert abs(e["depth"].offset_s + 0.25) < 3 * e["depth"].std_s and e["depth"].std_s < 0.1, e["depth"]
        assert "edge" not in caplog.text
    else:
        assert "depth" not in e, e.get("depth")
        assert "no clock offset for depth" in caplog.text and "edge of the lags scanned" in caplog.text, caplog.text
        assert "+- 12 s, widened from +-3 s" in caplog.text, caplog.text


def test_depth_scan_scores_every_lag_on_the_same_samples():
    """The scan itself: the best lag of +-3 s around a start 5 s off is at the scan's edge (and so
    said), widened it is within 0.2 s of the truth (measured -0.40 s for -0.25 s); before, every
    lag of the scan ran the record past the track's ends and the start came back unscored."""
    from gins import frames
    from gins.align import lagfit
    from gins.units import NS

    lg = simulate("glider-sawtooth", duration=1200, imu_rate=5, aiding_rate=1, seed=1, dive_depth=30,
                  clock_delays={"depth": 0.25})
    imu = lg["imu"]
    anchor = int(imu["t"].iloc[0])
    tr = (imu["t"].to_numpy() - anchor) / NS
    pitch, _ = frames.level_from_specific_force(imu[["accel_x", "accel_y", "accel_z"]].to_numpy())
    u = np.interp(imu["t"].to_numpy(), lg["speed"]["t"].to_numpy(), lg["speed"]["speed"].to_numpy())
    vt = lagfit.VerticalTrack(tr, u, pitch)
    td = (lg["depth"]["t"].to_numpy() - anchor) / NS
    z = lg["depth"]["depth"].to_numpy()
    o, edge = lagfit._depth_scan(vt, td, z, -0.25 + 5.0)
    assert edge and abs(o - (-0.25 + 2.0)) < 1e-9, (o, edge)
    o, why = lagfit._depth_start(vt, td, z, -0.25 + 5.0)
    assert why is None and abs(o + 0.25) < 0.2, (o, why)
    o, edge = lagfit._depth_scan(vt, td, z, -0.25)
    assert not edge and abs(o + 0.25) < 0.2, (o, edge)


def test_mag_fit_converges_on_stamps_at_gyro_samples(caplog, monkeypatch):
    """A 480 s trolley rectangle, magnetometer 10 Hz on a 100 Hz gyro, stamps on the gyro's samples
    (align_bench clean-10, seed 4). With 0.2 s bins the lag sat on a kink of the gyro-integrated
    attitude and the Gauss-Newton steps alternated about it (each -0.86 of the one before): 30
    iterations and the warning (+5.33 ms, std 6.9 ms); the overshooting steps shortened, it
    converges (+5.43 ms). With the magnetometer's 0.5 s bins (the default): +0.72 ms, std 3.4 ms,
    converged. A fit that cannot converge in its iterations (cut to 6 here) still warns."""
    from gins.align import lagfit

    lg = simulate("trolley-rect", duration=480, seed=4, imu_rate=100, aiding_rate=10, ahrs_rms_deg=(0.01, 0.01),
                  clean=False)
    truth = json.loads(lg.meta["sim.true_offsets_s"])
    given = {"ahrs": truth["ahrs"], "gps": truth["gps"]}
    for bins, std_max in ((lagfit.BIN_S, 0.007), (0.2, 0.014)):
        monkeypatch.setattr(lagfit, "BIN_S", bins)
        caplog.clear()
        with caplog.at_level("WARNING"):
            e = estimate_offsets(lg, given=given)["mag"]
        assert "did not converge" not in caplog.text, (bins, caplog.text)
        assert abs(e.offset_s - truth["mag"]) < 2 * e.std_s and e.std_s < std_max, (bins, e.offset_s, e.std_s)
    caplog.clear()
    monkeypatch.setattr(lagfit, "MAX_ITER", 6)
    with caplog.at_level("WARNING"):
        estimate_offsets(lg, given=given)
    assert "the mag offset fit did not converge in 6 iterations" in caplog.text, caplog.text


def test_mag_windowed_std_covers_the_error_over_seeds(monkeypatch):
    """The magnetometer fitted by windows on a long record (mag-glider 2300 s: three windows of
    767 s; IMU 5 Hz, magnetometer 1 Hz, the AHRS given), 10 seeds: |error| < 2 std in at least 8,
    the RMS of error/std below 1.5 (a std too narrow fails) and above 0.2 (one five times too
    wide fails). Measured: error RMS 0.44 ms, std 1.02-1.32 ms, 10 of 10 within 2 std, RMS of
    error/std 0.40 (the windows' std is about 2.5 times the spread: conservative)."""
    from gins.align import lagfit

    combine = lagfit._combine_windows
    windows = []

    def counted(fits, tc, drift):
        windows.append(len(fits))
        return combine(fits, tc, drift)

    monkeypatch.setattr(lagfit, "_combine_windows", counted)
    z = []
    for seed in range(10):
        lg = simulate("mag-glider", duration=2300, seed=seed, imu_rate=5, aiding_rate=1, clean=False)
        truth = json.loads(lg.meta["sim.true_offsets_s"])
        windows.clear()
        e = estimate_offsets(lg, given={"ahrs": truth["ahrs"]})["mag"]
        assert windows == [3], windows           # fitted by its three windows, each converged
        z.append((e.offset_s - truth["mag"]) / e.std_s)
    z = np.abs(np.array(z))
    assert np.count_nonzero(z < 2) >= 8, np.round(z, 2)
    # measured RMS of error/std 0.40 (the windowed std is conservative, ~2.5x the spread): the
    # band fails a std too narrow and one much wider than that
    assert 0.2 < np.sqrt(np.mean(z**2)) < 0.8, np.round(z, 2)


def test_ahrs_lag_bound_is_the_efficient_estimates_spread():
    """``gins.sim.bounds``: over 40 seeds of a 250 s trolley rectangle (paper's AHRS errors, 10 Hz)
    the errors of the exact GLS of the lag on the simulator's noise model have the spread the bound
    gives (the bound's noise model is the simulator's): measured RMS error / bound 0.81 (bound
    18.9 ms; the same noise generator over 3000 seeds: 0.9996, batches of 200 0.85-1.12, seeds 0-199
    the lowest), band 0.65-1.35 (a bound 1.5 times too wide or narrow fails). The lag alone, all else
    known: within 1 % of it (0.998)."""
    from gins.sim.bounds import ahrs_lag_crb_s, ahrs_lag_gls_error_s

    err, crb = [], []
    for seed in range(40):
        lg = simulate("trolley-rect", duration=250, seed=seed, imu_rate=10, aiding_rate=10, clean=False)
        err.append(ahrs_lag_gls_error_s(lg))
        crb.append(ahrs_lag_crb_s(lg))
    ratio = np.sqrt(np.mean(np.square(err))) / np.mean(crb)
    assert 0.65 < ratio < 1.35, ratio
    assert 0.99 < ahrs_lag_crb_s(lg, nuisances=False) / crb[-1] <= 1.0


def test_lag_fit_converged_only_after_two_small_steps():
    """Trolley rectangle 600 s, the paper's errors, magnetometer 10 Hz (align_bench paper-10, seed 5): a
    lag step of 0.032 ms (0.008 std) at the 6th iteration was taken for convergence while the gyro
    bias still moved the lag by -2.2 and +1.1 ms: error +2.78 ms. With two small steps in a row
    required: +0.93 ms after 13 iterations. Tolerance 1.9 ms."""
    lg = simulate("trolley-rect", duration=600, seed=5, imu_rate=100, aiding_rate=10, clean=False)
    truth = json.loads(lg.meta["sim.true_offsets_s"])
    e = estimate_offsets(lg, given={"ahrs": truth["ahrs"], "gps": truth["gps"]})["mag"]
    assert abs(e.offset_s - truth["mag"]) < 0.0019, (e.offset_s - truth["mag"], e.std_s)
