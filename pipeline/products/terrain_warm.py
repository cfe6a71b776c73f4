"""DEM products loaded ahead: one workspace's :class:`TerrainProducts`, with its ray-casting scene built,
held for the next user of byte-identical products (the replay prefetches the next station's terrain while a
report waits on its drawing processes; see :mod:`pipeline.run.idle`).

Per thread (a Dask worker replays chains on threads of one process); at most one held per thread.
"""

from __future__ import annotations

import threading
from pathlib import Path

import numpy as np

from pipeline.products.terrain import TerrainProducts
from pipeline.run.runner import key_of
from pipeline.run.workspace import Workspace

_LOCAL = threading.local()


def _held() -> dict[str, TerrainProducts]:
    if not hasattr(_LOCAL, "held"):
        _LOCAL.held = {}
    return _LOCAL.held


def dem_identity(ws: str | Path) -> str | None:
    """The committed outputs of a workspace's dem stage as one sha256 (their names, sizes and digests from its
    manifest), or None without one: two workspaces with the same identity hold byte-identical DEM products."""
    m = Workspace(ws).manifest("dem")
    if m is None or "outputs" not in m:
        return None
    return key_of(m["outputs"])


def warm(ws: str | Path) -> None:
    """Load a workspace's DEM products and build their ray-casting scene now, for :func:`take_warm`."""
    held = _held()
    held.clear()
    ident = dem_identity(ws)
    if ident is None:
        return
    t = TerrainProducts.load(ws)
    t.cast(np.zeros(3), np.array([[0.0, 0.0, 1.0]]))  # the scene's BVH is built at its first cast
    held[ident] = t


def take_warm(ws: str | Path) -> TerrainProducts | None:
    """The products :func:`warm` loaded ahead if they are byte for byte ``ws``'s (then ``source`` names ``ws``'s
    dem folder, as :meth:`TerrainProducts.load` of ``ws`` would), else None; either way nothing stays held."""
    held = _held()
    ident = dem_identity(ws)
    t = held.pop(ident, None) if ident is not None else None
    held.clear()
    if t is not None:
        t.source = Workspace(ws).stage_dir("dem")
    return t


def drop_warm() -> None:
    """Let go of products loaded ahead and never taken."""
    _held().clear()


def held_count() -> int:
    """How many products this thread holds (0 or 1)."""
    return len(_held())
