"""Alignment: cleaning, offsets against known simulated delays, resampling, CLI, real Slocum clocks."""

from __future__ import annotations

import json

import numpy as np
import pandas as pd
import pytest

from gins.align import align
from gins.align.clean import clean_stream
from gins.align.offsets import two_clock_offset
from gins.align.resample import resample, slerp, tag_epochs
from gins.io import read_log, write_log
from gins.sim import simulate


@pytest.mark.parametrize(("scenario", "seed"), [("trolley-rect", 1), ("trolley-rect", 2), ("mag-glider", 3)])
def test_offsets_recovered(scenario, seed):
    """AHRS 0.35 s late, magnetometer 0.12 s early: within one IMU sample, and inside the reported band."""
    lg = simulate(scenario, seed=seed)
    truth = json.loads(lg.meta["sim.true_offsets_s"])
    dt_imu = 1.0 / float(lg.meta["sim.imu_rate_hz"])
    r = align(lg, estimate=True)
    for name in ("ahrs", "mag"):
        est, std = r.summary["offsets_s"][name], r.summary["offset_std_s"][name]
        assert abs(est - truth[name]) < dt_imu, (name, est, truth[name])
        assert abs(est - truth[name]) < 3 * std, (name, est, std, truth[name])
    # applied: the aligned AHRS stamps are the true sample times (within the estimate's error)
    ah = r.log["ahrs"]
    t_true = lg["ahrs"]["t"].to_numpy() - int(0.35e9)
    assert np.abs(ah["t"].to_numpy() - t_true).max() < 0.05e9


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
    assert code == 0, err and "ahrs" in out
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


def test_depth_offset_from_vertical_motion():
    """Depth stamped 0.8 s late on a glider: the depth rate against speed x IMU pitch finds it."""
    lg = simulate("glider-sawtooth", duration=7200, seed=4,
                  clock_delays={"ahrs": 0.35, "mag": -0.12, "gps": 0.2, "depth": 0.8})
    r = align(lg, estimate=True)
    est, std = r.summary["offsets_s"]["depth"], r.summary["offset_std_s"]["depth"]
    assert abs(est + 0.8) < 3 * std and std < 1.0, (est, std)
    assert "vertical motion" in r.summary["offset_methods"]["depth"]
