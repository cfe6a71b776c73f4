"""Threads for the terrain stages' per-pair work (OpenCV, open3d and GDAL release the GIL)."""

from __future__ import annotations

import os


def pair_threads(n: int) -> int:
    """Threads for per-pair work: ``n``, or (0) the CPUs this process may use, at most 2."""
    return n if n > 0 else max(1, min(2, len(os.sched_getaffinity(0))))
