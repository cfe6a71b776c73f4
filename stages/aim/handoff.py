"""Cross-station hand-off: a target picked at an earlier station, re-aimed from this one.

The target's site point (the earlier station's pick) is expressed in this
station's rover frame through the pose the displacement measured; its
uncertainty in the rover frame combines the pick's sigma with the
displacement covariance; then it is solved like any other target, with the
visibility over this station's DEM (built with its telemetry pose).
"""

from __future__ import annotations

import numpy as np

from pipeline.frames import invert_T, skew, transform_points
from pipeline.results import Command, PickedTarget
from pipeline.rover_model import RoverModel
from pipeline.settings import Settings
from pipeline.targets import BlockSpec, Target
from pipeline.terrain_products import TerrainProducts

from .plan import plan_command
from .visibility import dem_visibility


def handoff_command(picked: PickedTarget, p_site: np.ndarray, T_site_rover_corr: np.ndarray, cov6: np.ndarray,
                    model: RoverModel, settings: Settings, terrain: TerrainProducts, T_site_rover_dem: np.ndarray,
                    current_deg) -> Command:
    """The command for ``picked`` (site point ``p_site``, m) from the rover at ``T_site_rover_corr``.

    ``cov6`` is the displacement covariance over [rotation vector (rad), translation (m)] in site;
    ``T_site_rover_dem`` the telemetry pose this station's DEM was built with.
    """
    p_rover = transform_points(invert_T(T_site_rover_corr), p_site)
    R = T_site_rover_corr[:3, :3].T
    v = p_site - T_site_rover_corr[:3, 3]
    J = np.hstack([R @ skew(v), -R])  # d p_rover / d (rotation vector, translation) of T_site_rover
    cov = R @ (np.eye(3) * picked.sigma_m**2) @ R.T + J @ np.asarray(cov6, float) @ J.T
    t = Target(id=picked.id, rover_m=tuple(float(x) for x in p_rover), range_m=picked.range_m,
               block=BlockSpec(**picked.block) if picked.block else None,
               bands_nm=tuple(picked.bands_nm) if picked.bands_nm else None, note=picked.note)
    return plan_command(model, t, T_site_rover_corr, settings, current_deg, flow="cross_station",
                        visibility=dem_visibility(model, terrain, T_site_rover_dem), target_cov_m2=cov,
                        picked_by="catalogue")
