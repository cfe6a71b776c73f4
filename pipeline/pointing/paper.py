"""The paper's iterative mast solver (Lu et al. 2023, §3.2), kept as the reference.

Step 1: the zero-position solution: the target's yaw and pitch angles seen in
the ``mast_pitch`` frame with the mast at zero.  Step 2: while either image
offset exceeds eps, update pitch by the target's pitch angle seen in the
camera (lens) frame, then yaw by its yaw angle seen in the camera frame, each
at the current state.  "Angle seen in the camera frame" is the signed angle,
about the joint axis expressed in the camera frame, from the aim ray to the
target (the aim ray is the optical axis in the paper; any aim pixel here).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from pipeline.geometry.frames import transform_points
from pipeline.rover.model import RoverModel


@dataclass
class PaperResult:
    yaw_rad: float
    pitch_rad: float
    iterations: int
    residual_px: float
    converged: bool


def _signed_angle(axis: np.ndarray, a: np.ndarray, b: np.ndarray) -> float:
    """Signed angle about ``axis`` from ``a`` to ``b`` after projection onto the plane normal to it."""
    a_ = a - (a @ axis) * axis
    b_ = b - (b @ axis) * axis
    return float(np.arctan2(axis @ np.cross(a_, b_), a_ @ b_))


def paper_solve(model: RoverModel, p_rover: np.ndarray, aim_uv, eps_px: float = 1e-2, max_iter: int = 200) -> PaperResult:
    """Solve (yaw, pitch) for one rover-frame target (m) so it images at ``aim_uv`` (px)."""
    cam = model.mscam
    chain = model.mscam_chain
    p_rover = np.asarray(p_rover, dtype=float)
    aim = np.asarray(aim_uv, dtype=float)
    ray = cam.unproject(aim[None])[0]
    ax_y = np.array(model.joint_spec("yaw").axis, dtype=float)
    ax_p = np.array(model.joint_spec("pitch").axis, dtype=float)

    # step 1: zero-position solution in the pitch frame
    d = transform_points(model.T("mast_pitch", "rover"), p_rover)
    head_fwd = np.array([0.0, 0.0, 1.0])
    yaw = _signed_angle(ax_y, head_fwd, d)  # about the yaw axis (pitch frame ~ yaw frame at zero)
    pitch = _signed_angle(ax_p, head_fwd, d)

    def residual(y, p):
        pc = chain.points(p_rover[None], np.array([[y, p]]))[0]
        return pc, cam.project(pc[None])[0] - aim

    pc, r = residual(yaw, pitch)
    it = 0
    while (abs(r[0]) > eps_px or abs(r[1]) > eps_px) and it < max_iter:
        it += 1
        ydeg, pdeg = np.rad2deg([yaw, pitch])
        R_cam_pitch = model.T(cam.frame, "mast_pitch", ydeg, pdeg)[:3, :3]
        pitch += _signed_angle(R_cam_pitch @ ax_p, ray, pc)
        pc, r = residual(yaw, pitch)
        ydeg, pdeg = np.rad2deg([yaw, pitch])
        R_cam_yaw = model.T(cam.frame, "mast_yaw", ydeg, pdeg)[:3, :3]
        yaw += _signed_angle(R_cam_yaw @ ax_y, ray, pc)
        pc, r = residual(yaw, pitch)
    converged = bool(abs(r[0]) <= eps_px and abs(r[1]) <= eps_px and pc[2] > 0)
    return PaperResult(yaw, pitch, it, float(np.hypot(*r)), converged)
