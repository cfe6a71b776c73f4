"""The visibility check of the aim stage: the MSCam's line of sight over the station's DEM."""

from __future__ import annotations

import numpy as np

from pipeline.frames import transform_points
from pipeline.rover_model import RoverModel
from pipeline.terrain_products import TerrainProducts


def visibility_tol_m(terrain: TerrainProducts, origin_site: np.ndarray, target_site: np.ndarray, sigma_target_m: float,
                     k: float = 3.0, max_m: float = 0.5) -> float:
    """How far before the target the line of sight may touch the DEM and still count as clear (m).

    k sigma of the target's height (its own sigma and the DEM's sigma_z there) over the
    sine of the line of sight's elevation: a grazing ray meets a slightly wrong height
    far before the target.  At least 5 cm, at most ``max_m`` and a quarter of the distance: a hit
    farther before the target is an obstacle whatever the sigmas (this tolerance along the ray cannot
    tell how deep the ray runs into the terrain there).
    """
    d = np.asarray(target_site, float) - origin_site
    dist = float(np.linalg.norm(d))
    sz = float(terrain.sigma_at(target_site[0], target_site[1])[0])
    sv = float(np.hypot(sigma_target_m, sz if np.isfinite(sz) else 0.05))
    return float(np.clip(k * sv / max(abs(d[2]) / dist, 0.05), 0.05, max(0.05, min(max_m, 0.25 * dist))))


def dem_visibility(model: RoverModel, terrain: TerrainProducts, T_site_rover_dem: np.ndarray,
                   sigma_target_m: float | None = None):
    """Check over a DEM built with ``T_site_rover_dem``: ``check(p_rover, yaw_deg, pitch_deg) -> (ok, reason)``.

    With the target's sigma (m), the tolerance comes from it and the DEM's sigma (``visibility_tol_m``).
    """

    def check(p_rover, yaw_deg, pitch_deg):
        T_cam = T_site_rover_dem @ model.T_rover(model.mscam.frame, yaw_deg, pitch_deg)
        p = transform_points(T_site_rover_dem, p_rover)
        if sigma_target_m is None:
            return terrain.visibility(T_cam[:3, 3], p)
        return terrain.visibility(T_cam[:3, 3], p, tol_m=visibility_tol_m(terrain, T_cam[:3, 3], p, sigma_target_m))

    return check
