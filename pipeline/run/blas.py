"""One BLAS thread for a block of small dense products (the displacement's bundle: its normal equations).

The bundle's products (a few thousand rows by some 70 columns) are small for OpenBLAS's threads: on a
machine whose cores are busy, its second thread spin-waits for a core, and ``J^T J`` takes 20-40 times
as long as on one thread (``benchmarks/bench_displacement.py``; measured 0.05 s against 1.2 s per
adjustment).  OpenBLAS splits a product's output between its threads, each element summed whole by one
thread: the results are the same bits on one thread.  The OpenBLAS libraries the process has loaded
(numpy's, scipy's) are found in ``/proc/self/maps`` and set through their ``*_set_num_threads*`` entry
points (what ``threadpoolctl`` does); where there is none, nothing changes.
"""

from __future__ import annotations

import ctypes
import re
from contextlib import contextmanager
from functools import lru_cache

_NAMES = ("openblas_set_num_threads", "scipy_openblas_set_num_threads64_", "openblas_set_num_threads64_")


@lru_cache(maxsize=1)
def _openblas() -> tuple:
    """(set, get) entry points of every OpenBLAS loaded in this process (looked up once: the libraries are
    loaded at numpy's and scipy's import, before any caller)."""
    try:
        with open("/proc/self/maps") as f:
            paths = sorted(set(re.findall(r"(/\S*openblas\S*\.so[.\d]*)", f.read())))
    except OSError:
        return ()
    out = []
    for p in paths:
        try:
            lib = ctypes.CDLL(p)
        except OSError:
            continue
        for name in _NAMES:
            get = name.replace("set_num", "get_num")
            if hasattr(lib, name) and hasattr(lib, get):
                out.append((getattr(lib, name), getattr(lib, get)))
                break
    return tuple(out)


@contextmanager
def one_blas_thread():
    """Run the block with OpenBLAS on one thread; its thread counts as they were after."""
    libs = _openblas()
    before = []
    for set_, get in libs:
        before.append(int(get()))
        set_(1)
    try:
        yield
    finally:
        for (set_, _), n in zip(libs, before):
            set_(n)
