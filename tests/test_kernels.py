"""The kernels' Python mode (``gins.kernels``): a small job before the compile cache is warm runs
the kernels as Python, with numpy twins for the element-loop primitives. The twins against the
compiled loops, the choice (cache, job size, the process's budget, ``GINS_JIT``), the switch and
its undoing, and whole runs both ways (same numbers to rounding)."""

from __future__ import annotations

import importlib
import os
import subprocess
import sys
import threading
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
    """Measured over these examples: products 5e-15, solve 3.4e-12 relative, the quadratic form
    6e-16 relative; the bounds are about twice that."""
    rng = np.random.default_rng(seed)
    A, B, v = rng.standard_normal((n, n)), rng.standard_normal((n, d)), rng.standard_normal(n)
    P = _spd(rng, n)
    py = kernels.python
    np.testing.assert_allclose(py(small.matmul)(A, B), small.matmul(A, B), rtol=1e-14, atol=1e-14)
    np.testing.assert_allclose(py(small.matvec)(A, v), small.matvec(A, v), rtol=1e-14, atol=1e-14)
    np.testing.assert_allclose(py(small.solve)(P, B), small.solve(P, B), rtol=1e-11, atol=1e-14)
    assert py(small.quadratic)(v, P) == pytest.approx(small.quadratic(v, P), rel=2e-15)
    np.testing.assert_array_equal(py(small.outer)(v, v[:d]), small.outer(v, v[:d]))
    assert py(small.column_max_abs)(A, d - 1) == small.column_max_abs(A, d - 1)
    A[rng.integers(n), d - 1] = np.nan
    assert np.isnan(py(small.column_max_abs)(A, d - 1)) and np.isnan(small.column_max_abs(A, d - 1))
    assert py(small.all_finite_mat)(A) is False and small.all_finite_mat(A) is False
    assert py(small.all_finite_mat)(P) is True and small.all_finite_mat(P) is True
    v[d - 1] = np.inf
    assert py(small.all_finite_vec)(v) is False and small.all_finite_vec(v) is False
    for dst_shape, src in (((n + 2, n), P), ((n, n), P)):
        loops, twin = np.zeros(dst_shape), np.zeros(dst_shape)
        small.copy_mat(loops, src)
        py(small.copy_mat)(twin, src)
        np.testing.assert_array_equal(twin, loops)
    loops, twin = np.zeros(n + 3), np.zeros(n + 3)
    small.copy_vec(loops, B[:, 0])
    py(small.copy_vec)(twin, B[:, 0])
    np.testing.assert_array_equal(twin, loops)


def test_an_exactly_singular_solve_raises_both_ways():
    A, B = np.zeros((3, 3)), np.ones((3, 1))
    for solve in (small.solve, kernels.python(small.solve)):
        with pytest.raises(ZeroDivisionError):
            solve(A, B)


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
    for a, b in zip(*outs, strict=True):   # measured 1.4e-14
        np.testing.assert_allclose(b, a, rtol=3e-14, atol=3e-14)


@pytest.mark.parametrize("mode", [engine.MODE_EKF_RK4, engine.MODE_EKF])
def test_predict_twin_keeps_a_nan_where_the_loops_do(mode):
    """The loops skip F's zeros; a dense product would spread a NaN state to every state (0 * NaN):
    on a non-finite P the twin runs the loops' own Python."""
    rng = np.random.default_rng(4)
    n = 15
    P, F0 = _spd(rng, n), _sparse(rng, n)
    F0[:, 3] = 0.0
    P[3, :] = P[:, 3] = np.nan
    outs = []
    for f in (engine.predict_into, kernels.python(engine.predict_into)):
        Pc, dxc, Phi = P.copy(), np.zeros(n), np.eye(n)
        f(Pc, dxc, F0, F0, np.eye(n), np.eye(n), 0.05, mode, True, Phi, *engine.predict_work(n))
        outs.append(Pc)
    np.testing.assert_array_equal(np.isfinite(outs[1]), np.isfinite(outs[0]))
    assert np.isfinite(outs[0]).sum() > 0
    ok = np.isfinite(outs[0])
    np.testing.assert_allclose(outs[1][ok], outs[0][ok], rtol=1e-12)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_joseph_twin_equals_the_loops(seed):
    rng = np.random.default_rng(seed)
    n, d = 15, 2
    P, H, R = _spd(rng, n), rng.standard_normal((d, n)), _spd(rng, d)
    PHt = P @ H.T
    K = PHt @ np.linalg.inv(H @ P @ H.T + R)
    np.testing.assert_allclose(kernels.python(gating.joseph)(P, K, H, R, PHt), gating.joseph(P, K, H, R, PHt),
                               rtol=1e-14, atol=1e-14)   # measured 3.6e-15


def test_the_python_mode_is_the_threads_own_and_changes_no_module(monkeypatch):
    monkeypatch.setenv(kernels.ENV, "off")
    seen = {}
    with pytest.raises(RuntimeError, match="inside"):
        with kernels.kernels_for(10, engine.run_chunk):
            assert kernels.interpreting()
            assert not isinstance(kernels.impl(engine.run_chunk), Dispatcher)
            assert kernels.impl(small.matmul) is kernels.python(small.matmul)   # the twin
            assert isinstance(engine.run_chunk, Dispatcher) and isinstance(gating.matmul, Dispatcher)
            other = threading.Thread(target=lambda: seen.update(plain=kernels.impl(engine.run_chunk),
                                                                 mode=kernels.interpreting()))
            other.start()
            other.join()
            carried = threading.Thread(target=kernels.carried(lambda: seen.update(carried=kernels.interpreting())))
            carried.start()
            carried.join()
            raise RuntimeError("inside")
    assert seen == {"plain": engine.run_chunk, "mode": False, "carried": True}
    assert not kernels.interpreting()
    assert kernels.impl(engine.run_chunk) is engine.run_chunk


def test_a_nested_block_keeps_the_outer_choice(monkeypatch):
    monkeypatch.setattr(kernels, "_SPENT", {})
    monkeypatch.setenv(kernels.ENV, "auto")
    monkeypatch.setattr(kernels, "is_cached", lambda k: False)
    with kernels.kernels_for(5000, engine.run_chunk, 3000):     # too big: compiled
        with kernels.kernels_for(10, engine.run_chunk, 3000):   # small, but the outer decided
            assert not kernels.interpreting()
    with kernels.kernels_for(10, engine.run_chunk, 3000):
        with kernels.kernels_for(10**6, engine.run_chunk, 3000):
            assert kernels.interpreting()


def test_a_standin_compiles_nothing(tmp_path, monkeypatch):
    """A kernel's stand-in calls the stand-ins of the kernels it calls, through a module too: none
    of them is compiled (a compiled callee would cost its compile, the thing the mode avoids)."""
    (tmp_path / "standin_pkg_a.py").write_text(
        "from gins.kernels import jit\n\n@jit\ndef inner(x):\n    return x + 1.0\n")
    (tmp_path / "standin_pkg_b.py").write_text(
        "import standin_pkg_a\nfrom standin_pkg_a import inner\nfrom gins.kernels import jit\n\n"
        "@jit\ndef outer(x):\n    return inner(x) * standin_pkg_a.inner(x)\n")
    monkeypatch.syspath_prepend(str(tmp_path))
    a, b = importlib.import_module("standin_pkg_a"), importlib.import_module("standin_pkg_b")
    try:
        assert kernels.python(b.outer)(2.0) == 9.0
        assert a.inner.signatures == [] and b.outer.signatures == []
        assert isinstance(b.inner, Dispatcher)          # the module itself unchanged
    finally:
        sys.modules.pop("standin_pkg_a", None)
        sys.modules.pop("standin_pkg_b", None)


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
    """The whole filter and smoother, compiled and as Python: the same solution to rounding, each
    column within 3e-9 of its largest value (measured here: at most 1.5e-9, ba_x of the ekf; 1.2e-10
    absolute, a NIS), numpy's sums running in another order."""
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
            if ok.any():
                scale = np.abs(a[ok]).max()
                assert np.abs(b[ok] - a[ok]).max() <= 3e-9 * scale, c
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


def test_a_dead_reckoning_run_decides_for_itself(monkeypatch, tmp_path):
    """``run_filters`` with the dr filter alone makes no decision for it (the INS filters' decision,
    made on the INS kernel's cache with no work, bound the dead reckoning to Python whatever its
    size): ``run_dr`` is entered undecided."""
    from gins.cli import process

    seen = {}

    def fake_dr(lg, prof, opts, surface_drift):
        seen.update(decided=kernels._decided(), python=kernels.interpreting())
        raise RuntimeError("stop")

    monkeypatch.setenv(kernels.ENV, "auto")
    monkeypatch.setattr(kernels, "is_cached", lambda k: False)
    monkeypatch.setattr(process, "run_dead_reckoning", fake_dr)
    with pytest.raises(RuntimeError, match="stop"):
        process.run_filters(object(), {}, ["dr"], None, str(tmp_path / "out"), None, None,
                            scratch=str(tmp_path / "scratch"))
    assert seen == {"decided": False, "python": False}
