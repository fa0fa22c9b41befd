"""Compiled kernels as first-class function values, for the filter loops' big pieces.

numba links every compiled function a kernel calls into the kernel's own LLVM module and optimizes
the whole again: a loop that calls the propagation, the covariance prediction, the measurement
models and the update re-optimized all of them (and their callees) in its own compile, after each
had been optimized on its own, and the first run paid the call tree's sum (issue 14: 43 s for the
INS loop alone). Called through a function value (``numba.types.FunctionType``: a pointer the
loop takes as an argument) a piece is compiled once, for one signature, in its own module; the
loop holds only the call. The call costs an indirect jump and no inlining across it, nothing
against the microseconds each piece runs.

``value(kernel, sig)`` is the function value of ``kernel`` (a jit dispatcher) for ``sig``,
compiled (or loaded from numba's cache) on first use only, so that a command compiles only the
pieces it calls; ``values`` packs them for a loop's argument. The type names below are the pieces'
argument types (C-contiguous arrays).

Wrappers (issue 14): numba makes two for every compiled function, a CPython one (Python calls it)
and a cfunc one (a function value is called through it), each generated, optimized and emitted.
The kernels' decorators drop the cfunc wrapper (``no_cfunc_wrapper=True``: no kernel is used as a
function value but through ``value``), and ``value`` compiles its copy with the cfunc wrapper and
without the CPython one (never called from Python). numba keys the implementations of numpy's
functions (``np.empty``, ``np.zeros``) by the caller's options too, so each further set of options
compiles them again: keep to these two.
"""

from __future__ import annotations

import types as types_
import warnings

import numba
from numba import types
from numba.core.errors import NumbaExperimentalFeatureWarning
from numba.extending import typeof_impl

from gins import kernels

# numba types a tuple of function values "experimental" at every call: the feature is what this
# module is for, and the warning would repeat for each chunk of a log
warnings.filterwarnings("ignore", category=NumbaExperimentalFeatureWarning)

F8 = types.float64
I8 = types.int64
B1 = types.boolean
VEC = types.float64[::1]
MAT = types.float64[:, ::1]
MAT3 = types.float64[:, :, ::1]
IVEC = types.int64[::1]
IMAT = types.int64[:, ::1]
IMAT3 = types.int64[:, :, ::1]
BVEC = types.boolean[::1]

_VALUES: dict = {}


def value(kernel, sig):
    """``kernel`` (a ``numba.njit`` dispatcher) as a function value of the one signature ``sig``:
    a dispatcher of its Python function compiled for ``sig`` only (its compile disabled after, which
    is what lets numba type it as a ``FunctionType``), made once per process; ``kernels.python`` of it
    when the kernels run as Python."""
    if kernels.interpreting():
        return kernels.python(kernel)
    key = (kernel.py_func, sig)
    d = _VALUES.get(key)
    if d is None:
        opts = {k: v for k, v in kernel.targetoptions.items()
                if k in ("fastmath", "nogil", "error_model")}
        d = numba.njit(sig, cache=True, no_cpython_wrapper=True, **opts)(_twin(kernel.py_func))
        _VALUES[key] = d
    return d


def _twin(func):
    """A copy of the Python function ``func`` under the qualified name ``<name>__value``: the function
    value compiles it without the CPython wrapper (never called from Python), and numba's cache keys
    a compiled function by its qualified name and signature, not by its options: under its own name
    the wrapper-less compile cannot be loaded for the kernel's Python-callable dispatcher, or the
    other way round."""
    twin = types_.FunctionType(func.__code__, func.__globals__, func.__name__, func.__defaults__, func.__closure__)
    twin.__qualname__ = func.__qualname__ + "__value"
    twin.__module__ = func.__module__
    twin.__doc__ = func.__doc__
    twin.__kwdefaults__ = func.__kwdefaults__
    return twin


class Values(tuple):
    """A tuple of function values (and of tuples of them) with its numba type made once
    (``values``): numba types a tuple of dispatchers anew at every call, milliseconds (each
    element's signature looked up and unified), which a loop called per chunk of a log would pay
    each time."""

    numba_type = None


def values(items) -> Values:
    """``items`` (function values ``value``, 1-tuples of them, tuples of one signature) as a
    ``Values``. numba types a tuple of dispatchers of one signature as function values, a
    dispatcher alone as itself (a direct call, linked into the caller): a single piece goes in a
    1-tuple."""
    v = Values(items)
    if kernels.interpreting():
        return v
    v.numba_type = numba.typeof(tuple(items))
    return v


@typeof_impl.register(Values)
def _typeof_values(val, c):
    return val.numba_type
