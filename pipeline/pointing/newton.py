"""Production mast solver: Newton on the 2-D pixel residual with the exact Jacobian.

Residual r(q) = project(p_cam(q)) - aim, q = (yaw, pitch) in radians; the
Jacobian is d(u,v)/d(p_cam) . d(p_cam)/dq, both analytic (pipeline.cameras,
pipeline.geometry.kinematics).  Fully vectorised over targets: each row is an
independent 2x2 Newton problem, solved in closed form.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from pipeline.cameras.pinhole import PinholeCamera
from pipeline.geometry.kinematics import KinematicChain


@dataclass
class NewtonBatch:
    """Per-target results: angles (rad), iterations, final residual (px), camera-frame point (m)."""

    q: np.ndarray  # (N, 2)
    iterations: np.ndarray  # (N,)
    residual_px: np.ndarray  # (N,)
    converged: np.ndarray  # (N,) bool
    p_cam: np.ndarray  # (N, 3)
    uv: np.ndarray  # (N, 2)


def newton_solve(chain: KinematicChain, cam: PinholeCamera, p_rover: np.ndarray, aim_uv: np.ndarray,
                 q0: np.ndarray, tol_px: float = 1e-3, max_iter: int = 20, max_step_rad: float = np.deg2rad(20.0)) -> NewtonBatch:
    """Solve each row of ``p_rover`` (N, 3) to land at ``aim_uv`` ((2,) or (N, 2)) from ``q0`` (N, 2)."""
    p_rover = np.atleast_2d(np.asarray(p_rover, dtype=float))
    n = p_rover.shape[0]
    aim = np.broadcast_to(np.asarray(aim_uv, dtype=float), (n, 2))
    q = np.array(q0, dtype=float, copy=True).reshape(n, 2)
    iters = np.zeros(n, dtype=int)
    res = np.full(n, np.inf)
    p_cam = np.zeros((n, 3))
    uv = np.zeros((n, 2))
    active = np.arange(n)
    for it in range(max_iter + 1):
        if active.size == 0:
            break
        pc, Jp = chain.points(p_rover[active], q[active], with_jacobian=True)
        front = pc[:, 2] > 1e-9
        pcs = np.where(front[:, None], pc, np.array([0.0, 0.0, 1.0]))
        uvs, Juv = cam.project(pcs, jacobian=True)
        r = uvs - aim[active]
        rn = np.where(front, np.hypot(r[:, 0], r[:, 1]), np.inf)
        p_cam[active] = pc
        uv[active] = uvs
        res[active] = rn
        done = rn <= tol_px
        iters[active] = it
        if it == max_iter:
            break
        keep = ~done & front
        active = active[keep]
        if active.size == 0:
            break
        J = np.einsum("nij,njk->nik", Juv[keep], Jp[keep])
        rk = r[keep]
        a, b, c, d = J[:, 0, 0], J[:, 0, 1], J[:, 1, 0], J[:, 1, 1]
        det = a * d - b * c
        det = np.where(np.abs(det) < 1e-12, 1e-12, det)
        step = np.stack([(d * rk[:, 0] - b * rk[:, 1]) / det, (-c * rk[:, 0] + a * rk[:, 1]) / det], axis=1)
        norm = np.abs(step).max(axis=1)
        scale = np.minimum(1.0, max_step_rad / np.maximum(norm, 1e-300))
        q[active] -= step * scale[:, None]
    converged = np.isfinite(res) & (res <= tol_px) & (p_cam[:, 2] > 0)
    return NewtonBatch(q, iters, res, converged, p_cam, uv)
