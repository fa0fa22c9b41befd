"""How gins' numba kernels run: compiled by numba (and cached on disk), or interpreted by Python.

Every kernel of gins is a ``numba.njit`` function made by ``jit`` or ``inline`` (the one home of
their options). numba compiles a kernel on its first call and caches the machine code on disk
(``NUMBA_CACHE_DIR`` when set, else beside the package or in the user's cache directory), so the
first command after an install pays the compile: some 30 s of CPU for the filter's call tree
(issue 14), where a small log then runs in a fraction of a second. A small job runs faster as
Python: the same functions, interpreted, with numpy in place of the element loops of the few
small linear algebra primitives (``interpreted_as``).

``kernels_for(work, kernel)`` is the choice, made by the code that knows how big a job is (the
filter's and the dead reckoning's drivers, the gyro integration of ``gins align``, the pipeline
for its filters together): within the block the thread runs the kernels as Python if the compile
cache of ``kernel`` is cold and the job is small (``work`` epochs, with those this process already
ran as Python, at most ``INTERPRET_MAX_WORK``), else compiled as always. ``GINS_JIT`` sets it for a
process: ``auto`` (the default: the rule above), ``1``/``on`` (always compile), ``0``/``off``
(always interpret). Both ways give the same numbers to rounding (numpy's sums run in another
order; a diverging filter parts them): tests/test_kernels.py.

The Python mode is the thread's own (another thread, compiling or running kernels beside it, does
not see it) and changes no module: the code that calls a kernel from Python calls ``impl(kernel)``,
the kernel itself or, in the Python mode, its stand-in (``python``): the numpy twin, else a copy of
the kernel's Python function whose globals name the stand-ins of the kernels it calls (and of the
gins modules it reaches them through). Work handed to another thread carries the mode with it
(``carried``).
"""

from __future__ import annotations

import logging
import os
import threading
import types
from contextlib import contextmanager

import numba
from numba.core.dispatcher import Dispatcher

OPTIONS = {"cache": True, "fastmath": False, "nogil": True, "no_cfunc_wrapper": True}
jit = numba.njit(**OPTIONS)
# compiled into its one caller (numba IR inlining): not a library of its own that every caller up
# the chain re-optimizes and re-emits (first-run compile time)
inline = numba.njit(**OPTIONS, inline="always")

ENV = "GINS_JIT"
# interpreted, the INS filter runs some 0.7-2.4 ms per epoch (15-21 states, an update every epoch
# at the most); compiled, its first call costs some 30 s: below this a first job stays under a few
# seconds of Python
INTERPRET_MAX_WORK = 3000

_TWINS: dict = {}       # a kernel's Python function -> its numpy twin
_STANDINS: dict = {}    # a kernel's Python function -> its copy on the stand-ins' globals
_SHADOWS: dict = {}     # id of a module's globals -> the same with the kernels' stand-ins
_HOLDS: dict = {}       # a module's name -> whether it binds kernels
_SPENT: dict = {}       # a central kernel's Python function -> the work run as Python in this process
_LOCAL = threading.local()
log = logging.getLogger(__name__)


def interpreted_as(twin):
    """Decorator of a kernel: ``twin`` (a plain numpy function of the same arguments, result and
    effect on them) runs in its place in the Python mode, where the kernel's element loops would
    be slow."""
    def register(kernel):
        _TWINS[getattr(kernel, "py_func", kernel)] = twin   # NUMBA_DISABLE_JIT: a plain function
        return kernel
    return register


def python(kernel, twin: bool = True):
    """The Python callable that stands for ``kernel`` (a numba dispatcher, or its plain function
    under ``NUMBA_DISABLE_JIT``) in the Python mode: its numpy twin (unless ``twin`` is False),
    else a copy of its Python function on globals whose kernels are stand-ins too (``_shadow``),
    so that nothing it calls is compiled."""
    func = kernel.py_func if isinstance(kernel, Dispatcher) else kernel
    if twin and func in _TWINS:
        return _TWINS[func]
    standin = _STANDINS.get(func)
    if standin is None:
        standin = types.FunctionType(func.__code__, _shadow(func.__globals__), func.__name__, func.__defaults__,
                                     func.__closure__)
        standin.__kwdefaults__ = func.__kwdefaults__
        standin.__qualname__, standin.__doc__ = func.__qualname__, func.__doc__
        _STANDINS[func] = standin
    return standin


def _standin_value(value):
    if isinstance(value, Dispatcher):
        return python(value)
    if isinstance(value, types.ModuleType) and _holds_kernels(value):
        return _ShadowModule(value)
    return value


def _holds_kernels(module: types.ModuleType) -> bool:
    """True for a module that binds a numba dispatcher (gins' kernel modules; not numpy)."""
    held = _HOLDS.get(module.__name__)
    if held is None:
        held = _HOLDS[module.__name__] = any(isinstance(v, Dispatcher) for v in vars(module).values())
    return held


def _shadow(namespace: dict) -> dict:
    """A copy of a module's globals with each kernel replaced by its stand-in and each module that
    binds kernels by a ``_ShadowModule`` (made once per module; registered before it is filled, so that kernels
    calling each other across modules resolve)."""
    shadow = _SHADOWS.get(id(namespace))
    if shadow is None:
        shadow = dict(namespace)
        _SHADOWS[id(namespace)] = shadow
        for name, value in namespace.items():
            shadow[name] = _standin_value(value)
    return shadow


class _ShadowModule:
    """A module of kernels seen from a stand-in: its kernels' stand-ins for its kernels (``ins.inject``
    in a kernel that reaches the INS step's pieces through their module)."""

    def __init__(self, module: types.ModuleType):
        self._module = module

    def __getattr__(self, name: str):
        value = _standin_value(getattr(self._module, name))
        setattr(self, name, value)
        return value


def interpreting() -> bool:
    """True inside a Python-mode block of this thread (``kernels_for`` chose Python)."""
    return getattr(_LOCAL, "depth", 0) > 0


def _decided() -> bool:
    return getattr(_LOCAL, "decided", 0) > 0


def impl(kernel):
    """What a call of ``kernel`` from Python runs: ``kernel`` itself, or in the Python mode its
    stand-in (``python``)."""
    return python(kernel) if interpreting() else kernel


def carried(func):
    """``func`` to be run by another thread in this thread's mode (the work of one job handed to a
    helper thread: the Python mode is a thread's own)."""
    if not interpreting():
        return func

    def run(*args, **kwargs):
        with _python_mode():
            return func(*args, **kwargs)
    return run


_SETTINGS = {"auto": "auto", "": "auto", "1": "on", "on": "on", "yes": "on", "true": "on",
             "0": "off", "off": "off", "no": "off", "false": "off"}


def setting() -> str:
    """``GINS_JIT`` as one of ``auto``, ``on``, ``off`` (anything else: ``auto``, with a warning);
    ``off`` under numba's own ``NUMBA_DISABLE_JIT=1`` (no kernel is compiled then)."""
    if numba.config.DISABLE_JIT:
        return "off"
    v = os.environ.get(ENV, "auto").strip().lower()
    if v not in _SETTINGS:
        log.warning("%s=%s is not one of auto, on, off: auto", ENV, v)
    return _SETTINGS.get(v, "auto")


def is_cached(kernel) -> bool:
    """True if numba's disk cache holds machine code of ``kernel`` for this machine (any signature),
    read from the cache's index as numba reads it (a stale index, of another source, is empty).
    True when it cannot tell (no cache, an unreadable index): then compile, as numba would."""
    try:
        index = kernel._cache._cache_file._load_index()
        magic = kernel.targetctx.codegen().magic_tuple()
    except Exception:   # numba's internals moved, or no cache: numba's own behaviour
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
def _python_mode():
    _LOCAL.depth = getattr(_LOCAL, "depth", 0) + 1
    try:
        yield
    finally:
        _LOCAL.depth -= 1


@contextmanager
def kernels_for(work: int, kernel, max_work: int = INTERPRET_MAX_WORK):
    """Within the block this thread runs the kernels as ``choose(work, kernel, max_work)`` says; a
    nested block keeps the outer block's choice, either way (the pipeline decides for its three
    filters together: two of them as Python and the third compiled would pay for both).
    ``max_work``: the job size (in the caller's steps: epochs, samples) whose Python run costs
    about what compiling ``kernel``'s call tree does."""
    if _decided():
        yield
        return
    as_python = choose(work, kernel, max_work)
    _LOCAL.decided = 1
    try:
        if as_python:
            with _python_mode():
                yield
        else:
            yield
    finally:
        _LOCAL.decided = 0
