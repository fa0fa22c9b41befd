"""The kernels' Python mode (``gins.kernels``): a small job before the compile cache is warm runs
the kernels as Python, with numpy twins for the element-loop primitives. The twins against the
compiled loops, the choice (cache, job size, the process's budget, ``GINS_JIT``), the switch and
its undoing, and whole runs both ways (same numbers to rounding)."""

from __future__ import annotations

import importlib
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from numba.core.dispatcher import Dispatcher

from gins import kernels
from gins.nav import engine, gating, small
from gins.nav.filters import Options, run_filter
from gins.sim import simulate
from gins.sim.defaults import SIM_TRUTH


def _spd(rng, n):
    A = rng.standard_normal((n, n))
    return A @ A.T + n * np.eye(n)


def _sparse(rng, n, density=0.3):
    F = rng.standard_normal((n, n))
    F[rng.random((n, n)) > density] = 0.0
    return F


@settings(max_examples=25)
@given(n=st.integers(2, 21), d=st.integers(1, 3), seed=st.integers(0, 2**31 - 1))
def test_small_primitives_twins_equal_the_loops(n, d, seed):
    rng = np.random.default_rng(seed)
    A, B, v = rng.standard_normal((n, n)), rng.standard_normal((n, d)), rng.standard_normal(n)
    P = _spd(rng, n)
    np.testing.assert_allclose(kernels.python(small.matmul)(A, B), small.matmul(A, B), rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(kernels.python(small.matvec)(A, v), small.matvec(A, v), rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(kernels.python(small.solve)(P, B), small.solve(P, B), rtol=1e-9, atol=1e-12)
    assert kernels.python(small.quadratic)(v, P) == pytest.approx(small.quadratic(v, P), rel=1e-12)
    np.testing.assert_array_equal(kernels.python(small.outer)(v, v[:d]), small.outer(v, v[:d]))
    A[rng.integers(n), rng.integers(n)] = np.nan
    assert kernels.python(small.all_finite_mat)(A) is False
    assert kernels.python(small.all_finite_mat)(P) is True
    dst = np.empty_like(P)
    kernels.python(small.copy_mat)(dst, P)
    np.testing.assert_array_equal(dst, P)


@pytest.mark.parametrize("mode", [engine.MODE_EKF_RK4, engine.MODE_EKF, engine.MODE_KF_RK4])
@pytest.mark.parametrize("want_phi", [True, False])
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_predict_twin_equals_the_sparse_loops(mode, want_phi, seed):
    rng = np.random.default_rng(seed)
    n = 21
    P, F0, F1 = _spd(rng, n), _sparse(rng, n), _sparse(rng, n)
    Q0, Q1 = np.diag(rng.uniform(0, 1, n)), np.diag(rng.uniform(0, 1, n))
    dx = rng.standard_normal(n)
    outs = []
    for f in (engine.predict_into, kernels.python(engine.predict_into)):
        Pc, dxc, Phi = P.copy(), dx.copy(), np.eye(n)
        fw, cols, cnt = engine.predict_work(n)
        f(Pc, dxc, F0, F1, Q0, Q1, 0.05, mode, want_phi, Phi, fw, cols, cnt)
        outs.append((Pc, dxc, Phi))
    for a, b in zip(*outs, strict=True):
        np.testing.assert_allclose(b, a, rtol=1e-12, atol=1e-12)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_joseph_twin_equals_the_loops(seed):
    rng = np.random.default_rng(seed)
    n, d = 15, 2
    P, H, R = _spd(rng, n), rng.standard_normal((d, n)), _spd(rng, d)
    PHt = P @ H.T
    K = PHt @ np.linalg.inv(H @ P @ H.T + R)
    np.testing.assert_allclose(kernels.python(gating.joseph)(P, K, H, R, PHt), gating.joseph(P, K, H, R, PHt),
                               rtol=1e-11, atol=1e-11)


def test_python_mode_swaps_the_kernels_and_puts_them_back(monkeypatch):
    monkeypatch.setenv(kernels.ENV, "off")
    with pytest.raises(RuntimeError, match="inside"):
        with kernels.kernels_for(10, engine.run_chunk):
            assert kernels.interpreting()
            assert not isinstance(engine.run_chunk, Dispatcher)
            assert small.matmul is kernels.python(small.matmul)   # the twin, in every module
            assert gating.joseph is gating._joseph_np
            raise RuntimeError("inside")
    assert not kernels.interpreting()
    assert isinstance(engine.run_chunk, Dispatcher)
    assert isinstance(small.matmul, Dispatcher)
    assert isinstance(gating.matmul, Dispatcher)


def test_the_choice(monkeypatch):
    kern = engine.run_chunk
    monkeypatch.setattr(kernels, "_SPENT", {})
    monkeypatch.setenv(kernels.ENV, "on")
    assert not kernels.choose(1, kern)
    monkeypatch.setenv(kernels.ENV, "0")
    assert kernels.choose(10**9, kern)
    monkeypatch.setenv(kernels.ENV, "auto")
    monkeypatch.setattr(kernels, "is_cached", lambda k: True)
    assert not kernels.choose(1, kern)                        # warm: compiled
    monkeypatch.setattr(kernels, "is_cached", lambda k: False)
    assert kernels.choose(3000, kern, 5000)                   # cold and small: Python
    assert not kernels.choose(3000, kern, 5000)               # the process's sum past the budget
    assert kernels.choose(2000, kern, 5000)                   # what is left of it
    assert not kernels.choose(5001, small.matmul, 5000)       # too big on its own


def test_is_cached_reads_numbas_index(tmp_path, monkeypatch):
    (tmp_path / "fresh_kernel_mod.py").write_text(
        "from gins.kernels import jit\n\n@jit\ndef twice(x):\n    return 2.0 * x\n")
    monkeypatch.syspath_prepend(str(tmp_path))
    mod = importlib.import_module("fresh_kernel_mod")
    try:
        assert not kernels.is_cached(mod.twice)
        assert mod.twice(1.5) == 3.0
        assert kernels.is_cached(mod.twice)
    finally:
        sys.modules.pop("fresh_kernel_mod", None)


@pytest.fixture(scope="module")
def trolley():
    return simulate("trolley-rect", seed=3, duration=120.0, imu_rate=10.0)


@pytest.mark.parametrize("filt", ["ekf-rk4", "ekf", "kf-rk4"])
def test_a_run_as_python_equals_the_compiled_one(trolley, filt, monkeypatch):
    """The whole filter and smoother, compiled and as Python: the same solution to rounding (measured
    here: at most some 1e-8 relative, the sums of numpy's products in another order)."""
    opts = Options(smooth=True)
    monkeypatch.setenv(kernels.ENV, "on")
    ref = run_filter(trolley, SIM_TRUTH, filt, opts).nav
    monkeypatch.setenv(kernels.ENV, "off")
    py = run_filter(trolley, SIM_TRUTH, filt, opts).nav
    assert list(py.columns) == list(ref.columns)
    for c in ref.columns:
        a, b = ref[c].to_numpy(), py[c].to_numpy()
        if a.dtype.kind == "f":
            np.testing.assert_array_equal(np.isfinite(a), np.isfinite(b), err_msg=c)
            ok = np.isfinite(a)
            np.testing.assert_allclose(b[ok], a[ok], rtol=2e-6, atol=1e-9, err_msg=c)
        else:
            np.testing.assert_array_equal(b, a, err_msg=c)


def test_a_first_small_command_compiles_nothing(tmp_path):
    """``gins process`` on the bundled trolley log with an empty compile cache (``GINS_JIT`` unset:
    auto) runs as Python: it writes its solution and compiles nothing into the cache
    (``test_is_cached_reads_numbas_index``: that a compile fills it)."""
    root = Path(__file__).resolve().parents[1]
    cache = tmp_path / "cache"
    env = {k: v for k, v in os.environ.items() if k != kernels.ENV}
    env.update(NUMBA_CACHE_DIR=str(cache), PYTHONPATH=str(root))
    cmd = [sys.executable, "-m", "gins.cli.main", "-q", "process", str(root / "sample_logs" / "trolley-rect.mcap"),
           "-p", str(root / "calibration" / "estimated.toml"), "-o"]
    r = subprocess.run([*cmd, str(tmp_path / "auto")], env=env, capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stderr
    assert (tmp_path / "auto" / "nav.parquet").is_file()
    assert not list(cache.rglob("*.nbi"))
