"""Turn a target as picked (SPEC §8) into a 3-D point in ``site`` with its uncertainty.

By site coordinates or DOM pixel: the height comes from the DEM (bilinear);
cells without data or only hole-filled are refused unless forced.  By navcam
pixel: through that pair's disparity (stereo stage), the point itself.  The
location sigma combines the DEM's expected sigma_z with half a cell.
"""

from __future__ import annotations

import numpy as np

from pipeline.errors import TargetRefused
from pipeline.frames import transform_points
from pipeline.products import load_disparity16, load_rectification
from pipeline.results import PickedTarget
from pipeline.stereo_geometry import points_at_pixels
from pipeline.rover_model import RoverModel
from pipeline.station import Station
from pipeline.targets import Target
from pipeline.terrain_products import TerrainProducts
from pipeline.workspace import Workspace


def _from_dem(tid: str, terrain: TerrainProducts, n: float, e: float, force: bool,
              snap_cells: int = 3, given_down_m: float | None = None) -> tuple[np.ndarray, float, dict]:
    """Height from the DEM at (n, e); if the exact spot has no data (a rock crest on an occlusion
    edge, say) the nearest measured node within ``snap_cells`` is used and reported."""
    h = terrain.height_at(n, e)[0]
    det: dict = {}
    if not np.isfinite(h):
        g = terrain.grid
        i, j = g.ij_of(n, e)
        i0, j0 = int(round(float(i))), int(round(float(j)))
        best = None
        for di in range(-snap_cells, snap_cells + 1):
            for dj in range(-snap_cells, snap_cells + 1):
                a, b = i0 + di, j0 + dj
                if 0 <= a < g.n_north and 0 <= b < g.n_east and np.isfinite(terrain.dem[a, b]):
                    dist = np.hypot(a - i, b - j) * g.cell_m
                    if best is None or dist < best[0]:
                        best = (dist, a, b)
        if best is None and force and given_down_m is not None:
            # forced: keep the coordinates as given; the visibility check still judges the line of sight
            return np.array([n, e, given_down_m]), 0.1, {"height": "as given (no DEM data)", "forced": True}
        if best is None:
            raise TargetRefused(tid, "pick", f"the DEM has no data at site N {n:.2f} E {e:.2f}: the navcams did not "
                                             "see it (hidden behind something, or outside the panorama)")
        _, a, b = best
        h = float(terrain.dem[a, b])
        det["snapped_m"] = float(best[0])
    filled = bool(terrain.filled_at(n, e)[0])
    if filled and not force:
        raise TargetRefused(tid, "pick", f"the DEM cell at site N {n:.2f} E {e:.2f} is hole-filled, not measured "
                                         "(pick again, or force)")
    sz = float(terrain.sigma_at(n, e)[0])
    sigma = float(np.hypot(sz if np.isfinite(sz) else 0.05, 0.5 * terrain.grid.cell_m))
    det.update({"dem_height_m": float(h), "hole_filled": filled, "sigma_z_m": sz})
    return np.array([n, e, -h]), sigma, det


def navcam_point(ws: Workspace, station: Station, model: RoverModel, pair: str, u: float, v: float):
    """3-D point (site, m) and its depth sigma (m) of left-image pixel (u, v) of a pair, via its disparity."""
    d16 = load_disparity16(ws, pair)
    if d16 is None:
        return None, None
    rect = load_rectification(ws)
    cam = model.camera(station.navcam.camera_left).scaled(rect.scale)
    us, vs = (u + 0.5) / rect.scale - 0.5, (v + 0.5) / rect.scale - 0.5
    p_left, _, sigma = points_at_pixels(rect, cam, d16, [[us, vs]], min_valid=1, max_spread_px=np.inf)
    if not np.all(np.isfinite(p_left)):
        return None, None
    p = station.pair(pair)
    T = station.T_site_rover() @ model.T_rover(cam.frame, p.yaw_deg, p.pitch_deg)
    return transform_points(T, p_left[0]), float(sigma[0])


def pick(t: Target, station: Station, ws: Workspace, model: RoverModel, terrain: TerrainProducts,
         force: bool = False) -> PickedTarget:
    """Resolve one target of a targets file at this station (refusals raise TargetRefused)."""
    common = dict(range_m=tuple(t.range_m), block=t.block.model_dump() if t.block else None,
                  bands_nm=list(t.bands_nm) if t.bands_nm else None, note=t.note)
    if t.rover_m is not None:
        p = transform_points(station.T_site_rover(), np.array(t.rover_m, float))
        return PickedTarget(id=t.id, site_ned_m=tuple(p), sigma_m=t.sigma_m if t.sigma_m is not None else 0.02,
                            picked_by="rover_m", **common)
    if t.site_ned_m is not None:
        n, e, dn = t.site_ned_m
        p, s, det = _from_dem(t.id, terrain, n, e, force, given_down_m=dn)
        det["given_down_m"] = dn
        return PickedTarget(id=t.id, site_ned_m=tuple(p), sigma_m=t.sigma_m if t.sigma_m is not None else s,
                            picked_by="site_ned_m", detail=det, **common)
    if t.dom_px is not None:
        n, e = terrain.dom_px_to_ne(*t.dom_px)
        p, s, det = _from_dem(t.id, terrain, n, e, force)
        det["dom_px"] = list(t.dom_px)
        return PickedTarget(id=t.id, site_ned_m=tuple(p), sigma_m=s, picked_by="dom_px", detail=det, **common)
    nv = t.navcam
    station.pair(nv.pair)
    p, s = navcam_point(ws, station, model, nv.pair, nv.u, nv.v)
    if p is None:
        raise TargetRefused(t.id, "pick", f"no valid disparity at navcam pair {nv.pair} pixel ({nv.u}, {nv.v})")
    sigma = float(np.hypot(s, 0.005))
    return PickedTarget(id=t.id, site_ned_m=tuple(p), sigma_m=sigma, picked_by="navcam",
                        detail={"pair": nv.pair, "u": nv.u, "v": nv.v}, **common)
