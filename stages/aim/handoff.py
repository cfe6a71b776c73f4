"""Cross-station hand-off: a target picked at an earlier station, re-aimed from this one.

The target's site point (the earlier station's pick) is re-localised at this
station (:mod:`.relocalise`): through the pose the displacement measured it
lands on this station's DEM (built with its telemetry pose), whose height
there is fused with the earlier one; its uncertainty in the rover frame
combines that with the displacement covariance.  Then it is solved like any
other target, the visibility over this station's DEM with a tolerance from
the target's and the DEM's sigma.

Across a traverse (:func:`traverse_handoff_command`): a target catalogued at any earlier station arrives through
the connection the traverse's core chose (a direct registration or the pose graph's joint marginal), and its
position is re-identified on this station's DOM (:mod:`.reidentify`) so that it comes from the nearer view; the
target's block must hold its 3-sigma, and every refusal names the chain.
"""

from __future__ import annotations

import numpy as np

from pipeline.errors import TargetRefused
from pipeline.geometry.frames import invert_T, skew, transform_points
from pipeline.inputs.targets import BlockSpec, Target
from pipeline.products.context import BuiltStation
from pipeline.products.results import Command, PickedTarget
from pipeline.products.terrain import TerrainProducts

from .plan import plan_command
from .reidentify import DEFAULT_REID, Reidentified, ReidSettings, reidentify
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


def _block_of(built: BuiltStation, picked: PickedTarget):
    return built.block(picked.block)


def _at_reidentified(built: BuiltStation, found: Reidentified, T_site_rover_corr: np.ndarray) -> Relocalised | None:
    """The target where this station's own view puts it: the re-identified DOM position on this station's DEM
    (its height there), in this rover's frame -- no pose between stations in its covariance (None: no height)."""
    terrain, T_dem = built.terrain(), built.T_site_rover
    n, e = (float(x) for x in found.ne_m)
    at = terrain.surface_at(n, e)
    if not np.isfinite(at.height_m):
        return None
    sz = at.sigma_z_m if np.isfinite(at.sigma_z_m) else 0.05
    g = _slope_vec(terrain, n, e)
    cov_dem = np.zeros((3, 3))
    cov_dem[:2, :2] = found.cov2_m2
    cov_dem[2, 2] = sz**2 + float(g @ found.cov2_m2 @ g)
    p_dem = np.array([n, e, -at.height_m])
    p_rover = transform_points(invert_T(T_dem), p_dem)
    Rd = T_dem[:3, :3]
    cov_rover = Rd.T @ cov_dem @ Rd
    Rc = T_site_rover_corr[:3, :3]
    det = {"reidentified": found.detail, "position_from": "this station's DOM (re-identified) and DEM",
           "new_dem_down_m": float(-at.height_m), "sigma_down_m": float(np.sqrt(cov_dem[2, 2]))}
    return Relocalised(transform_points(T_site_rover_corr, p_rover), p_rover, Rc @ cov_rover @ Rc.T, cov_rover, det)


def _slope_vec(terrain, n: float, e: float, step_m: float = 0.1) -> np.ndarray:
    hn = terrain.height_at(np.array([n - step_m, n + step_m]), np.array([e, e]))
    he = terrain.height_at(np.array([n, n]), np.array([e - step_m, e + step_m]))
    g = np.array([hn[1] - hn[0], he[1] - he[0]]) / (2 * step_m)
    return g if np.all(np.isfinite(g)) else np.zeros(2)


def traverse_handoff_command(built: BuiltStation, picked: PickedTarget, *, p_site: np.ndarray,
                             T_site_rover_corr: np.ndarray, cov6: np.ndarray, chain: str, from_station: str,
                             source_terrain: TerrainProducts | None = None, T_site_source_dem: np.ndarray | None = None,
                             source_range_m: float | None = None, reid: ReidSettings | None = DEFAULT_REID) -> tuple[Command, Relocalised]:
    """The command for a target catalogued at an earlier station of a traverse, handed to ``built`` through a
    connection (:mod:`pipeline.traverse.handoff`) whose chain ``chain`` names; TargetRefused naming the chain.

    ``p_site``: the catalogued point in the hand-off's frame ("site": this station's site frame), moved there
    through the connection; ``T_site_rover_corr`` +- ``cov6`` ([rad, m], site axes): this station's pose in it
    through the connection (the earlier station exact).  The target's ROI block (its own, else the rover's
    default 2x3) must hold the predicted 3-sigma: a hand-off is refused (``block_3sigma``) where it does not.

    Re-identification (``reid``; None: not tried): the earlier station's DOM patch around the target
    (``source_terrain``, its DEM frame mapped into site by ``T_site_source_dem``; ``source_range_m`` its rover's
    range to the target) is sought on this station's DOM
    (:mod:`.reidentify`); found, the target's position is this station's view of it; ambiguous, the catalogue
    position is used and the command's detail (or the refusal) says so."""
    terrain, T_dem = built.terrain(), built.T_site_rover
    p_site = np.asarray(p_site, float)
    cov6 = np.asarray(cov6, float)
    loc, why, det_reid = None, "not tried", {}
    if reid is not None and source_terrain is not None and T_site_source_dem is not None:
        T_dem_site = T_dem @ invert_T(T_site_rover_corr)
        # the predicted position's horizontal covariance on this DEM: the pick's sigma and the connection's share
        R = T_site_rover_corr[:3, :3].T
        v = p_site - T_site_rover_corr[:3, 3]
        J = np.hstack([R @ skew(v), -R])
        Rd = T_dem[:3, :3]
        cov_pred = Rd @ (J @ cov6 @ J.T + picked.sigma_m**2 * np.eye(3)) @ Rd.T
        p_src = transform_points(invert_T(T_site_source_dem), p_site)
        found = reidentify(source_terrain, p_src, terrain, T_dem_site @ T_site_source_dem, cov_pred[:2, :2], reid,
                           range_from_m=source_range_m)
        why = found.reason
        if found.found:
            loc = _at_reidentified(built, found, T_site_rover_corr)
            if loc is None:
                why = "re-identified, but this station's DEM has no height there"
        else:
            why = f"not used ({found.reason}): the catalogue position is kept"
            det_reid = found.detail
    if loc is None:
        loc = relocalise(terrain, p_site, picked.sigma_m, T_site_rover_corr, cov6, T_dem)
        loc.detail["position_from"] = "the catalogue (moved through the chain); height re-measured on this DEM"
        if det_reid:
            loc.detail["reidentified"] = det_reid
    loc.detail.update(reidentification=why, chain=chain, from_station=from_station)
    t = Target(id=picked.id, rover_m=tuple(float(x) for x in loc.rover_m), range_m=picked.range_m,
               block=BlockSpec(**picked.block) if picked.block else None,
               bands_nm=tuple(picked.bands_nm) if picked.bands_nm else None, note=picked.note)
    try:
        cmd = plan_command(built.model, t, T_site_rover_corr, built.settings, built.current_mast_deg,
                           flow="cross_station", block_override=_block_of(built, picked),
                           visibility=dem_visibility(built.model, terrain, T_dem, loc.sigma_m),
                           target_cov_m2=loc.cov_rover_m2, picked_by="catalogue")
    except TargetRefused as exc:
        raise TargetRefused(exc.target_id, exc.check, f"{exc.reason}; handed over from station {from_station} "
                            f"through {chain}; re-identification: {why}") from None
    cmd = cmd.model_copy(update={"advice": f"handed over from station {from_station} through {chain}; "
                                           f"re-identification: {why}"})
    return cmd, loc
