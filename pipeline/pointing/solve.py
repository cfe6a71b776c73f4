"""Aim one target or a batch: seeds, Newton, solution choice, the refusals of SPEC §4.

Angles at this API are commanded mast angles in degrees; targets are points in
the ``rover`` frame in metres; pixels are MSCam (u, v).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from pipeline.errors import TargetRefused
from pipeline.inputs.settings import SolverSettings
from pipeline.rover.model import RoverModel

from .naive import naive_angles_rad
from .newton import newton_solve

TWO_PI = 2.0 * np.pi


@dataclass
class AimSolution:
    """A solved command: angles (deg), convergence figures, geometry at the solution."""

    yaw_deg: float
    pitch_deg: float
    iterations: int
    residual_px: float
    aim_px: tuple[float, float]
    predicted_px: tuple[float, float]
    range_m: float
    p_cam_m: np.ndarray
    J_q_px_per_rad: np.ndarray  # d(u,v)/d(yaw,pitch), (2, 2)
    J_p_px_per_m: np.ndarray  # d(u,v)/d(target in rover), (2, 3)
    method: str = "newton"
    alternatives: list[tuple[float, float]] = field(default_factory=list)


def _seeds(model: RoverModel, p: np.ndarray, aim) -> np.ndarray:
    """Initial (yaw, pitch) rad: the naive solution, and the flipped branch if pitch limits allow it."""
    q0 = naive_angles_rad(model, p[None], aim)[0]
    seeds = [q0]
    lo, hi = np.deg2rad(model.limits_deg("pitch"))
    if hi > np.pi / 2 or lo < -np.pi / 2:
        flip = np.array([q0[0] + np.pi, np.sign(q0[1] or 1.0) * np.pi - q0[1]])
        seeds.append(flip)
    return np.array(seeds)


def _yaw_representatives(yaw: float, lo: float, hi: float) -> list[float]:
    """All yaw + 2 pi k inside [lo, hi] (radians): the same physical pose."""
    k0 = np.floor((lo - yaw) / TWO_PI)
    out = []
    for k in range(int(k0), int(k0) + 4):
        y = yaw + k * TWO_PI
        if lo - 1e-12 <= y <= hi + 1e-12:
            out.append(y)
    return out


def local_jacobians(model: RoverModel, p_rover: np.ndarray, yaw_deg: float, pitch_deg: float):
    """p_cam (3,), pixel (2,), d(u,v)/d(yaw,pitch) (2,2) px/rad and d(u,v)/d(p_rover) (2,3) px/m."""
    q = np.deg2rad([[yaw_deg, pitch_deg]])
    pc, Jp = model.mscam_chain.points(np.asarray(p_rover, float)[None], q, with_jacobian=True)
    uv, Juv = model.mscam.project(pc, jacobian=True)
    R_cam_rover = model.T(model.mscam.frame, "rover", yaw_deg, pitch_deg)[:3, :3]
    return pc[0], uv[0], Juv[0] @ Jp[0], Juv[0] @ R_cam_rover


def aim_target(model: RoverModel, p_rover, aim_px, current_deg=(0.0, 0.0),
               settings: SolverSettings | None = None, target_id: str = "target") -> AimSolution:
    """Solve the mast angles that image ``p_rover`` at ``aim_px``; refuse per SPEC §4.

    Raises :class:`TargetRefused` with check ``behind_camera``, ``joint_limits``,
    ``min_range`` or ``convergence``.
    """
    s = settings or SolverSettings()
    p = np.asarray(p_rover, dtype=float).reshape(3)
    if not np.all(np.isfinite(p)):
        raise TargetRefused(target_id, "finite", f"target coordinates {p.tolist()} are not finite")
    aim = np.asarray(aim_px, dtype=float)
    seeds = _seeds(model, p, aim)
    nb = newton_solve(model.mscam_chain, model.mscam, np.repeat(p[None], len(seeds), 0), aim, seeds,
                      tol_px=s.tol_px, max_iter=s.max_iter, max_step_rad=np.deg2rad(s.max_step_deg))
    ylo, yhi = np.deg2rad(model.limits_deg("yaw"))
    plo, phi = np.deg2rad(model.limits_deg("pitch"))
    cur = np.deg2rad(np.asarray(current_deg, dtype=float))
    cands = []
    out_of_limits = []
    for i in np.flatnonzero(nb.converged):
        yaw, pitch = nb.q[i]
        pitch_w = (pitch + np.pi) % TWO_PI - np.pi
        reps = _yaw_representatives(yaw, ylo, yhi) if plo <= pitch_w <= phi else []
        if not reps:
            out_of_limits.append(np.rad2deg([(yaw + np.pi) % TWO_PI - np.pi, pitch_w]))
        for y in reps:
            cands.append((float(np.hypot(y - cur[0], pitch_w - cur[1])), y, pitch_w, int(nb.iterations[i])))
    if not cands:
        if out_of_limits:
            y, pt = out_of_limits[0]
            raise TargetRefused(target_id, "joint_limits",
                                f"the solution yaw {y:.3f} deg, pitch {pt:.3f} deg is outside the limits "
                                f"yaw {list(model.limits_deg('yaw'))}, pitch {list(model.limits_deg('pitch'))} deg")
        if np.all(nb.p_cam[:, 2] <= 0):
            raise TargetRefused(target_id, "behind_camera",
                                f"the target stays behind the MSCam (z = {nb.p_cam[0, 2]:.3f} m in {model.mscam.frame}) at every mast state tried")
        raise TargetRefused(target_id, "convergence",
                            f"no convergence to {s.tol_px} px in {s.max_iter} iterations (residual {np.nanmin(nb.residual_px):.3g} px)")
    cands.sort(key=lambda c: c[0])
    _, yaw, pitch, iters = cands[0]
    ydeg, pdeg = float(np.rad2deg(yaw)), float(np.rad2deg(pitch))
    pc, uv, Jq, JP = local_jacobians(model, p, ydeg, pdeg)
    rng = float(np.linalg.norm(pc))
    cam = model.mscam
    if rng < cam.min_range_m:
        raise TargetRefused(target_id, "min_range",
                            f"the target is {rng:.3f} m from the MSCam, nearer than its minimum imaging distance {cam.min_range_m} m")
    return AimSolution(ydeg, pdeg, iters, float(np.hypot(*(uv - aim))), (float(aim[0]), float(aim[1])),
                       (float(uv[0]), float(uv[1])), rng, pc, Jq, JP,
                       alternatives=[(float(np.rad2deg(c[1])), float(np.rad2deg(c[2]))) for c in cands[1:]])


@dataclass
class BatchSolution:
    """Vectorised results for N targets (angles in degrees)."""

    yaw_deg: np.ndarray
    pitch_deg: np.ndarray
    iterations: np.ndarray
    residual_px: np.ndarray
    converged: np.ndarray
    within_limits: np.ndarray
    range_m: np.ndarray
    p_cam_m: np.ndarray

    @property
    def ok(self) -> np.ndarray:
        return self.converged & self.within_limits


def solve_batch(model: RoverModel, p_rover: np.ndarray, aim_px, current_deg=(0.0, 0.0),
                settings: SolverSettings | None = None) -> BatchSolution:
    """Newton from the naive seed for every row of ``p_rover`` (N, 3); yaw wrapped into limits.

    Among yaw + 360 k representatives inside the limits the one nearest the
    current yaw is chosen.  The flipped branch is not tried here (see aim_target).
    """
    s = settings or SolverSettings()
    p = np.atleast_2d(np.asarray(p_rover, dtype=float))
    q0 = naive_angles_rad(model, p, aim_px)
    nb = newton_solve(model.mscam_chain, model.mscam, p, aim_px, q0, tol_px=s.tol_px, max_iter=s.max_iter,
                      max_step_rad=np.deg2rad(s.max_step_deg))
    ylo, yhi = np.deg2rad(model.limits_deg("yaw"))
    plo, phi = np.deg2rad(model.limits_deg("pitch"))
    cur_y = np.deg2rad(current_deg[0])
    pitch = (nb.q[:, 1] + np.pi) % TWO_PI - np.pi
    yaw = nb.q[:, 0]
    # nearest representative of yaw to the current yaw, then check it is within limits;
    # if not, try the neighbours (one of them may be inside when the limit span > 180 deg)
    base = yaw + TWO_PI * np.round((cur_y - yaw) / TWO_PI)
    best = np.full_like(yaw, np.nan)
    best_d = np.full_like(yaw, np.inf)
    for k in (-1, 0, 1):
        y = base + k * TWO_PI
        ok = (y >= ylo - 1e-12) & (y <= yhi + 1e-12)
        d = np.abs(y - cur_y)
        better = ok & (d < best_d)
        best[better] = y[better]
        best_d[better] = d[better]
    within = np.isfinite(best) & (pitch >= plo) & (pitch <= phi)
    yaw_out = np.where(np.isfinite(best), best, (yaw + np.pi) % TWO_PI - np.pi)
    return BatchSolution(np.rad2deg(yaw_out), np.rad2deg(pitch), nb.iterations, nb.residual_px, nb.converged,
                         within, np.linalg.norm(nb.p_cam, axis=1), nb.p_cam)
