"""Glider dive navigation on the bundled saw-tooth dive and small variants of it: surface fixes,
ocean current, smoother, gating recovery, declination, divergence. Figures measured with
``gins pipeline sample_logs/glider-sawtooth.mcap`` are in the README; tolerances here are about
twice those."""

from __future__ import annotations

import copy
import subprocess
import sys
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from gins import geomag, profile
from gins.align import align
from gins.io import read_log
from gins.nav import dives, fixes
from gins.nav.filters import CURRENT_RW, CURRENT_STD, TILT_MODEL_STD, Options, run_filter
from gins.report.metrics import local_origin, metrics, truth_errors
from gins.units import NS

ROOT = Path(__file__).resolve().parents[2]
GLIDER = ROOT / "sample_logs" / "glider-sawtooth.mcap"
TRUE_CURRENT = (0.05, 0.03)   # the bundled dive's (gins.sim.scenarios.GLIDER_CURRENT)


@pytest.fixture(scope="module")
def dive():
    lg = read_log(GLIDER)
    return align(lg, estimate=True).log


@pytest.fixture(scope="module")
def prof():
    return profile.load(ROOT / "calibration" / "estimated.toml")


@pytest.fixture(scope="module")
def smoothed(dive, prof):
    return run_filter(dive, prof, "ekf-rk4", Options(smooth=True))


def test_bundled_dive_acceptance(dive, smoothed):
    """Heading, underwater position and DAC against the simulator's truth (issue acceptance)."""
    nav = smoothed.nav
    err = truth_errors(nav, dive["truth"], local_origin(dive["gps"], nav))
    assert np.sqrt(np.mean(err["heading"] ** 2)) < 0.05            # measured 0.021 deg
    under = -nav["alt"].to_numpy() > 2.0
    e, n = err["east"].to_numpy()[under], err["north"].to_numpy()[under]
    assert np.sqrt(np.mean(e**2 + n**2)) < 3.0                      # measured 1.45 m
    inside = (np.abs(e) <= 3 * nav["lon_std"].to_numpy()[under]) & (np.abs(n) <= 3 * nav["lat_std"].to_numpy()[under])
    assert inside.mean() >= 0.9                                      # measured 1.00
    d = smoothed.dives
    assert len(d) == 1
    de, dn = d["dac_e"].iloc[0] - TRUE_CURRENT[0], d["dac_n"].iloc[0] - TRUE_CURRENT[1]
    assert abs(de) < 1e-3 and abs(dn) < 1e-3                         # measured 0.13, -0.42 mm/s
    assert abs(de) < 3 * d["dac_e_std"].iloc[0] and abs(dn) < 3 * d["dac_n_std"].iloc[0]
    # the std carries the 5% speed-scale prior (not estimated beside the angle of attack): not smaller,
    # and not wider than that explains
    assert d["dac_e_std"].iloc[0] < 0.012 and d["dac_n_std"].iloc[0] < 0.032      # measured 0.0057, 0.0157
    assert {"dive", "t_start", "t_end", "dac_e", "dac_n", "dac_e_std", "dac_n_std", "max_depth",
            "distance_through_water_m", "closure_e_m", "closure_n_m"} <= set(d.columns)
    assert {"current_e", "current_n", "current_e_std", "current_n_std", "aoa", "aoa_std"} <= set(nav.columns)
    # truth 0; measured 0.013 deg, +- 1.39 (0.05 from the depth rate, the rest the speed scale's 5%)
    assert abs(nav["aoa"].iloc[-1]) < 0.1 and 0.7 < nav["aoa_std"].iloc[-1] < 2.8
    assert smoothed.forward is not None and len(smoothed.forward) == len(nav)
    assert smoothed.meta["gps"] == "aid" and smoothed.meta["smoothed"]


def test_smoothing_improves_on_the_forward_pass(dive, smoothed):
    tr = dive["truth"]
    rms = {}
    for name, nav in (("fwd", smoothed.forward), ("smooth", smoothed.nav)):
        e = truth_errors(nav, tr, local_origin(dive["gps"], nav))
        rms[name] = np.sqrt(np.mean(e["east"] ** 2 + e["north"] ** 2))
    assert rms["smooth"] < 0.12 * rms["fwd"]                         # measured 1.39 m vs 24.1 m


def test_declination_from_the_log_place_not_the_profile(dive, smoothed, prof):
    assert abs(prof["mag"]["declination_deg"] + 11.36) < 0.01        # the bench site's, 2,800 km away
    ini = smoothed.meta["initial"]
    b = geomag.field_enu(ini["lat_deg"], ini["lon_deg"], 0.0, "2026-06-01")
    igrf = np.degrees(np.arctan2(b[0], b[1]))
    assert abs(smoothed.meta["declination_deg"] - igrf) < 0.05
    assert any("is not applied" in w for w in smoothed.warnings)
    forced = run_filter(dive, prof, "ekf-rk4", Options(declination_deg=3.0, use=("heading", "tilt", "depth")))
    assert forced.meta["declination_deg"] == 3.0


def _no_fix_current_std(dive, prof, allowance):
    r = run_filter(dive, prof, "ekf-rk4", Options(gps="reference", current=True, tilt_model_std=allowance))
    assert r.meta["gps"] == "reference"
    T = (dive["imu"]["t"].iloc[-1] - dive["imu"]["t"].iloc[0]) / NS
    expected = np.sqrt(CURRENT_STD**2 + CURRENT_RW**2 * T)
    return r.nav[["current_e_std", "current_n_std"]].iloc[-1].to_numpy() / expected


def test_no_fixes_current_keeps_its_prior(dive, prof):
    """Without fixes nothing tells the current from the velocity through the water, at ekf-rk4's
    default tilt allowance (``filters.TILT_MODEL_STD``, 0.03 m/s^2; measured: 0.996 and 1.000 of
    the prior after the hour)."""
    ratio = _no_fix_current_std(dive, prof, TILT_MODEL_STD["ekf-rk4"])
    assert np.all(np.abs(ratio - 1) < 0.02), ratio


def test_no_fixes_current_keeps_its_prior_with_the_estimated_allowance(dive, prof):
    """The same with the profile's own allowance (``[aiding.tilt_model_std_by_filter]``, 6.04e-4
    m/s^2 from the trolley; measured: 1.000 and 0.996 of the prior after the hour). Before the tilt
    took the Coriolis acceleration of the whole ground velocity and turned its window with the
    body's rate against the navigation frame (``tilt.innovation``) this was 0.55 / 0.91, the
    estimate -0.13 / -0.49 m/s for a truth of 0.05 / 0.03."""
    ratio = _no_fix_current_std(dive, prof, None)
    assert np.all(np.abs(ratio - 1) < 0.02), ratio


TIGHT = 5e-4   # m/s^2: the compensated tilt allowance that puts the trolley's tilt NIS in its band


def test_no_fixes_current_keeps_its_prior_with_a_tight_tilt_allowance(dive, prof):
    """Without fixes, at the tight tilt allowance, on the bundled dive and two more seeds of its
    command: the current stays unobservable (its std its prior's, 0.299-0.300 of 0.300 m/s) and its
    error stays inside it (error / std 0.08-0.13: the estimate stays near 0). The tilt's Coriolis
    acceleration of the water-relative motion only (no H in the velocity, so the INS velocity
    error's own Coriolis coupling told it) had made it observable: std 0.162 / 0.272, and the
    window's turn to its stamp with the raw rate (a bias of 1.5e-4 m/s^2 of one sign) then read as
    current: north errors -0.54 to +0.30 m/s, error / std RMS 0.69 east, 1.39 north. (With the
    ground velocity's Coriolis in, this test passes without the turn's correction too: the
    current's error moves by 0.02 m/s at most; ``test_measurements`` guards the turn.)"""
    from gins.sim import simulate

    ratios = []
    for lg in (dive, *(align(simulate("glider-sawtooth", duration=3600, imu_rate=10, aiding_rate=1, seed=seed),
                             estimate=True).log for seed in (6, 7))):
        r = run_filter(lg, prof, "ekf-rk4", Options(gps="reference", current=True, tilt_model_std=TIGHT))
        T = (lg["imu"]["t"].iloc[-1] - lg["imu"]["t"].iloc[0]) / NS
        expected = np.sqrt(CURRENT_STD**2 + CURRENT_RW**2 * T)
        last = r.nav.iloc[-1]
        sd = last[["current_e_std", "current_n_std"]].to_numpy(dtype=float)
        err = last[["current_e", "current_n"]].to_numpy(dtype=float) - np.array(TRUE_CURRENT)
        assert np.all(np.abs(sd / expected - 1) < 0.02), sd
        ratios.append(err / sd)
    assert np.sqrt(np.mean(np.square(ratios))) < 0.25, ratios   # measured 0.11


def test_gating_recovery_readmits_a_shifted_depth_sensor(dive, prof):
    """Depth 20 m off from t = 1200 s: rejected, then the position covariance is inflated and the
    sensor re-admitted; the solution follows the (shifted) sensor afterwards."""
    lg = dive.__class__(streams=dict(dive.streams), meta=dict(dive.meta), stream_meta=dict(dive.stream_meta))
    dp = lg["depth"].copy()
    late = dp["t"] > dp["t"].iloc[0] + 1200 * NS
    dp.loc[late, "depth"] += 20.0
    lg.streams["depth"] = dp
    r = run_filter(lg, prof, "ekf-rk4", Options(gps="reference"))
    assert r.counts["depth"]["recoveries"] >= 1
    assert any("re-admitted" in w for w in r.warnings)
    assert r.meta["recoveries"]["depth"]["first_t_s"] > 1200
    # only what the depth sensor sees is widened: the horizontal std stays small (measured 1.6 m max)
    assert r.nav["lat_std"].max() < 3.0 and r.nav["lon_std"].max() < 3.0
    tail = r.nav["t"] > r.nav["t"].iloc[-1] - 600 * NS
    expected = -np.interp(r.nav["t"][tail], dp["t"], dp["depth"])
    assert np.abs(r.nav["alt"][tail] - expected).max() < 1.0


def test_kf_rk4_divergence_is_reported_not_scored(dive, prof, smoothed):
    r = run_filter(dive, prof, "kf-rk4", Options(smooth=True))
    # measured 480 s (1320 s before the tilt's ground-velocity Coriolis and window turn; 540 s with
    # the Coriolis's H_VEL left out, 960 s with it for s_b alone; 351 s while a recovery inflated
    # every state its sensor touches): a threshold event, the window wide
    assert r.meta["diverged"] and 150 < r.meta["diverged_at_s"] < 2640
    nav = r.nav.copy()
    nav.attrs["gins"] = {"meta": r.meta, "dives": r.dives}
    good = smoothed.nav.copy()
    good.attrs["gins"] = {"meta": smoothed.meta, "dives": smoothed.dives}
    m, _ = metrics({"ekf-rk4": good, "kf-rk4": nav}, dive)
    assert m["filters"]["kf-rk4"]["diverged"] is True
    assert "vs_truth" not in m["filters"]["kf-rk4"] and "vs_gps" not in m["filters"]["kf-rk4"]
    from gins.report.render import TRUTH_ROWS, terminal_table

    table = terminal_table(m, "t", TRUTH_ROWS)
    assert "diverged at t =" in table and "e+0" not in table
    d = r.dives.iloc[0]                                    # the dive ends after the divergence
    assert np.isnan([d["dac_e"], d["dac_n"], d["dac_e_std"], d["closure_e_m"]]).all()


def test_forward_dac_is_the_current_once_the_surfacing_fix_is_in(dive, prof, smoothed):
    """Without the smoother the DAC is the forward current after the surfacing fix (the mean of the
    forward current over the dive, which has not seen that fix, was 1.3 cm/s off, 2.7 sigma with a
    hold-out)."""
    r = run_filter(dive, prof, "ekf-rk4", Options())
    d, s = r.dives.iloc[0], smoothed.dives.iloc[0]
    assert abs(d["dac_e"] - TRUE_CURRENT[0]) < 5e-3 and abs(d["dac_n"] - TRUE_CURRENT[1]) < 1e-3  # -2.7, -0.2 mm/s
    assert abs(d["dac_e"] - s["dac_e"]) < 5e-3 and abs(d["dac_n"] - s["dac_n"]) < 1e-3


def test_without_depth_the_flight_constants_are_not_estimated(dive, prof):
    """No depth: the vertical is free, and a speed scale fed by it ran away (-58% +- 1.4%, the
    altitude 118 m off against a 4 m std). Now neither the scale nor the angle of attack is
    estimated, the user is told, and their uncertainty goes into the current's."""
    lg = copy.copy(dive)
    lg.streams = {k: v for k, v in dive.streams.items() if k != "depth"}
    r = run_filter(lg, prof, "ekf-rk4", Options())
    assert "SPEED_SCALE" not in r.meta["blocks"] and "AOA" not in r.meta["blocks"] and "CURRENT" in r.meta["blocks"]
    assert any("no usable depth" in w for w in r.warnings)
    assert r.meta["consider"]["speed_scale_std"] > 0 and r.meta["consider"]["aoa_std_deg"] > 0


def test_gps_auto_mode():
    t = np.arange(0, 300) * NS
    assert not fixes.in_bursts(t)                                     # a trolley's continuous fixes
    assert fixes.in_bursts(np.concatenate([t, t + 3000 * NS]))        # two surfacings
    trolley = align(read_log(ROOT / "sample_logs" / "trolley-rect.mcap"), estimate=True).log
    r = run_filter(trolley, profile.load(ROOT / "calibration" / "estimated.toml"), "ekf-rk4")
    assert r.meta["gps"] == "reference" and r.counts["gps"]["total"] == 0
    assert "current_e" not in r.nav.columns


def test_holdout_fixes_are_withheld_and_scored(dive, prof):
    t_last = (dive["gps"]["t"].iloc[-1] - dive.t0()) / NS
    r = run_filter(dive, prof, "ekf-rk4", Options(smooth=True, holdout=((t_last - 200, t_last + 1),)))
    used = r.counts["gps"]["total"]
    assert used < len(dive["gps"]) - 150
    nav = r.nav.copy()
    nav.attrs["gins"] = {"meta": r.meta, "dives": r.dives}
    m, _ = metrics({"ekf-rk4": nav}, dive)
    ho = m["filters"]["ekf-rk4"]["vs_holdout_gps"]
    assert ho["east"]["n"] >= 150 and max(ho["east"]["rmse"], ho["north"]["rmse"]) < 6.0   # measured 1.3, 2.9 m


def test_segmentation_of_dives():
    t = np.arange(0, 10000) * NS
    depth = np.where((t > 1000 * NS) & (t < 4000 * NS), 100.0, 0.0) + np.where((t > 6000 * NS) & (t < 9000 * NS),
                                                                                 50.0, 0.0)
    fx = np.array([500, 900, 4100, 4200, 5900, 9500]) * NS
    dv = dives.segment(t, depth, fx)
    assert [(d.t_start // NS, d.t_end // NS, d.max_depth) for d in dv] == [(900, 4100, 100.0), (5900, 9500, 50.0)]
    # a 30 s spell near the surface does not end a dive
    depth2 = depth.copy()
    depth2[2000:2030] = 1.0
    assert len(dives.segment(t, depth2, fx)) == 2


def test_process_cli_writes_smoothed_forward_and_dives(tmp_path):
    out = tmp_path / "nav"
    r = subprocess.run([sys.executable, "-m", "gins.cli.main", "process", str(GLIDER), "-p",
                        str(ROOT / "calibration" / "estimated.toml"), "-o", str(out), "--smooth"],
                       capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    for f in ("nav.parquet", "forward.parquet", "dives.parquet"):
        assert (out / f).is_file()
    d = pd.read_parquet(out / "dives.parquet")
    assert len(d) == 1 and "dive 1: DAC east" in r.stdout


def test_a_gauss_markov_time_shorter_than_the_filter_step_is_white_noise(dive, prof):
    """An Allan fit can return T = 0.09 s (weak bias instability): stiff for the covariance RK4, it
    made the filter run to NaN; folded into the white noise it gives the same solution as a slow T."""
    import copy

    fast = copy.deepcopy(prof)
    fast["imu"]["accel"]["T"] = [fast["imu"]["accel"]["T"][0], 0.088, fast["imu"]["accel"]["T"][2]]
    fast["imu"]["accel"]["K1"] = [fast["imu"]["accel"]["K1"][0], 1.2e-4, fast["imu"]["accel"]["K1"][2]]
    r = run_filter(dive, fast, "ekf-rk4", Options(use=("heading", "tilt", "depth", "dr_velocity", "gps")))
    assert any("treated as white noise" in w for w in r.warnings)
    assert not r.meta["diverged"] and np.isfinite(r.nav[["lat", "lon", "heading"]].to_numpy()).all()
    err = truth_errors(r.nav, dive["truth"], local_origin(dive["gps"], r.nav))
    assert np.sqrt(np.mean(err["heading"] ** 2)) < 0.08   # measured 0.035 deg (forward)


@pytest.fixture(scope="module")
def fast_log_dive():
    """A dive like the held-out mission's: current 0.10/0.05 m/s, angle of attack 2.5 deg and a speed
    log 4% high, which the default profile (no [flight] aoa_deg) knows nothing about."""
    from gins.sim.simulate import simulate
    lg = simulate("glider-sawtooth", duration=3600.0, seed=1, current=(0.10, 0.05), aoa_deg=2.5,
                  speed_scale=1.04, clean=False)
    return align(lg, estimate=True).log


def test_unestimated_speed_scale_widens_the_dac_std(fast_log_dive, prof):
    """The filter estimates the angle of attack, not the speed scale (they trade off along the
    vertical): the log's 4% scale error biases the DAC by about 4% of the water velocity, and the
    reported DAC std must say so (a consider term; before it: errors of 0.4-1.2 cm/s at a reported
    std of 0.05 cm/s, 10-30 sigma)."""
    r = run_filter(fast_log_dive, prof, "ekf-rk4", Options(smooth=True))
    assert "SPEED_SCALE" not in r.meta["blocks"] and "AOA" in r.meta["blocks"]
    d = r.dives.iloc[0]
    z = np.array([(d["dac_e"] - 0.10) / d["dac_e_std"], (d["dac_n"] - 0.05) / d["dac_n_std"]])
    assert (np.abs(z) < 1.5).all(), z                  # measured z = -0.72, -0.74
    assert np.abs(z).max() > 0.36, z                   # a std that covers by being huge fails
    nav = r.nav                                        # the smoothed current's std and the angle's too
    inside = (np.abs(nav["current_e"] - 0.10) < 3 * nav["current_e_std"]) & \
        (np.abs(nav["current_n"] - 0.05) < 3 * nav["current_n_std"])
    assert inside.mean() > 0.9                         # measured 1.00 (0 % before)
    assert abs(2.5 - nav["aoa"].iloc[-1]) < 2 * nav["aoa_std"].iloc[-1]   # 1.37 +- 1.47 for 2.5 (23 sigma before)
