"""Freed memory given back to the system, so that a long run's resident set does not creep.

A long ``gins process`` frees as much as it allocates, chunk after chunk, but the allocators keep
what is freed: glibc's malloc holds the free chunks of its arenas (one per thread: the filter's,
the window preparation's, the Parquet writer's; large numpy arrays come from them too once its
mmap threshold has risen), pyarrow's pool (mimalloc) its pages. The holes among the live blocks
grow with the run, so that the peak resident set of a 24 h log was some 10-15 % above a 1 h
one's with the same live data (``benchmarks/memory_bench.py``). ``release_free_memory`` hands the
free pages back (``malloc_trim(0)``, which also releases free pages inside the heaps, and the
pool's ``release_unused``); the Parquet writer calls it after each row group.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import logging
import sys
from functools import cache

log = logging.getLogger(__name__)


@cache
def _malloc_trim():
    """glibc's ``malloc_trim``, or None (another C library: musl, macOS, Windows)."""
    if not sys.platform.startswith("linux"):
        return None
    try:
        libc = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6")
        trim = libc.malloc_trim
    except (OSError, AttributeError):
        return None
    trim.argtypes = [ctypes.c_size_t]
    trim.restype = ctypes.c_int
    return trim


def release_free_memory() -> None:
    """Give the allocators' free pages back to the system (glibc malloc, pyarrow's pool when
    pyarrow is loaded); nothing where there is no such call. Costs about a millisecond."""
    try:   # a hint: nothing it meets may fail the output it follows
        pa = sys.modules.get("pyarrow")
        if pa is not None:
            pa.default_memory_pool().release_unused()
        trim = _malloc_trim()
        if trim is not None:
            trim(0)
    except Exception:
        log.debug("release_free_memory failed", exc_info=True)
