"""The visibility check of the aim stage: the MSCam's line of sight over the station's DEM."""

from __future__ import annotations

import numpy as np

from pipeline.geometry.frames import transform_points
from pipeline.products.terrain import TerrainProducts
from pipeline.rover.model import RoverModel


def dem_visibility(model: RoverModel, terrain: TerrainProducts, T_site_rover_dem: np.ndarray, target_sigma_m: float = 0.0):
    """Check over a DEM built with ``T_site_rover_dem``: ``check(p_rover, yaw_deg, pitch_deg) -> (ok, reason)``,
    judged against the DEM's sigma_z and the target's own sigma (m) carried along the ray
    (:meth:`TerrainProducts.line_of_sight`); a refusal names the blocker's real height and place."""

    def check(p_rover, yaw_deg, pitch_deg):
        T_cam = T_site_rover_dem @ model.T_rover(model.mscam.frame, yaw_deg, pitch_deg)
        return terrain.visibility(T_cam[:3, 3], transform_points(T_site_rover_dem, p_rover), target_sigma_m)

    return check
