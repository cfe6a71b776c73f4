"""Mast solving (SPEC §4): naive baseline, the paper's iterative reference, Newton production solver."""

from .solve import AimSolution, aim_target, solve_batch

__all__ = ["AimSolution", "aim_target", "solve_batch"]
