"""Mast pointing (SPEC §4-5): the solvers and the per-command error prediction.

Shared by the aim stage, the next-station advice and the error analysis:
``naive`` (rotation-only baseline), ``paper`` (the paper's alternating method,
the reference), ``newton`` and ``solve`` (the production solver with the
refusals of SPEC §4), ``uncertainty`` (predicted 3-sigma and block margins).

Solvers (from the user guide)

* `pipeline/pointing/newton.py` — production: Newton on the 2-D pixel residual with
  the exact Jacobian, vectorised, aims at any pixel, chooses among solutions
  inside the limits the one nearest the current mast state.
* `pipeline/pointing/paper.py` — the paper's alternating pitch/yaw iteration, kept as
  the reference.
* `pipeline/pointing/naive.py` — rotation-only pointing (camera on the axes, no
  misalignment), the baseline the paper replaces.

`make bench` (or `benchmarks/bench_solver.py`) prints iterations, time per
solve, residuals, the naive method's miss and the batch throughput.

May import: ``pipeline.errors``, ``geometry``, ``cameras``, ``inputs``, ``rover``.
"""

from .solve import AimSolution, aim_target, solve_batch

__all__ = ["AimSolution", "aim_target", "solve_batch"]
