"""Keep the memory a process frees for its next allocations (glibc's malloc), instead of giving it back.

The pipeline's arrays are large (a navcam image's rays, points and shading are tens to hundreds of MB
each) and short-lived.  glibc serves every allocation above 32 MB by a fresh ``mmap`` and returns it on
``free``, so each new array costs page faults and zeroing of every page: about a quarter of the time of
rendering a synthetic image (``benchmarks/bench_simulator.py`` builds the sample with and without it).
With ``mmap`` off and a high trim threshold, freed blocks stay in the main heap and are reused.  That is the
main thread's heap: glibc's per-thread arenas still map a block larger than their 64 MB heaps afresh, so
large arrays made on worker threads gain nothing.  The resident size stays at the process's peak (it never
shrinks back); the results are the same bytes.  ``MASTAIM_KEEP_FREED_MEMORY=0`` turns it off.
"""

from __future__ import annotations

import ctypes
import os

_M_TRIM_THRESHOLD, _M_TOP_PAD, _M_MMAP_MAX = -1, -2, -4  # mallopt parameters (malloc.h)


def keep_freed_memory() -> bool:
    """Tell glibc's malloc to keep freed memory (no mmap for large blocks, trim above 2 GiB free only);
    False where it is not glibc or turned off by the environment."""
    if os.environ.get("MASTAIM_KEEP_FREED_MEMORY", "1") == "0":
        return False
    try:
        libc = ctypes.CDLL("libc.so.6")
        mallopt = libc.mallopt
    except (OSError, AttributeError):
        return False
    mallopt.argtypes = (ctypes.c_int, ctypes.c_int)
    return bool(mallopt(_M_MMAP_MAX, 0) and mallopt(_M_TRIM_THRESHOLD, 2**31 - 1) and mallopt(_M_TOP_PAD, 64 << 20))
