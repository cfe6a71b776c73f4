"""Mast pointing (SPEC §4-5): the solvers and the per-command error prediction.

Shared by the aim stage, the next-station advice and the error analysis:
``naive`` (rotation-only baseline), ``paper`` (the paper's alternating method,
the reference), ``newton`` and ``solve`` (the production solver with the
refusals of SPEC §4), ``uncertainty`` (predicted 3-sigma and block margins).

May import: ``pipeline.errors``, ``geometry``, ``cameras``, ``inputs``, ``rover``.
"""

from .solve import AimSolution, aim_target, solve_batch

__all__ = ["AimSolution", "aim_target", "solve_batch"]
