"""Shared fixtures: small generated logs and a CLI runner."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from click.testing import CliRunner
from hypothesis import settings

# the tests exercise the compiled kernels (tests/test_kernels.py the Python mode a small first run
# takes, gins.kernels): set before any gins command runs, inherited by the commands' subprocesses
os.environ.setdefault("GINS_JIT", "on")

from gins.cli.main import cli
from gins.io import Log

# the same examples every run: CI never fails on a case a developer has not seen (the corpus in
# tests/io/corpus keeps what broke before); run with HYPOTHESIS_PROFILE=explore for new examples
settings.register_profile("ci", derandomize=True, deadline=None)
settings.register_profile("explore", deadline=None)
settings.load_profile(os.environ.get("HYPOTHESIS_PROFILE", "ci"))

REALDATA = Path(__file__).resolve().parents[1].parent / "shared" / "realdata"
T0 = 1_700_000_000 * 10**9


def one_line_error(run, *args) -> str:
    """Run the CLI (the ``run`` fixture) on bad input: exit 2, nothing on stdout, no traceback, one
    ``gins: error:`` line last after any warnings; returns that line."""
    code, out, err = run(*args)
    assert code == 2, err
    assert "Traceback" not in err and out == ""
    lines = err.strip().splitlines()
    assert lines[-1].startswith("gins: error: "), err
    assert all(ln.startswith("gins: warning: ") for ln in lines[:-1]), err   # one error line, after any warnings
    return lines[-1]


def make_log(n: int = 50, seed: int = 0) -> Log:
    """A log with every standard stream and one generic stream, random values."""
    rng = np.random.default_rng(seed)
    t = T0 + np.arange(n, dtype=np.int64) * 10_000_000 + rng.integers(0, 1000, n)
    lg = Log()
    lg.add("imu", pd.DataFrame({"t": t, **{c: rng.standard_normal(n) for c in
                                            ["gyro_x", "gyro_y", "gyro_z", "accel_x", "accel_y", "accel_z"]}}))
    lg.add("mag", pd.DataFrame({"t": t, **{c: rng.standard_normal(n) * 3e-5 for c in ["mag_x", "mag_y", "mag_z"]}}))
    lg.add("speed", pd.DataFrame({"t": t[::5], "speed": rng.uniform(0.2, 0.5, len(t[::5]))}))
    lg.add("depth", pd.DataFrame({"t": t[::5], "pressure": 101325 + rng.uniform(0, 2e6, len(t[::5]))}))
    k = len(t[::10])
    lg.add("gps", pd.DataFrame({"t": t[::10], "lat": rng.uniform(-80, 80, k), "lon": rng.uniform(-180, 180, k),
                                "alt": rng.normal(0, 10, k), "fix": rng.integers(-1, 3, k).astype(np.int8),
                                "h_std": rng.uniform(0.1, 3, k), "v_std": rng.uniform(0.1, 5, k)}))
    q = rng.standard_normal((n, 4))
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    q[q[:, 0] < 0] *= -1
    lg.add("ahrs", pd.DataFrame({"t": t, "qw": q[:, 0], "qx": q[:, 1], "qy": q[:, 2], "qz": q[:, 3]}))
    lg.add("truth", pd.DataFrame({"t": t, "lat": rng.uniform(-1, 1, n), "v_e": rng.standard_normal(n),
                                  "count": rng.integers(0, 10, n), "flag": rng.random(n) > 0.5}))
    return lg


@pytest.fixture
def small_log() -> Log:
    return make_log()


@pytest.fixture
def run():
    """Run the gins CLI in-process: run(*args) -> (exit_code, stdout, stderr)."""
    runner = CliRunner()

    def _run(*args):
        res = runner.invoke(cli, [str(a) for a in args], catch_exceptions=False)
        return res.exit_code, res.stdout, res.stderr

    return _run


@pytest.fixture
def realdata() -> Path:
    if not REALDATA.is_dir():
        pytest.skip(f"real-data folder {REALDATA} not present")
    return REALDATA
