"""Plan a station's targets over its rebuilt terrain: pick, decide the flow, check visibility, solve.

Same-station flow when the MSCam-to-target distance is inside the target's
allowed range; otherwise the target is refused here with cross-station advice
(where to drive), and is handed off from the next station (``handoff``).
"""

from __future__ import annotations

import numpy as np

from pipeline.catalogue import Catalogue
from pipeline.errors import TargetRefused
from pipeline.frames import invert_T, transform_points
from pipeline.rover_model import RoverModel
from pipeline.settings import Settings
from pipeline.station import Station
from pipeline.targets import Target
from pipeline.terrain_products import TerrainProducts
from pipeline.workspace import Workspace
from stages.aim.plan import plan_command
from stages.pick.picking import pick, to_catalogue

from .next_station import advice_text, suggest_station


def dem_visibility(model: RoverModel, terrain: TerrainProducts, T_site_rover_dem: np.ndarray, target_sigma_m: float = 0.0):
    """Visibility check over a DEM built with ``T_site_rover_dem`` (targets/cameras given in the rover frame),
    judged against the DEM's sigma_z and the target's own sigma along the ray."""

    def check(p_rover, yaw_deg, pitch_deg):
        T_cam = T_site_rover_dem @ model.T_rover(model.mscam.frame, yaw_deg, pitch_deg)
        return terrain.visibility(T_cam[:3, 3], transform_points(T_site_rover_dem, p_rover), target_sigma_m)

    return check


def plan_station(station: Station, ws: Workspace, model: RoverModel, settings: Settings, targets: list[Target],
                 current_deg, force: bool = False) -> tuple[list[dict], list[dict]]:
    """Commands and refusals for a station's own targets; picks are written to the catalogue."""
    terrain = TerrainProducts.load(ws.root)
    T = station.T_site_rover()
    cat = Catalogue.of_workspace(ws.root)
    commands, refused = [], []
    aim_px = model.mscam.grid.block(*model.mscam.default_block).centre_px
    for t in targets:
        try:
            pt = pick(t, station, ws, model, terrain, force=force, settings=settings.pick)
        except TargetRefused as exc:
            refused.append({"target_id": t.id, "check": exc.check, "reason": exc.reason, "advice": None})
            continue
        to_catalogue(cat, station.id, pt)
        tt = pt.as_target()
        try:
            vis = dem_visibility(model, terrain, T, pt.sigma_m)
            commands.append(plan_command(model, tt, T, settings, current_deg, visibility=vis, picked_by=pt.picked_by))
        except TargetRefused as exc:
            advice = None
            if exc.check == "science_range":
                s = suggest_station(model, terrain, pt.site_ned_m, pt.range_m, T[:2, 3], aim_px)
                advice = advice_text(s)
            refused.append({"target_id": t.id, "check": exc.check, "reason": exc.reason, "advice": advice})
    cat.close()
    return commands, refused


def handoff_command(target_id: str, ws_from: Workspace, ws_to: Workspace, station_to: Station, model: RoverModel,
                    settings: Settings, displacement, current_deg) -> dict:
    """Re-express a catalogued target at the new station with the corrected pose, then solve (cross-station)."""
    cat = Catalogue.of_workspace(ws_to.root)
    cat.carry_from(ws_from.root)
    rec = cat.target(target_id)
    if rec is None:
        raise TargetRefused(target_id, "catalogue", f"no target {target_id!r} in {ws_from.root}/catalogue.sqlite "
                                                    f"(has {', '.join(cat.ids()) or 'none'})")
    obs = [o for o in rec["history"] if o["station"] != station_to.id]
    if not obs:
        raise TargetRefused(target_id, "catalogue", "the target has no observation from a previous station")
    last = obs[-1]
    p_site = np.array(last["site_ned_m"], float)
    T_corr = displacement.T_site_rover
    p_rover = transform_points(invert_T(T_corr), p_site)
    # uncertainty in the rover frame: the target's own sigma plus the displacement covariance
    R = T_corr[:3, :3].T
    cov_t = np.eye(3) * last["sigma_m"] ** 2
    # d p_rover / d (rotation vector, translation) of T_site_rover
    v = p_site - T_corr[:3, 3]
    from pipeline.frames import skew

    J = np.hstack([R @ skew(v), -R])
    cov = R @ cov_t @ R.T + J @ displacement.cov6 @ J.T
    terrain_to = TerrainProducts.load(ws_to.root)
    vis = dem_visibility(model, terrain_to, station_to.T_site_rover(), float(np.sqrt(np.trace(cov) / 3)))
    t = Target(id=target_id, rover_m=tuple(float(x) for x in p_rover), range_m=tuple(rec["range_m"]),
               bands_nm=tuple(rec["bands_nm"]) if rec["bands_nm"] else None, note=rec["note"])
    cmd = plan_command(model, t, station_to.T_site_rover(), settings, current_deg, flow="cross_station", visibility=vis,
                       target_cov_m2=cov, picked_by="catalogue")
    # the site coordinates of a handed-off target are those of the first station's frame (the site)
    cmd["target"]["site_ned_m"] = [float(x) for x in p_site]
    cat.add(target_id, station_to.id, p_site, float(np.sqrt(np.trace(cov) / 3)), "handoff", rec["range_m"],
            detail={"from_station": last["station"], "rover_m": [float(x) for x in p_rover]})
    cat.close()
    return cmd
