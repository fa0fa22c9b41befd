"""How gins' numba kernels run: compiled by numba (and cached on disk), or interpreted by Python.

Every kernel of gins is a ``numba.njit`` function made by ``jit`` or ``inline`` (the one home of
their options). numba compiles a kernel on its first call and caches the machine code on disk
(``NUMBA_CACHE_DIR`` when set, else beside the package or in the user's cache directory), so the
first command after an install pays the compile: some 30 s of CPU for the filter's call tree
(issue 14), where a small log then runs in milliseconds. A small job runs faster as Python: the
same functions, interpreted, with numpy in place of the element loops of the few small linear
algebra primitives (``interpreted_as``); 331 epochs of the trolley in some 1 s against 30 s of
compile.

``kernels_for(work, kernel)`` is the choice, made by the code that knows how big a job is (the
filter's drivers, the gyro integration of ``gins align``): within it every kernel of the loaded
``gins`` modules is its Python function (numpy twin where it has one) if the compile cache of
``kernel`` is cold and the job is small (``work`` epochs, with those this process already ran as
Python, at most ``INTERPRET_MAX_WORK``), else the compiled kernel as always.
``GINS_JIT`` sets it for a process: ``auto`` (the default: the rule above), ``1``/``on`` (always
compile), ``0``/``off`` (always interpret). Both ways give the same numbers to rounding (the sums
of numpy's products run in another order): tests/test_kernels.py.

The Python mode replaces the kernels in the modules' namespaces for the duration of the block
(a Python function finds its callees there at each call): a kernel module imported for the first
time inside the block is compiled as usual, and a thread running kernels beside it sees the
switch. gins' own commands run one job at a time per process.
"""

from __future__ import annotations

import os
import sys
from contextlib import contextmanager

import numba
from numba.core.dispatcher import Dispatcher

OPTIONS = {"cache": True, "fastmath": False, "nogil": True, "no_cfunc_wrapper": True}
jit = numba.njit(**OPTIONS)
# compiled into its one caller (numba IR inlining): not a library of its own that every caller up
# the chain re-optimizes and re-emits (first-run compile time)
inline = numba.njit(**OPTIONS, inline="always")

ENV = "GINS_JIT"
# interpreted, the filter runs some 1-3 ms per epoch (15-21 states); compiled, its first call
# costs some 30 s: below this the Python mode finishes in less than a compile
INTERPRET_MAX_WORK = 5000

_TWINS: dict = {}       # a kernel's Python function -> its numpy twin
_ACTIVE = [0]           # depth of Python-mode blocks
_SPENT: dict = {}       # a central kernel's Python function -> the work run as Python in this process


def interpreted_as(twin):
    """Decorator of a kernel: ``twin`` (a plain numpy function of the same arguments and result)
    runs in its place in the Python mode, where the kernel's element loops would be slow."""
    def register(kernel):
        _TWINS[getattr(kernel, "py_func", kernel)] = twin   # NUMBA_DISABLE_JIT: a plain function
        return kernel
    return register


def python(kernel):
    """The Python callable that stands for ``kernel`` in the Python mode: its numpy twin, else its
    Python function (``kernel`` itself when it is not a numba dispatcher and has no twin)."""
    func = kernel.py_func if isinstance(kernel, Dispatcher) else kernel
    return _TWINS.get(func, func)


def interpreting() -> bool:
    """True inside a Python-mode block (``kernels_for`` chose Python)."""
    return _ACTIVE[0] > 0


def setting() -> str:
    """``GINS_JIT`` as one of ``auto``, ``on``, ``off`` (anything else: ``auto``); ``off`` under
    numba's own ``NUMBA_DISABLE_JIT=1`` (no kernel is compiled then)."""
    if numba.config.DISABLE_JIT:
        return "off"
    v = os.environ.get(ENV, "auto").strip().lower()
    return {"1": "on", "on": "on", "yes": "on", "true": "on",
            "0": "off", "off": "off", "no": "off", "false": "off"}.get(v, "auto")


def is_cached(kernel) -> bool:
    """True if numba's disk cache holds machine code of ``kernel`` for this machine (any signature),
    read from the cache's index as numba reads it (a stale index, of another source, is empty).
    True when it cannot tell (no cache, an unreadable index): then compile, as numba would."""
    try:
        cache = kernel._cache
        index = cache._cache_file._load_index()
        magic = kernel.targetctx.codegen().magic_tuple()
    except Exception:
        return True
    return any(key[1] == magic for key in index)


def choose(work: int, kernel, max_work: int = INTERPRET_MAX_WORK) -> bool:
    """True (run as Python) for a job of ``work`` steps whose central ``kernel`` is not in the
    compile cache, under ``GINS_JIT=auto``, while the work this process has run as Python for
    ``kernel``, this job's included, is at most ``max_work`` (many small jobs in one process, the
    dives of a mission, compile once their sum is worth it); always under ``off``, never under
    ``on``."""
    mode = setting()
    if mode != "auto":
        return mode == "off"
    key = getattr(kernel, "py_func", kernel)
    spent = _SPENT.get(key, 0) + work
    if spent > max_work or is_cached(kernel):
        return False
    _SPENT[key] = spent
    return True


@contextmanager
def kernels_for(work: int, kernel, max_work: int = INTERPRET_MAX_WORK):
    """Within the block, the kernels run as ``choose(work, kernel, max_work)`` says (a nested block
    keeps the outer choice of Python). ``max_work``: the job size (in the caller's steps: epochs,
    samples) whose Python run costs about what compiling ``kernel``'s call tree does."""
    if interpreting() or not choose(work, kernel, max_work):
        yield
        return
    swapped = _swap_in()
    _ACTIVE[0] += 1
    try:
        yield
    finally:
        _ACTIVE[0] -= 1
        for namespace, name, value in swapped:
            namespace[name] = value


def _swap_in() -> list[tuple[dict, str, object]]:
    """Every numba dispatcher bound in a loaded ``gins`` module replaced by ``python`` of it; the
    (namespace, name, dispatcher) to put back."""
    swapped = []
    for mod_name, module in list(sys.modules.items()):
        if module is None or not (mod_name == "gins" or mod_name.startswith("gins.")):
            continue
        namespace = vars(module)
        for name, value in list(namespace.items()):
            if isinstance(value, Dispatcher):
                namespace[name] = python(value)
                swapped.append((namespace, name, value))
    return swapped
