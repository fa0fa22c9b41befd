"""Allan variance: reference values, allantools agreement, the fit's intervals, refusals."""

from __future__ import annotations

import json

import numpy as np
import pandas as pd
import pytest
from scipy.stats import binom

from gins import profile
from gins.calib import allan, allan_model
from gins.calib.allan_solver import FastProfile
from gins.io import Log, write_log
from gins.sim import simulate
from gins.sim.defaults import SIM_TRUTH
from tests.calib.allan_reference import ScipyProfile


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
    adev = np.sqrt(allan_model.model_avar(tau, K1, 0.0, 0.0, T))
    i = np.argmax(adev)
    assert abs(tau[i] / T - 1.89) < 0.02 and abs(adev[i] / (K1 / np.sqrt(2 * T)) - 0.617) < 0.003
    assert np.allclose(allan_model.model_avar(tau, 0, 0, 2e-4, T), 4e-8 / tau)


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
    mod = allan_model.model_avar(ms * tau0, sigma * np.sqrt(2 * T), 0, 0, T)
    assert np.all(np.abs(est / mod - 1) < 0.05)


def test_gm_shape_full_precision():
    """g(tau; T) against 60-digit decimal arithmetic, over tau/T from 1e-9 to 1e3."""
    from decimal import Decimal, getcontext

    getcontext().prec = 60

    def exact(tau, T):
        x = Decimal(tau) / Decimal(T)
        return float((1 - (3 - 4 * (-x).exp() + (-2 * x).exp()) / (2 * x)) / Decimal(tau))

    x = np.logspace(-9, 3, 300)
    T = 0.01 / x
    ours = allan_model.gm_shape(np.full_like(x, 0.01), T)
    ref = np.array([exact(0.01, Ti) for Ti in T])
    assert np.max(np.abs(ours / ref - 1)) < 3e-13   # measured 1.2e-13
    assert abs(allan_model.gm_shape(0.01, 2e4) / exact(0.01, 2e4) - 1) < 1e-12   # the issue's case: was -2.5e-8
    # its derivative in ln T, against central differences of the (now exact) g
    tau = np.logspace(-2, 4, 40)
    for T in (0.05, 3.0, 100.0, 2e4):
        h = 1e-5
        fd = (allan_model.gm_shape(tau, T * np.exp(h)) - allan_model.gm_shape(tau, T * np.exp(-h))) / (2 * h)
        an = allan_model.gm_shape_dlnT(tau, T)
        assert np.max(np.abs(an - fd) / np.abs(an)) < 1e-6   # measured <= 5e-7 (the differences' error)


def test_simulator_uses_the_same_model():
    from gins.sim import sensors

    tau = np.logspace(-2, 4, 30)
    assert np.array_equal(sensors.allan_variance_model(tau, 20.0, 1e-3, 1e-5, 1e-4),
                          allan_model.model_avar(tau, 1e-3, 1e-5, 1e-4, 20.0))


def test_log_bias_against_chi2_sampling():
    rng = np.random.default_rng(5)
    for nu, issue in ((3.0, -0.37), (10.0, -0.10)):
        draws = np.log(rng.chisquare(nu, 400_000) / nu)
        assert abs(allan.log_bias(nu) - draws.mean()) < 4 * draws.std() / np.sqrt(len(draws))
        assert abs(allan.log_var(nu) / draws.var() - 1) < 0.01
        assert abs(allan.log_bias(nu) - issue) < 0.005


def _chi2_curve(rng, K2, K3, n, tau0):
    """AVAR 'estimates' drawn as model x chi2_nu / nu per tau (nu of the dominant noise)."""
    ms = allan.cluster_sizes(n)
    tau = ms * tau0
    true = allan_model.model_avar(tau, 0.0, K2, K3, 1.0)
    alpha = np.where(K2**2 * tau / 3 > K3**2 / tau, -2.0, 0.0)
    nu = allan.edf_simple(n + 1, ms, alpha)
    return tau, true * rng.chisquare(nu) / nu


def test_log_space_fit_is_unbiased(monkeypatch):
    """The random walk read off the long taus: on the log's mean, not low.

    White noise and random walk only (T held at 1 ms, where a Gauss-Markov term is white
    noise), the same 80 draws fitted with and without the correction. Measured (150
    draws): -0.003 +- 0.003 with it, -0.019 without. A free T lets the Gauss-Markov term
    bend the model down onto the last few taus (about -9% at the longest tau over such
    draws): that is the model's freedom, not the log bias, and is left out here.
    """
    rng = np.random.default_rng(8)
    K2, K3, n, tau0 = 1e-5, 1e-3, 200_000, 0.1
    curves = [_chi2_curve(rng, K2, K3, n, tau0) for _ in range(80)]
    grid = np.array([1e-3, 1.1e-3, 1.2e-3])
    corr = np.array([np.log(allan.fit_axis(tau, av, n, tau0, T_grid=grid).K2 / K2) for tau, av in curves])
    monkeypatch.setattr(allan, "log_bias", lambda edf: np.zeros(np.shape(edf)))
    raw = np.array([np.log(allan.fit_axis(tau, av, n, tau0, T_grid=grid).K2 / K2) for tau, av in curves])
    se = corr.std() / np.sqrt(len(corr))
    print(f"mean ln(K2 fit/true): corrected {corr.mean():+.4f} +- {se:.4f}, uncorrected {raw.mean():+.4f}")
    assert abs(corr.mean()) < 3 * se
    assert np.mean(raw - corr) < -0.01   # paired: the same draws


def _fit_log(seed: int, duration: float, level: float = 0.95):
    lg = simulate("static-bench", duration=duration, seed=seed, clean=False, truth_rate=1)
    cols = [f"{s}_{a}" for s in ("gyro", "accel") for a in "xyz"]
    y = lg["imu"][cols].to_numpy()
    ms = allan.cluster_sizes(len(y))
    av = allan.oavar(y, 0.01, ms)
    return [allan.fit_axis(ms * 0.01, av[:, j], len(y), 0.01, level=level) for j in range(6)]


def _close(a, b, floor):
    return abs(a - b) <= 1e-6 * max(abs(b), floor) if np.isfinite(b) else a == b


def test_fast_solver_equals_scipy_reference():
    """The closed-form vectorized solver against scipy (converged) on the bench's constants: 1e-6."""
    lg = simulate("static-bench", duration=3600.0, seed=21, clean=False, truth_rate=1)
    cols = [f"{s}_{a}" for s in ("gyro", "accel") for a in "xyz"]
    y = lg["imu"][cols].to_numpy()
    ms = allan.cluster_sizes(len(y))
    av = allan.oavar(y, 0.01, ms)
    for j in (0, 2, 5):
        fast = allan.fit_axis(ms * 0.01, av[:, j], len(y), 0.01, solver=FastProfile)
        ref = allan.fit_axis(ms * 0.01, av[:, j], len(y), 0.01, solver=ScipyProfile)
        for k in ("K1", "K2", "K3"):
            floor = ref.ci[k][1]   # a constant fitted to zero: compare on the scale of its interval
            assert _close(getattr(fast, k), getattr(ref, k), floor), (j, k, getattr(fast, k), getattr(ref, k))
            assert _close(fast.ci[k][0], ref.ci[k][0], floor) and _close(fast.ci[k][1], ref.ci[k][1], floor)
        assert _close(fast.T, ref.T, 0) and _close(fast.cost, ref.cost, 0)
        assert all(_close(a, b, 0) for a, b in zip(fast.ci["T"], ref.ci["T"], strict=True))


@pytest.mark.slow
def test_intervals_cover_two_sided_over_seeds():
    """Intervals neither too narrow nor too wide, over 3 seeds x 6 axes of 4 h bench logs.

    At 95% the misses of all four constants must not exceed the binomial 99.9% bound; at
    68.3% the misses of K3, K1 and T must lie inside the two-sided binomial 0.1%-99.9%
    band (an interval too wide misses too rarely). K2 is left out of the lower check: the
    gyros' random walk lies below the Gauss-Markov tail at these lengths, its interval
    reaches 0 and covers whatever the width. A T interval the data do not close above
    (T traded against the random walk) counts as covering, so it weighs on the lower check;
    at most a quarter of them may be open. Measured over seeds 21-24: 1/96 outside at
    95%, 11/72 at 68.3% (band 11-35): the united K intervals are wider than nominal.
    """
    miss95, n95, miss68, n68, unbounded = 0, 0, 0, 0, 0
    for seed in (21, 22, 23):
        for level in (0.95, 0.683):
            fits = _fit_log(seed, 4 * 3600.0, level)
            for j, f in enumerate(fits):
                p = SIM_TRUTH["imu"]["gyro" if j < 3 else "accel"]
                unbounded += not np.isfinite(f.ci["T"][1])
                for k in ("K1", "K2", "K3", "T"):
                    out = not (f.ci[k][0] <= p[k][j % 3] <= f.ci[k][1])
                    if level == 0.95:
                        n95 += 1
                        miss95 += out
                    elif k != "K2":
                        n68 += 1
                        miss68 += out
                if level == 0.95:
                    assert abs(f.K3 / p["K3"][j % 3] - 1) < 0.01   # white noise is always well determined
    lo, hi = binom.ppf(0.001, n68, 1 - 0.683), binom.ppf(0.999, n68, 1 - 0.683)
    print(f"95%: {miss95}/{n95} outside; 68.3%: {miss68}/{n68} outside (band {lo:.0f}-{hi:.0f}); "
          f"{unbounded} of {n95 // 4} T intervals open above")
    assert unbounded <= n95 // 16
    assert miss95 <= binom.ppf(0.999, n95, 0.05), f"{miss95} of {n95} constants outside their 95% intervals"
    assert lo <= miss68 <= hi, f"{miss68} of {n68} outside their 68.3% intervals (band {lo:.0f}-{hi:.0f})"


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


def _avar_by_cluster_means(y: np.ndarray, m: int) -> float:
    """Overlapping AVAR from its definition in cluster means (NIST SP 1065 eq. 12), not the phase."""
    means = np.convolve(y, np.ones(m) / m, mode="valid")   # mean of y[k : k + m] for each k
    d = means[m:] - means[:-m]
    return float(np.mean(d * d) / 2)


@pytest.mark.parametrize("layout", ["C", "F", "1d"])
def test_oavar_equals_the_cluster_mean_definition_for_any_layout(layout):
    rng = np.random.default_rng(5)
    y = rng.standard_normal((3000, 3)) * [1e-3, 2e-2, 5.0] + [0.1, -3.0, 9.8]
    y = np.asfortranarray(y) if layout == "F" else y[:, :1].ravel() if layout == "1d" else y
    ms = np.array([1, 3, 10, 100, 1000])
    got = allan.oavar(y, 1.0, ms)
    cols = y[:, None] if layout == "1d" else y
    want = np.array([[_avar_by_cluster_means(cols[:, a], m) for a in range(cols.shape[1])] for m in ms])
    assert np.allclose(got.reshape(want.shape), want, rtol=1e-9, atol=0)


def test_cli_from_mcap_columns_equals_the_dataframe_path(tmp_path, run):
    """calibrate allan reads the IMU stream as numpy columns; the library call on read_log's
    DataFrames gives the same estimates."""
    from gins.calib import imu_noise
    from gins.io import read_log

    log_path = tmp_path / "bench.mcap"
    write_log(_static_log(), log_path)
    code, stdout, err = run("calibrate", "allan", log_path, "-o", tmp_path / "p.toml", "--json")
    assert code == 0, err
    d = json.loads(stdout)
    ref = imu_noise.calibrate(read_log(log_path))
    for sensor in ("gyro", "accel"):
        for a in "xyz":
            for k in ("K1", "K2", "K3", "T"):
                assert d[sensor][a][k] == pytest.approx(ref[sensor][a][k], rel=1e-12, abs=0), (sensor, a, k)


def test_missing_stream_error_names_the_streams_present(tmp_path, run):
    lg = Log()
    lg.add("mag", pd.DataFrame({"t": np.arange(10, dtype=np.int64), "mag_x": 0.0, "mag_y": 0.0, "mag_z": 0.0}))
    write_log(lg, tmp_path / "mag.mcap")
    code, _, err = run("calibrate", "allan", tmp_path / "mag.mcap", "-o", tmp_path / "p.toml")
    assert code == 2 and "needs stream(s) imu" in err and "streams present: mag" in err
    assert len(err.strip().splitlines()) == 1
