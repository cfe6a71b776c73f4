"""Naive rotation-only pointing: the camera assumed on the mast axes, no misalignment.

The practice the paper replaces (lunar-rover style): the boresight is taken to
pass through the mast head centre (the ``mast_pitch`` origin at zero angles)
with ideal axes (yaw about rover X, pitch about the head Y), and the aim pixel
handled as a pure angular offset.  Kept as a baseline for benchmarks.
"""

from __future__ import annotations

import numpy as np

from pipeline.rover.model import RoverModel


def _axis_signs(model: RoverModel) -> tuple[float, float]:
    """Signs of the yaw axis along rover X and of the pitch axis along rover Y at zero."""
    ya = model.T_rover("mast_yaw")[:3, :3] @ np.array(model.joint_spec("yaw").axis)
    pa = model.T_rover("mast_pitch")[:3, :3] @ np.array(model.joint_spec("pitch").axis)
    return float(np.sign(ya[0]) or 1.0), float(np.sign(pa[1]) or 1.0)


def naive_angles_rad(model: RoverModel, p_rover: np.ndarray, aim_uv=None) -> np.ndarray:
    """Rotation-only (yaw, pitch) in radians, shape (N, 2), for rover-frame targets (N, 3)."""
    p = np.atleast_2d(np.asarray(p_rover, dtype=float))
    head = model.T_rover("mast_pitch")[:3, 3]
    d = p - head
    sy, sp = _axis_signs(model)
    yaw = sy * np.arctan2(-d[:, 1], d[:, 2])
    pitch = sp * np.arctan2(d[:, 0], np.hypot(d[:, 1], d[:, 2]))
    if aim_uv is not None:
        cam = model.mscam
        aim = np.broadcast_to(np.asarray(aim_uv, dtype=float), (p.shape[0], 2))
        yaw = yaw + sy * np.arctan((aim[:, 0] - cam.cx_px) / cam.fx_px)
        pitch = pitch + sp * np.arctan((aim[:, 1] - cam.cy_px) / cam.fy_px)
    return np.stack([yaw, pitch], axis=1)
