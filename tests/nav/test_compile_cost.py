"""What keeps the filter's first-run compile time down (issue 14): the INS loop calls its big pieces
through function values (each compiled once, in its own module, only the measurement models a log
has), one compiled ``put`` for every block of F, no ``@`` (numba's BLAS wrappers), no ``np.outer``
and no slice assignment from an array (numba's shape check with its formatted error) in the INS
filter's kernels, and the element-loop products that replace them against numpy's."""

from __future__ import annotations

import ast
import inspect
import json
import os
import subprocess
import sys
import textwrap
from pathlib import Path

import numba
import numpy as np
import pytest
from numba import types
from numba.core.registry import CPUDispatcher

from gins.nav import attitude, compiled, engine, error_model, gating, mechanization, small, smoother
from gins.nav import measurements as meas
from gins.nav.measurements import ahrs_heading, depth, dr_velocity, gps, heading, tilt
from gins.nav.process import ins, position
from gins.nav.state import ins_layout

KERNEL_MODULES = (engine, gating, error_model, mechanization, attitude, small, ins, position, meas, ahrs_heading,
                  depth, dr_velocity, gps, heading, tilt, smoother)


def _kernels():
    for mod in KERNEL_MODULES:
        for name, obj in vars(mod).items():
            if isinstance(obj, CPUDispatcher) and obj.py_func.__module__ == mod.__name__:
                yield f"{mod.__name__}.{name}", obj.py_func


def _has_slice(node: ast.AST) -> bool:
    return any(isinstance(n, ast.Slice) for n in ast.walk(node))


@pytest.mark.parametrize("name,func", list(_kernels()), ids=lambda v: v if isinstance(v, str) else "")
def test_kernel_has_no_matmul_or_array_slice_assignment(name, func):
    fn = ast.parse(textwrap.dedent(inspect.getsource(func))).body[0]
    # the body only: a decorator (a numpy twin, gins.kernels.interpreted_as) is not compiled
    for node in (n for stmt in fn.body for n in ast.walk(stmt)):
        assert not (isinstance(node, ast.BinOp) and isinstance(node.op, ast.MatMult)), \
            f"{name} line {node.lineno}: '@' compiles numba's BLAS wrapper: use gins.nav.small"
        targets = node.targets if isinstance(node, ast.Assign) else [node.target] \
            if isinstance(node, ast.AugAssign) else []
        for t in targets:
            scalar = isinstance(node.value, ast.Constant) and not isinstance(node, ast.AugAssign)
            assert not (isinstance(t, ast.Subscript) and _has_slice(t.slice) and not scalar), \
                f"{name} line {node.lineno}: a slice assignment from an array: use element loops"
        assert not (isinstance(node, ast.Attribute) and node.attr == "outer"
                    and isinstance(node.value, ast.Name) and node.value.id == "np"), \
            f"{name} line {node.lineno}: np.outer costs two seconds of compile: use gins.nav.small.outer"


def _leaves(ty):
    if isinstance(ty, types.BaseTuple):
        for t in ty.types:
            yield from _leaves(t)
    else:
        yield ty


@pytest.mark.parametrize("mode", [engine.MODE_EKF_RK4, engine.MODE_EKF, engine.MODE_KF_RK4])
def test_the_loop_calls_its_pieces_through_function_values(mode):
    """``run_chunk``'s pieces reach it as function values (numba ``FunctionType``: a pointer, their
    code not linked into the loop's module and optimized again there), of one type whatever the
    mode and the kinds present (one compiled loop for all), the mode's step only, and for a kind
    absent from the chunk the placeholder ``absent``, not its model."""
    kern = engine.kernels(mode, [heading.CODE, tilt.CODE])
    ty = numba.typeof(kern)
    assert all(isinstance(t, types.FunctionType) for t in _leaves(ty)), ty
    assert ty == numba.typeof(engine.kernels(engine.MODE_EKF_RK4, [gps.CODE]))
    inn = kern[4]
    absent = compiled.value(meas.absent, meas.INNOVATION_SIG)
    assert [inn[c] is absent for c in range(meas.N_KINDS)] == [c not in (heading.CODE, tilt.CODE)
                                                               for c in range(meas.N_KINDS)]
    # one step for every mode (the mode a run-time argument): ekf's pipeline compiles no second copy
    assert kern[0][0].py_func.__code__ is ins.propagate_into.py_func.__code__
    assert kern[3][0].py_func.__code__ is engine.predict_into.py_func.__code__


def test_function_values_have_no_cpython_wrapper_and_a_cache_name_of_their_own():
    """A function value is only called through its pointer (the cfunc wrapper): it is compiled
    without the CPython wrapper, under ``<name>__value``, so that numba's cache (keyed by name and
    signature, not by options) never hands the wrapper-less compile to the kernel's own dispatcher,
    which Python calls (a call through a missing wrapper crashes the interpreter)."""
    kern = engine.kernels(engine.MODE_EKF_RK4, [heading.CODE])
    for d in _leaves_of(kern):
        assert d.targetoptions.get("no_cpython_wrapper") is True, d
        assert d.py_func.__qualname__.endswith("__value"), d.py_func.__qualname__
        assert not d.targetoptions.get("no_cfunc_wrapper"), d
    assert ins.system.py_func.__qualname__ == "system"
    assert not ins.system.targetoptions.get("no_cpython_wrapper")


def _leaves_of(v):
    if isinstance(v, tuple):
        for t in v:
            yield from _leaves_of(t)
    else:
        yield v


ROOT = Path(__file__).resolve().parents[2]
_RUN = """
import json, numpy as np
from gins import profile
from gins.io import read_log
from gins.nav import compiled, engine
from gins.nav.filters import Options, run_filter
from gins.nav.measurements import _MODELS, BY_CODE
lg = read_log("sample_logs/trolley-rect.mcap")
prof = profile.load("calibration/estimated.toml")
for filt in ("ekf-rk4", "kf-rk4", "ekf"):
    res = run_filter(lg, prof, filt, Options(smooth=filt == "ekf-rk4"))
made = {f.__name__ + "." + f.__module__ for f, _ in compiled._VALUES}
print(json.dumps({"models": sorted(BY_CODE[c].name for c, k in _MODELS.items()
                                   if k.__name__ + "." + k.__module__ in made),
                  "used": sorted(k for k, v in res.counts.items() if v["total"]),
                  "loops": len(engine.run_chunk.signatures),
                  "pieces": sorted(len(d.signatures) for d in compiled._VALUES.values())}))
"""


def test_a_run_compiles_the_models_of_its_log_and_one_loop():
    """The bundled trolley (magnetometer heading, tilt, speed; GPS as the reference only) through
    the three filters, in a fresh process: the measurement models compiled are those of the kinds
    it has (no depth, GPS or AHRS heading), and the loop has one signature (no re-specialization
    between the filters, with and without the smoother's records), each piece one."""
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    r = subprocess.run([sys.executable, "-c", _RUN], cwd=ROOT, env=env, capture_output=True, text=True, timeout=1800)
    assert r.returncode == 0, r.stderr[-2000:]
    got = json.loads(r.stdout.strip().splitlines()[-1])
    assert got["models"] == got["used"] == ["dr_velocity", "heading", "tilt"]
    assert got["loops"] == 1
    assert set(got["pieces"]) == {1}


def test_put_compiles_once_for_every_block():
    """``system_matrix`` writes 12 blocks; with the offsets passed as run-time integers one ``put``
    serves them all (it had 12 specializations, one per literal pair of block names)."""
    lay = ins_layout(15)
    xc = np.zeros(16)
    xc[0], xc[7] = 1.0, 0.7
    fresh = numba.njit(error_model.system_matrix.py_func)   # typed now, not loaded from the cache
    F = fresh(xc, np.array([0.1, 0.2, 9.8]), np.full(3, 300.0), np.full(3, 300.0), lay.err, lay.n_err)
    assert np.array_equal(F, error_model.system_matrix(xc, np.array([0.1, 0.2, 9.8]), np.full(3, 300.0),
                                                       np.full(3, 300.0), lay.err, lay.n_err))
    assert len(error_model.put.signatures) == 1, error_model.put.signatures


@pytest.mark.parametrize("m,k,n", [(3, 3, 3), (3, 15, 15), (15, 15, 15), (1, 21, 21), (2, 4, 1)])
def test_small_products_are_numpys(m, k, n):
    rng = np.random.default_rng(m * 100 + k * 10 + n)
    A, B, v = rng.normal(size=(m, k)), rng.normal(size=(k, n)), rng.normal(size=k)
    eps = np.finfo(float).eps
    # the sums' round-off: at most k eps of the sum of |terms| (measured: < 2 eps of it)
    assert np.all(np.abs(small.matmul(A, B) - A @ B) <= k * eps * (np.abs(A) @ np.abs(B)))
    assert np.all(np.abs(small.matvec(A, v) - A @ v) <= k * eps * (np.abs(A) @ np.abs(v)))
    P = B @ B.T if n == k else rng.normal(size=(k, k))
    assert np.all(np.abs(small.sandwich(A, P) - A @ P @ A.T) <= 2 * k * eps * (np.abs(A) @ np.abs(P) @ np.abs(A).T))
    M = rng.normal(size=(m, m))
    w = rng.normal(size=m)
    assert abs(small.quadratic(w, M) - w @ M @ w) <= 2 * m * eps * (np.abs(w) @ np.abs(M) @ np.abs(w))
    if m == k:   # the solve (partial pivoting) against LAPACK's: round-off of the condition number's order
        X = small.solve(M, A)
        assert np.abs(X - np.linalg.solve(M, A)).max() <= 10 * m * eps * np.linalg.cond(M) * np.abs(X).max()
    dst = np.zeros((m, k))
    small.copy_mat(dst, A)
    out = np.zeros(k)
    small.copy_vec(out, v)
    assert np.array_equal(dst, A) and np.array_equal(out, v)
