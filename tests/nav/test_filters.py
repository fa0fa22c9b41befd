"""The three filters end to end: bounded on the trolley logs, consistent, robust to bad input."""

from __future__ import annotations

import copy
import json
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from scipy.spatial.transform import Rotation
from scipy.stats import chi2

from gins import earth, frames
from gins.align import align
from gins.errors import InputError
from gins.io import read_log, write_log
from gins.nav.filters import Options, run_filter
from gins.sim import simulate
from gins.sim.defaults import SIM_TRUTH

ROOT = Path(__file__).resolve().parents[2]


def _errors(nav, tr):
    idx = np.searchsorted(tr["t"].to_numpy(), nav["t"].to_numpy())
    idx = np.clip(idx, 0, len(tr) - 1)
    e = np.zeros((len(nav), 9))
    e[:, 0:3] = earth.lla_difference_enu(np.radians(nav.lat), np.radians(nav.lon), nav.alt,
                                         np.radians(tr.lat.to_numpy()[idx]), np.radians(tr.lon.to_numpy()[idx]),
                                         tr.alt.to_numpy()[idx])
    e[:, 3:6] = nav[["v_e", "v_n", "v_u"]].to_numpy() - tr[["v_e", "v_n", "v_u"]].to_numpy()[idx]
    Ce = frames.euler_to_dcm(*(np.radians(nav[c].to_numpy()) for c in ("heading", "pitch", "roll")))
    Ct = frames.euler_to_dcm(*(np.radians(tr[c].to_numpy()[idx]) for c in ("heading", "pitch", "roll")))
    e[:, 6:9] = -Rotation.from_matrix(Ce @ np.transpose(Ct, (0, 2, 1))).as_rotvec()
    return e


# (horizontal RMS [m], largest attitude RMS [deg]) against the truth: twice what was measured
# (line: ekf-rk4 0.30 m / 0.060 deg, ekf 6.51 / 0.092, kf-rk4 6.13 / 0.240; rectangle: ekf-rk4
# 0.32 / 0.075, ekf 3.45 / 1.62, kf-rk4 0.30 / 0.098). The first-order ekf's DR velocity is
# rejected and recovered 15 times on the line: since the recovery inflates the covariance along
# what the measurement sees (not every touched state's), it went 1.92 -> 6.51 m there, 3.65 -> 3.45 m
# on the rectangle.
BOUNDS = {"trolley-line": {"ekf-rk4": (0.6, 0.12), "ekf": (13.0, 0.19), "kf-rk4": (12.3, 0.48)},
          "trolley-rect": {"ekf-rk4": (0.65, 0.15), "ekf": (6.9, 3.3), "kf-rk4": (0.6, 0.2)}}


@pytest.mark.parametrize("name", ["trolley-line", "trolley-rect"])
def test_three_filters_bounded_on_sample_logs(name):
    lg = read_log(ROOT / "sample_logs" / f"{name}.mcap")
    al = align(lg, estimate=True).log
    for filt in ("ekf-rk4", "ekf", "kf-rk4"):
        res = run_filter(al, SIM_TRUTH, filt)
        nav = res.nav
        assert len(nav) == len(lg["imu"]) and np.isfinite(nav[["lat", "lon", "heading"]].to_numpy()).all()
        e = _errors(nav, lg["truth"])
        rms = np.sqrt(np.mean(e**2, axis=0))
        print(f"{name} {filt}: E {rms[0]:.2f} m, N {rms[1]:.2f} m, heading {np.degrees(rms[8]):.3f} deg, "
              f"tilt {np.degrees(rms[6]):.3f}/{np.degrees(rms[7]):.3f} deg")
        horizontal, attitude = BOUNDS[name][filt]
        assert np.hypot(rms[0], rms[1]) < horizontal and np.degrees(rms[6:9]).max() < attitude


def _turn_on_drawn(seed: int) -> dict:
    """SIM_TRUTH with the turn-on biases drawn from the filter's prior (``bias_init_std``): a
    consistency test needs truths distributed as the filter believes (SIM_TRUTH's own
    ``bias_init`` is one fixed draw, the same for every seed)."""
    prof = copy.deepcopy(SIM_TRUTH)
    rng = np.random.default_rng(seed + 1000)
    for k in ("gyro", "accel"):
        sec = prof["imu"][k]
        sec["bias_init"] = list(rng.standard_normal(3) * np.array(sec["bias_init_std"]))
    return prof


def test_nees_consistency_over_20_seeds():
    """Time-averaged NEES of ekf-rk4 (9 navigation states) inside the two-sided 95% band of 20 runs,
    and what the curvature noise (engine.interpolation_noise) buys at the trolley's 1 Hz: without
    it the filter is over-confident in attitude in the turns."""
    seeds = range(300, 320)
    means = {True: [], False: []}
    for seed in seeds:
        lg = simulate("trolley-rect", seed=seed, profile=_turn_on_drawn(seed))
        al = align(lg, offsets=json.loads(lg.meta["sim.true_offsets_s"])).log
        for curvature in (True, False):
            res = run_filter(al, SIM_TRUTH, "ekf-rk4", Options(keep_cov=True, curvature_noise=curvature))
            e = _errors(res.nav, al["truth"])
            nees = np.einsum("ni,nij,nj->n", e, np.linalg.inv(res.covariances), e)
            means[curvature].append(nees[10:])
    n = len(seeds)
    lo, hi = chi2.ppf([0.025, 0.975], 9 * n) / n
    avg, avg_off = float(np.mean(means[True])), float(np.mean(means[False]))
    print(f"NEES {avg:.2f}, without the curvature noise {avg_off:.2f}, band [{lo:.2f}, {hi:.2f}]")
    # measured 8.42 and 14.29 (attitude alone 3.20 and 8.76 for 3 dof); band [7.24, 10.95]
    assert lo <= avg <= hi, f"time-averaged NEES {avg:.2f} outside [{lo:.2f}, {hi:.2f}]"
    assert avg_off > hi


def test_21_states_and_substeps():
    lg = simulate("trolley-rect", seed=8)
    al = align(lg, offsets=json.loads(lg.meta["sim.true_offsets_s"])).log
    r15 = run_filter(al, SIM_TRUTH, "ekf-rk4")
    r21 = run_filter(al, SIM_TRUTH, "ekf-rk4", Options(states=21, substeps=4))
    for r in (r15, r21):
        e = _errors(r.nav, al["truth"])
        assert np.degrees(np.sqrt(np.mean(e[:, 8] ** 2))) < 0.5
    assert {"ba_x", "bg_z", "bg_z_std", "nis_heading", "accepted_heading"} <= set(r21.nav.columns)


def test_bad_input():
    lg = simulate("trolley-rect", duration=120, seed=1)
    al = align(lg).log
    bad = al.streams.copy()
    # NaN and out-of-range IMU samples: skipped and counted
    imu = al["imu"].copy()
    imu.loc[10:14, "gyro_x"] = np.nan
    imu.loc[20, "accel_z"] = 1e6
    al.add("imu", imu)
    res = run_filter(al, SIM_TRUTH)
    assert any("6 IMU samples" in w for w in res.warnings)
    # a gap in the IMU: propagated across and said
    al.add("imu", imu.drop(index=range(50, 60)).dropna())
    res = run_filter(al, SIM_TRUTH)
    assert any("gap" in w for w in res.warnings) and np.isfinite(res.nav["lat"]).all()
    # no initial position
    al.streams = {k: v for k, v in bad.items() if k != "gps"}
    with pytest.raises(InputError, match="init-lat"):
        run_filter(al, SIM_TRUTH)
    assert np.isfinite(run_filter(al, SIM_TRUTH, opts=Options(init_lat=45.78, init_lon=126.68)).nav["lat"]).all()
    # ... but a home position in the log's metadata (gins import ulog records PX4's) is one
    al.meta.update(home_lat="45.5", home_lon="126.25")
    nav = run_filter(al, SIM_TRUTH).nav
    assert nav["lat"].iloc[0] == pytest.approx(45.5, abs=1e-4) and nav["lon"].iloc[0] == pytest.approx(126.25, abs=1e-4)
    al.meta.update(home_lat="nan")
    with pytest.raises(InputError, match="init-lat"):
        run_filter(al, SIM_TRUTH)
    del al.meta["home_lat"], al.meta["home_lon"]
    # missing streams
    al.streams = {"imu": bad["imu"], "gps": bad["gps"]}
    with pytest.raises(InputError, match="mag"):
        run_filter(al, SIM_TRUTH)
    with pytest.raises(InputError, match="imu"):
        al.streams = {"mag": bad["mag"]}
        run_filter(al, SIM_TRUTH)
    with pytest.raises(InputError):
        run_filter(align(lg).log, {"meta": {}})  # a profile without noise constants


def test_cli_process(tmp_path, run):
    lg = simulate("trolley-line", duration=150, seed=2)
    write_log(lg, tmp_path / "raw.mcap")
    code, out, err = run("align", tmp_path / "raw.mcap", "-o", tmp_path / "al", "--estimate-offsets")
    assert code == 0, err
    prof = ROOT / "calibration" / "sim-truth.toml"
    code, out, err = run("process", tmp_path / "al", "-p", prof, "-o", tmp_path / "nav", "--filter", "all",
                         "--mcap", tmp_path / "nav.mcap", "--json")
    assert code == 0, err
    d = json.loads(out)
    assert set(d) == {"ekf-rk4", "ekf", "kf-rk4"}
    for f in d:
        nav = pd.read_parquet(tmp_path / "nav" / f / "nav.parquet")
        need = {"t", "lat", "lon", "alt", "v_e", "v_n", "v_u", "heading", "pitch", "roll", "lat_std", "lon_std",
                "alt_std", "v_e_std", "heading_std", "pitch_std", "roll_std", "ba_x", "bg_x", "nis_heading",
                "accepted_dr_velocity"}
        assert need <= set(nav.columns) and nav["t"].dtype == np.int64
        m = read_log(tmp_path / f"nav-{f}.mcap")
        assert {"nav", "nav_fix", "nav_odom"} <= set(m.streams)
        assert m.stream_meta["nav_fix"]["topic"] == "/nav/fix" and m.stream_meta["nav_odom"]["topic"] == "/nav/odom"
    # a log not aligned yet is aligned with the defaults first
    code, out, err = run("process", tmp_path / "raw.mcap", "-p", prof, "-o", tmp_path / "nav2")
    assert code == 0, err
    assert (tmp_path / "nav2" / "nav.parquet").is_file()
    code, _, err = run("process", tmp_path / "raw.mcap", "-p", tmp_path / "none.toml", "-o", tmp_path / "n3")
    assert code == 2 and "none.toml" in err
    code, _, err = run("process", tmp_path / "raw.mcap", "-p", prof, "-o", tmp_path / "raw.mcap")
    assert code == 2 and "overwrite" in err
