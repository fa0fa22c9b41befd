"""Allan variance: reference values, allantools agreement, the fit's intervals, refusals."""

from __future__ import annotations

import json

import numpy as np
import pandas as pd
import pytest
from scipy.stats import binom

from gins import profile
from gins.calib import allan
from gins.io import Log, write_log
from gins.sim import simulate
from gins.sim.defaults import SIM_TRUTH


def nbs14_1000():
    n = [1234567890]
    for _ in range(999):
        n.append(16807 * n[-1] % 2147483647)
    return np.array(n, dtype=float) / 2147483647


def test_nist_sp1065_reference_values():
    y = nbs14_1000()
    ad = np.sqrt(allan.oavar(y, 1.0, np.array([1, 10, 100])))
    assert np.allclose(ad, [2.922319e-1, 9.159953e-2, 3.241343e-2], rtol=0, atol=5e-7)


def test_numpy_path_equals_kernel(monkeypatch):
    rng = np.random.default_rng(1)
    y = rng.standard_normal((5000, 3))
    ms = allan.cluster_sizes(len(y))
    a = allan.oavar(y, 0.1, ms)
    monkeypatch.setattr(allan, "HAVE_NUMBA", False)
    b = allan.oavar(y, 0.1, ms)
    assert np.allclose(a, b, rtol=1e-12)


def test_agrees_with_allantools():
    allantools = pytest.importorskip("allantools")
    rng = np.random.default_rng(2)
    y = rng.standard_normal(200_000) * 1e-3 + 5.0 + np.cumsum(rng.standard_normal(200_000)) * 1e-6
    ms = allan.cluster_sizes(len(y))
    ours = np.sqrt(allan.oavar(y, 0.01, ms))
    _, theirs, _, _ = allantools.oadev(y, rate=100.0, data_type="freq", taus=ms * 0.01)
    assert np.max(np.abs(ours / theirs - 1)) < 1e-9


def test_model_avar_limits():
    # white noise alone: AVAR = K3^2/tau; GM: peak of ADEV at tau = 1.89 T, 0.617 sigma
    tau = np.logspace(-1, 4, 2000)
    T, K1 = 50.0, 1e-3
    adev = np.sqrt(allan.model_avar(tau, K1, 0.0, 0.0, T))
    i = np.argmax(adev)
    assert abs(tau[i] / T - 1.89) < 0.02 and abs(adev[i] / (K1 / np.sqrt(2 * T)) - 0.617) < 0.003
    assert np.allclose(allan.model_avar(tau, 0, 0, 2e-4, T), 4e-8 / tau)


def test_model_matches_simulated_gm_exactly():
    """The AVAR formula against a long simulated Gauss-Markov sequence (independent generator)."""
    from gins.sim.sensors import gauss_markov

    rng = np.random.default_rng(3)
    T, sigma, tau0 = 5.0, 1.0, 0.1
    x = gauss_markov(2_000_000, tau0, T, sigma, rng)
    # from m = 10 on: at tau = tau0 point samples of a continuous process are not the
    # tau-averages the formula assumes
    ms = np.array([10, 50, 100, 500])
    est = allan.oavar(x, tau0, ms)
    mod = allan.model_avar(ms * tau0, sigma * np.sqrt(2 * T), 0, 0, T)
    assert np.all(np.abs(est / mod - 1) < 0.05)


def _fit_log(seed: int, duration: float):
    lg = simulate("static-bench", duration=duration, seed=seed, clean=False, truth_rate=1)
    cols = [f"{s}_{a}" for s in ("gyro", "accel") for a in "xyz"]
    y = lg["imu"][cols].to_numpy()
    ms = allan.cluster_sizes(len(y))
    av = allan.oavar(y, 0.01, ms)
    return [allan.fit_axis(ms * 0.01, av[:, j], len(y), 0.01) for j in range(6)]


def test_fitted_constants_inside_their_intervals_over_seeds():
    """95% intervals: over 4 seeds x 6 axes x 4 constants the misses are as a 95% level implies."""
    misses, n = 0, 0
    for seed in (21, 22, 23, 24):
        fits = _fit_log(seed, 3600.0)
        for j, f in enumerate(fits):
            p = SIM_TRUTH["imu"]["gyro" if j < 3 else "accel"]
            for k in ("K1", "K2", "K3", "T"):
                n += 1
                misses += not (f.ci[k][0] <= p[k][j % 3] <= f.ci[k][1])
            # white noise is always well determined
            assert abs(f.K3 / p["K3"][j % 3] - 1) < 0.01
    # more misses than this has a probability below 0.1% at a true 95% coverage
    assert misses <= binom.ppf(0.999, n, 0.05), f"{misses} of {n} constants outside their 95% intervals"


def _static_log(n=200_000, rate=100.0, seed=0):
    rng = np.random.default_rng(seed)
    t = 1_700_000_000 * 10**9 + (np.arange(n) * (1e9 / rate)).astype(np.int64)
    cols = {f"gyro_{a}": rng.standard_normal(n) * 1e-3 for a in "xyz"}
    cols.update({f"accel_{a}": rng.standard_normal(n) * 1e-2 + g for a, g in zip("xyz", (0, 0, 9.8), strict=True)})
    lg = Log(source="bench")
    lg.add("imu", pd.DataFrame({"t": t, **cols}))
    return lg


def test_cli_end_to_end_json_and_merge(tmp_path, run):
    log_path = tmp_path / "bench.mcap"
    write_log(_static_log(), log_path)
    out = tmp_path / "prof.toml"
    profile.save({"meta": {"name": "mine"}, "mag": {"hard_iron_T": [1e-6, 0, 0]}}, out)
    code, stdout, err = run("calibrate", "allan", log_path, "-o", out, "--json", "--plot", tmp_path / "a.png")
    assert code == 0, err
    d = json.loads(stdout)
    assert set(d["gyro"]) == {"x", "y", "z"} and set(d["accel"]) == {"x", "y", "z"}
    gx = d["gyro"]["x"]
    assert set(gx) >= {"K1", "K2", "K3", "T", "ci", "ieee952"} and len(gx["ci"]["K3"]) == 2
    assert abs(gx["K3"] / (1e-3 * np.sqrt(0.01)) - 1) < 0.02   # white: sigma*sqrt(tau0)
    assert abs(d["sample_rate_hz"] - 100) < 1e-9 and abs(d["duration_s"] - 1999.99) < 0.01
    prof = profile.load(out)
    assert prof["mag"]["hard_iron_T"] == [1e-6, 0, 0] and prof["meta"]["name"] == "mine"
    assert len(prof["imu"]["gyro"]["K3"]) == 3 and prof["provenance"]["allan"]["input_sha256"]
    assert (tmp_path / "a.png").stat().st_size > 10_000


def test_refusals(tmp_path, run):
    out = tmp_path / "p.toml"
    # gaps
    lg = _static_log()
    df = lg["imu"]
    lg.add("imu", df.drop(index=range(1000, 1500)))
    write_log(lg, tmp_path / "gap.mcap")
    code, _, err = run("calibrate", "allan", tmp_path / "gap.mcap", "-o", out)
    assert code == 2 and "gaps" in err and "gap.mcap" in err
    code, _, err = run("calibrate", "allan", tmp_path / "gap.mcap", "-o", out, "--segment", "longest")
    assert code == 0, err
    # duplicates
    lg = _static_log()
    df = lg["imu"]
    lg.add("imu", pd.concat([df.iloc[:10], df.iloc[9:]]).reset_index(drop=True))
    write_log(lg, tmp_path / "dup.mcap")
    code, _, err = run("calibrate", "allan", tmp_path / "dup.mcap", "-o", out)
    assert code == 2 and "duplicate" in err
    # moved: a 20 deg turn about z in 5 s halfway
    lg = _static_log()
    df = lg["imu"].copy()
    df.loc[100_000:100_500, "gyro_z"] += np.radians(20) / 5
    lg.add("imu", df)
    write_log(lg, tmp_path / "moved.mcap")
    code, _, err = run("calibrate", "allan", tmp_path / "moved.mcap", "-o", out)
    assert code == 2 and "not static" in err
    # too short
    write_log(_static_log(n=60_000), tmp_path / "short.mcap")
    code, _, err = run("calibrate", "allan", tmp_path / "short.mcap", "-o", out)
    assert code == 2 and "at least" in err
    # NaN
    lg = _static_log()
    df = lg["imu"].copy()
    df.loc[5, "gyro_x"] = np.nan
    lg.add("imu", df)
    write_log(lg, tmp_path / "nan.mcap")
    code, _, err = run("calibrate", "allan", tmp_path / "nan.mcap", "-o", out)
    assert code == 2 and "NaN" in err
    # no imu stream
    lg2 = Log()
    lg2.add("mag", pd.DataFrame({"t": np.arange(10, dtype=np.int64), "mag_x": 0.0, "mag_y": 0.0, "mag_z": 0.0}))
    write_log(lg2, tmp_path / "mag.mcap")
    code, _, err = run("calibrate", "allan", tmp_path / "mag.mcap", "-o", out)
    assert code == 2 and "imu" in err
    # the input is never the output
    code, _, err = run("calibrate", "allan", tmp_path / "gap.mcap", "-o", tmp_path / "gap.mcap")
    assert code == 2 and "overwrite" in err
