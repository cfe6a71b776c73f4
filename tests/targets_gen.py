"""Seeded random targets on the ground plane around the rover (shared by tests and benchmarks)."""

import numpy as np


def ground_targets(model, n: int, seed: int = 0, r_min: float = 1.5, r_max: float = 15.0, plane_x_m: float = -0.3):
    """``n`` points on the plane X = plane_x_m, at horizontal distance r_min..r_max from the
    yaw axis, at all bearings (uniform in area)."""
    rng = np.random.default_rng(seed)
    r = np.sqrt(rng.uniform(r_min**2, r_max**2, n))
    th = rng.uniform(-np.pi, np.pi, n)
    axis = model.T_rover("mast_yaw")[:3, 3]
    return np.column_stack([np.full(n, plane_x_m), axis[1] + r * np.sin(th), axis[2] + r * np.cos(th)])
