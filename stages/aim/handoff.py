"""Cross-station hand-off: a target picked at an earlier station, re-aimed from this one.

The target's site point (the earlier station's pick) is re-localised at this
station (:mod:`.relocalise`): through the pose the displacement measured it
lands on this station's DEM (built with its telemetry pose), whose height
there is fused with the earlier one; its uncertainty in the rover frame
combines that with the displacement covariance.  Then it is solved like any
other target, the visibility over this station's DEM with a tolerance from
the target's and the DEM's sigma.
"""

from __future__ import annotations

import numpy as np

from pipeline.inputs.targets import BlockSpec, Target
from pipeline.products.context import BuiltStation
from pipeline.products.results import Command, PickedTarget

from .plan import plan_command
from .relocalise import Relocalised, relocalise
from .visibility import dem_visibility


def handoff_command(built: BuiltStation, picked: PickedTarget, p_site: np.ndarray, T_site_rover_corr: np.ndarray,
                    cov6: np.ndarray) -> tuple[Command, Relocalised]:
    """The command for ``picked`` (site point ``p_site``, m) from the rover at ``T_site_rover_corr``, and the
    re-localised target, at the station ``built`` (its DEM, built with its telemetry pose ``built.T_site_rover``).

    ``cov6`` is the displacement covariance over [rotation vector (rad), translation (m)] in site.
    """
    terrain, T_site_rover_dem = built.terrain(), built.T_site_rover
    loc = relocalise(terrain, np.asarray(p_site, float), picked.sigma_m, T_site_rover_corr, np.asarray(cov6, float),
                     T_site_rover_dem)
    t = Target(id=picked.id, rover_m=tuple(float(x) for x in loc.rover_m), range_m=picked.range_m,
               block=BlockSpec(**picked.block) if picked.block else None,
               bands_nm=tuple(picked.bands_nm) if picked.bands_nm else None, note=picked.note)
    cmd = plan_command(built.model, t, T_site_rover_corr, built.settings, built.current_mast_deg, flow="cross_station",
                       visibility=dem_visibility(built.model, terrain, T_site_rover_dem, loc.sigma_m),
                       target_cov_m2=loc.cov_rover_m2, picked_by="catalogue")
    return cmd, loc
