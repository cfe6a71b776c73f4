"""Plan a station's targets over its rebuilt terrain: pick, decide the flow, check visibility, solve.

Same-station flow when the MSCam-to-target distance is inside the target's
allowed range; otherwise the target is refused here with cross-station advice
(where to drive), and is handed off from the next station (``handoff``).
"""

from __future__ import annotations

import numpy as np

from pipeline.catalogue import Catalogue
from pipeline.errors import TargetRefused
from pipeline.frames import transform_points
from pipeline.rover_model import RoverModel
from pipeline.settings import Settings
from pipeline.station import Station
from pipeline.targets import Target
from pipeline.terrain_products import TerrainProducts
from pipeline.workspace import Workspace
from stages.aim.plan import plan_command
from stages.pick.picking import pick, to_catalogue

from .next_station import advice_text, suggest_station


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
    """Visibility check over a DEM built with ``T_site_rover_dem`` (targets/cameras given in the rover frame).

    With the target's sigma, the tolerance comes from it and the DEM's sigma (``visibility_tol_m``).
    """

    def check(p_rover, yaw_deg, pitch_deg):
        T_cam = T_site_rover_dem @ model.T_rover(model.mscam.frame, yaw_deg, pitch_deg)
        p = transform_points(T_site_rover_dem, p_rover)
        if sigma_target_m is None:
            return terrain.visibility(T_cam[:3, 3], p)
        return terrain.visibility(T_cam[:3, 3], p, tol_m=visibility_tol_m(terrain, T_cam[:3, 3], p, sigma_target_m))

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
            pt = pick(t, station, ws, model, terrain, force=force)
        except TargetRefused as exc:
            refused.append({"target_id": t.id, "check": exc.check, "reason": exc.reason, "advice": None})
            continue
        to_catalogue(cat, station.id, pt)
        tt = pt.as_target()
        vis = dem_visibility(model, terrain, T, pt.sigma_m)
        try:
            commands.append(plan_command(model, tt, T, settings, current_deg, visibility=vis, picked_by=pt.picked_by))
        except TargetRefused as exc:
            advice = None
            if exc.check == "science_range":
                s = suggest_station(model, terrain, pt.site_ned_m, pt.range_m, T[:2, 3], aim_px, T_site_current=T,
                                    current_pairs=[(p.yaw_deg, p.pitch_deg) for p in station.navcam.pairs],
                                    ds=settings.displacement)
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
    from stages.displacement.relocalise import relocalise

    # re-localised on the new DEM at the corrected pose: height fused, sigma with the displacement covariance
    terrain_to = TerrainProducts.load(ws_to.root)
    loc = relocalise(terrain_to, np.array(last["site_ned_m"], float), float(last["sigma_m"]), displacement.T_site_rover,
                     displacement.cov, station_to.T_site_rover())
    p_site, p_rover, cov = loc.site_ned_m, loc.rover_m, loc.cov_rover_m2
    vis = dem_visibility(model, terrain_to, station_to.T_site_rover(), loc.sigma_m)
    t = Target(id=target_id, rover_m=tuple(float(x) for x in p_rover), range_m=tuple(rec["range_m"]),
               bands_nm=tuple(rec["bands_nm"]) if rec["bands_nm"] else None, note=rec["note"])
    cmd = plan_command(model, t, station_to.T_site_rover(), settings, current_deg, flow="cross_station", visibility=vis,
                       target_cov_m2=cov, picked_by="catalogue")
    # the site coordinates of a handed-off target are those of the first station's frame (the site)
    cmd["target"]["site_ned_m"] = [float(x) for x in p_site]
    cat.add(target_id, station_to.id, p_site, float(np.sqrt(np.trace(cov) / 3)), "handoff", rec["range_m"],
            detail={"from_station": last["station"], "rover_m": [float(x) for x in p_rover], "relocalised": loc.detail})
    cat.close()
    return cmd
