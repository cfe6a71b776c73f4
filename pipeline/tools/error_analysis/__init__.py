"""Monte Carlo aiming-error maps over the ground plane (SPEC §5, the paper's Figs. 7-8).

May import: the core only (never ``stages``, another tool or the app).
"""

from .montecarlo import ErrorMaps, error_maps

__all__ = ["ErrorMaps", "error_maps"]
