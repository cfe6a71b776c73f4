"""Mast solvers on 1000 seeded ground targets (1.5-15 m, all bearings, plane X = -0.3 m).

Prints, for the production Newton solver and the paper's iterative method:
iterations (median, max), time per solve, residual (px); for the naive
rotation-only method the pixel miss (median, max) and how many targets land
outside the default 2x3-window block; and the vectorised batch throughput
(targets/s) with its ratio to the scalar solver measured in the same run.

    .venv/bin/python benchmarks/bench_solver.py
"""

from __future__ import annotations

import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from pipeline.errors import TargetRefused  # noqa: E402
from pipeline.pointing.naive import naive_angles_rad  # noqa: E402
from pipeline.pointing.paper import paper_solve  # noqa: E402
from pipeline.pointing.solve import aim_target, solve_batch  # noqa: E402
from pipeline.rover.model import RoverModel  # noqa: E402
from tests.targets_gen import ground_targets  # noqa: E402


def main(n: int = 1000, n_batch: int = 200_000) -> dict:
    model = RoverModel.load("zhurong-nominal")
    block = model.mscam.grid.block(2, 3)
    aim = np.array(block.centre_px)
    P = ground_targets(model, n, seed=2026)

    newton_it, newton_res, paper_it, paper_res, reach = [], [], [], [], []
    t0 = time.perf_counter()
    sols = {}
    for i, p in enumerate(P):
        try:
            s = aim_target(model, p, aim)
        except TargetRefused:
            continue
        sols[i] = s
    t_newton = time.perf_counter() - t0
    for i, s in sols.items():
        newton_it.append(s.iterations)
        newton_res.append(s.residual_px)
        reach.append(i)
    t0 = time.perf_counter()
    for i in reach:
        r = paper_solve(model, P[i], aim, eps_px=0.01)
        paper_it.append(r.iterations)
        paper_res.append(r.residual_px)
    t_paper = time.perf_counter() - t0

    # naive: command from the rotation-only model, true pixel from the full chain
    Pr = P[reach]
    qn = naive_angles_rad(model, Pr, aim)
    pc = model.mscam_chain.points(Pr, qn)
    front = pc[:, 2] > 0
    uv = model.mscam.project(np.where(front[:, None], pc, [0, 0, 1]))
    miss = np.where(front, np.hypot(*(uv - aim).T), np.inf)
    inside = np.array([front[k] and block.contains(*uv[k]) for k in range(len(reach))])
    one = model.mscam.grid.block(1, 1, model.mscam.grid.window_of_pixel(*aim))  # the window holding the aim point
    aim1 = np.array(one.centre_px)
    qn1 = naive_angles_rad(model, Pr, aim1)
    uv1 = model.mscam.project(model.mscam_chain.points(Pr, qn1))
    inside1 = np.array([one.contains(*uv1[k]) for k in range(len(reach))])
    rng_m = np.array([sols[i].range_m for i in reach])

    # batch throughput, and the scalar solver as baseline in the same run
    Pb = ground_targets(model, n_batch, seed=7)
    solve_batch(model, Pb[:1000], aim)  # warm-up
    t0 = time.perf_counter()
    b = solve_batch(model, Pb, aim)
    t_batch = time.perf_counter() - t0
    rate = n_batch / t_batch
    scalar_rate = len(sols) / t_newton

    out = {
        "targets": n,
        "reachable": len(reach),
        "newton": {"iter_median": float(np.median(newton_it)), "iter_max": int(np.max(newton_it)),
                   "ms_per_solve": 1e3 * t_newton / len(sols), "residual_px_max": float(np.max(newton_res))},
        "paper": {"iter_median": float(np.median(paper_it)), "iter_max": int(np.max(paper_it)),
                  "ms_per_solve": 1e3 * t_paper / len(reach), "residual_px_max": float(np.max(paper_res))},
        "naive": {"miss_px_median": float(np.median(miss)), "miss_px_max": float(np.max(miss)),
                  "outside_block": int((~inside).sum()), "outside_single_window": int((~inside1).sum()),
                  "miss_px_median_under_4m": float(np.median(miss[rng_m < 4]))},
        "batch": {"targets": n_batch, "targets_per_s": rate, "ok_fraction": float(b.ok.mean()),
                  "residual_px_max": float(b.residual_px[b.ok].max()), "iter_max": int(b.iterations[b.ok].max()),
                  "speedup_vs_scalar": rate / scalar_rate},
    }
    print(f"mast solver benchmark: {n} ground targets 1.5-15 m, all bearings; {len(reach)} reachable within limits")
    print(f"{'method':<10}{'iter med':>9}{'iter max':>9}{'ms/solve':>10}{'max residual px':>17}")
    for k in ("newton", "paper"):
        d = out[k]
        print(f"{k:<10}{d['iter_median']:>9.1f}{d['iter_max']:>9d}{d['ms_per_solve']:>10.3f}{d['residual_px_max']:>17.2e}")
    nv = out["naive"]
    print(f"naive     miss px median {nv['miss_px_median']:.1f}, max {nv['miss_px_max']:.1f}, "
          f"median under 4 m {nv['miss_px_median_under_4m']:.1f}; outside the 2x3 block: {nv['outside_block']} of {len(reach)}, "
          f"outside a single 256-px window aimed at its centre: {nv['outside_single_window']}")
    bt = out["batch"]
    print(f"batch     {bt['targets_per_s']:,.0f} targets/s on {n_batch} targets (max residual {bt['residual_px_max']:.1e} px, "
          f"max iter {bt['iter_max']}); {bt['speedup_vs_scalar']:.0f}x the scalar solver in this run "
          f"({scalar_rate:,.0f} targets/s)")
    print(f"paper/newton time per solve: {out['paper']['ms_per_solve'] / out['newton']['ms_per_solve']:.2f}x")
    return out


if __name__ == "__main__":
    main()
