"""Turn a target as picked (SPEC §8) into a 3-D point in ``site`` with its uncertainty.

By site coordinates or DOM pixel: the height comes from the DEM (bilinear over
the measured nodes around the target where there are any, so that the filled ground
behind a rock's crest does not pull the crest down: ``TerrainProducts.surface_at``),
and the pick is decided from the DEM's *measured support* around the target,
not from a per-cell flag: within the target's footprint (``pick.footprint_m``, or
``resolution_factor`` x the DEM's resolution there, or ``pixel_footprint_factor`` x the
navcam pixel's footprint on the ground there, if larger: the fit kernel of the nearest
measured node, 8 cm in the far field where pixel rows land cells apart; two pixel rows
at 14 m, ~10 cm, which a match's 5-px SGBM block spans on either side of its centre)
enough of the DEM cells that have a height must be measured (``min_measured_fraction``;
cells without data beyond an occlusion edge, as behind a rock's crest, neither
support the pick nor count against it) and the height
sigma there must be small (``max_sigma_z_m``).  A single filled cell between
measured ones is pickable (its interpolation sigma grows with the distance to
the data); a true hole (an occlusion shadow, a gap wider than the footprint) is
refused, the refusal giving the support found and the nearest measured point.
``force`` accepts any spot with a DEM height.  The height of an accepted spot is then taken
from the stereo points themselves where enough lie within ``stereo_radius_m`` (or the nearest
``stereo_min_points`` within the support radius): their median (``stereo_height.py``; the DEM's
fit kernel rounds a rock's top off: ``benchmarks/bench_terrain.py`` prints both against the truth);
a spot with too few points of its own that lies at a crest of the navcams' view (just behind a dropped
occlusion band, behind the rock face below it by at most ``crest_depth_m``, its points at most
``crest_raise_m`` under the ray) takes the height of the crest's ray over it (``crest_reach_px``).
By navcam pixel: through that pair's disparity (stereo stage), on the clicked pixel's own ray
(at a rock's crest, at the rock's range: :func:`navcam_point`).  The location sigma combines
the DEM's sigma_z with half a cell.
"""

from __future__ import annotations

import numpy as np

from pipeline.errors import TargetRefused
from pipeline.geometry.frames import transform_points
from pipeline.inputs.settings import PickSettings
from pipeline.inputs.station import Station
from pipeline.inputs.targets import Target
from pipeline.products.artifacts import load_disparity16, load_rectification
from pipeline.products.results import PickedTarget
from pipeline.products.terrain import TerrainProducts
from pipeline.rover.model import RoverModel
from pipeline.run.workspace import Workspace
from pipeline.stereo.points import points_at_pixels, rect_points

from .stereo_height import T_site_rect, stereo_height


def _support_text(sup, radius_m: float) -> str:
    """The measured support around a spot, said plainly: measured ground or none, and the nearest measured ground."""
    r = f"{radius_m:.2f} m"
    nodata = f"{sup.nodata} DEM cells there have no data" if sup.nodata else ""
    if sup.measured == 0:
        why = ("" if not sup.cells else f"{sup.cells} cells there have only a height filled in across a gap"
               if sup.cells > 1 else "1 cell there has only a height filled in across a gap")
        why = "; ".join(w for w in (why, nodata) if w)
        text = f"the DEM has no measured ground within {r} of the spot" + (f" ({why})" if why else "")
    else:
        more = f"; {nodata}" if nodata else ""
        text = (f"{sup.measured} of the {sup.cells} DEM cells with a height within {r} of the spot are measured "
                f"ground ({100 * sup.fraction:.0f} %{more})")
    if sup.nearest_m is None:
        return f"{text}; no measured ground within 1 m"
    return (f"{text}; the nearest measured ground is {sup.nearest_m:.2f} m away, at site N {sup.nearest_n:.2f} "
            f"E {sup.nearest_e:.2f}")


def _what_to_do(sup, force_helps: bool) -> str:
    """The way out of a pick refusal: move the pick to the nearest measured ground, or ``--force``."""
    move = (f"move the pick to the measured ground at site N {sup.nearest_n:.2f} E {sup.nearest_e:.2f}"
            if sup.nearest_m is not None else "pick a spot the navcams measured")
    force = "run with --force to take the DEM's height here anyway" if force_helps else ""
    return " (" + (f"{move}, or {force}" if force else move) + ")"


def _off_the_dem(terrain: TerrainProducts, n: float, e: float) -> str | None:
    """Why a spot has no DEM height when it lies outside the DEM's grid (None inside it)."""
    g, half = terrain.grid, terrain.grid.cell_m / 2
    n0, n1, e0, e1 = g.north[0] - half, g.north[-1] + half, g.east[0] - half, g.east[-1] + half
    if n0 <= n <= n1 and e0 <= e <= e1:
        return None
    return (f"site N {n:.2f} E {e:.2f} is outside the DEM, which covers site N {n0:.2f} to {n1:.2f} and "
            f"E {e0:.2f} to {e1:.2f} m (the navcams' panorama around the rover: settings terrain.grid)")


def _from_dem(tid: str, terrain: TerrainProducts, n: float, e: float, force: bool, ps: PickSettings,
              given_down_m: float | None = None, stereo=None) -> tuple[np.ndarray, float, dict]:
    """Height from the DEM at (n, e), judged by the measured support within the footprint.

    The height: :meth:`TerrainProducts.surface_at` (the measured nodes of the bilinear stencil where it has
    any).  A spot without a DEM height (a rock crest on an occlusion edge, say, or the far field, where
    navcam pixels land cells apart) takes the nearest measured node within the snap radius (``snap_m``, or
    the support radius if larger: a far-field pixel footprint is the sampling there, not a hole); the nearest
    filled one only where no measured node is that close (beyond a crest the filled nodes are the ground
    behind the rock).  The detail says so.
    """
    pixel = terrain.pixel_footprint_at(n, e)
    radius = max(ps.footprint_m, ps.resolution_factor * terrain.resolution_at(n, e),
                 ps.pixel_footprint_factor * pixel if pixel is not None else 0.0)
    sup = terrain.support(n, e, radius)
    at = terrain.surface_at(n, e)
    h, sz = at.height_m, at.sigma_z_m
    det: dict = {"measured_cells": sup.measured, "footprint_cells": sup.cells, "support_radius_m": round(radius, 4),
                 "nearest_measured_m": sup.nearest_m}
    if pixel is not None:
        det["pixel_footprint_m"] = round(pixel, 4)
    if np.isfinite(h):
        det["height_from"] = "filled nodes" if at.from_filled else "measured nodes"
    where = f"site N {n:.2f} E {e:.2f}"
    if not np.isfinite(h):
        snap = max(ps.snap_m, radius)
        w = terrain.window(n, e, snap)
        if w is not None and np.isfinite(terrain.dem[w[0]]).any():
            sl, di, dj = w
            dem, sig, measured = terrain.dem[sl], terrain.sigma_z[sl], terrain.measured[sl]
            dist = np.hypot(di, dj) * terrain.grid.cell_m
            for ok in (measured, np.isfinite(dem)):
                d = np.where(ok, dist, np.inf)
                k = int(np.argmin(d))
                if d.flat[k] <= snap:
                    h, sz = float(dem.flat[k]), float(sig.flat[k])
                    det.update(snapped_m=round(float(d.flat[k]), 4), snap_radius_m=round(snap, 4),
                               height_from="measured node" if measured.flat[k] else "filled node")
                    break
    if not np.isfinite(h):
        if force and given_down_m is not None:
            # forced: keep the coordinates as given; the visibility check still judges the line of sight
            return (np.array([n, e, given_down_m]), ps.given_sigma_m,
                    {**det, "height": "as given (no DEM data)", "forced": True})
        off = _off_the_dem(terrain, n, e)
        if off is not None:
            raise TargetRefused(tid, "pick", f"{off}; there is no ground to take its height from")
        # --force helps a site_ned_m target only: it then keeps the height as given
        raise TargetRefused(tid, "pick", f"the DEM has no height at {where}: the spot is inside the DEM's area but the "
                                         f"navcams did not see it (hidden behind something nearer, or between their "
                                         f"views); {_support_text(sup, radius)}"
                                         f"{_what_to_do(sup, given_down_m is not None)}")
    if not force and sup.fraction < ps.min_measured_fraction:
        raise TargetRefused(tid, "pick", f"too little measured ground around {where} (a hole or an occlusion shadow): "
                                         f"{_support_text(sup, radius)}; a pick needs "
                                         f"{100 * ps.min_measured_fraction:.0f} % measured{_what_to_do(sup, True)}")
    if not force and not sz <= ps.max_sigma_z_m:
        raise TargetRefused(tid, "pick", f"the DEM height at {where} is too uncertain: sigma_z {sz:.3f} m > "
                                         f"{ps.max_sigma_z_m:.3f} m; {_support_text(sup, radius)}"
                                         f"{_what_to_do(sup, True)}")
    sigma = float(np.hypot(sz, 0.5 * terrain.grid.cell_m))
    det.update({"dem_height_m": h, "sigma_z_m": sz, "measured_fraction": round(sup.fraction, 3),
                "filled": bool(terrain.filled_at(n, e)[0])})
    if stereo is not None and ps.stereo_height:
        sh = stereo(n, e, h, max(ps.stereo_radius_m, pixel if pixel is not None else 0.0), ps.stereo_min_points,
                    radius)
        if sh is not None:
            h = sh.height_m
            det.update(height_from=f"stereo points ({sh.count} within {sh.radius_m:.3f} m)",
                       stereo_height_m=round(h, 4), stereo_points=sh.count, stereo_pairs=list(sh.pairs))
            if np.isfinite(sh.spread_m):
                det["stereo_spread_m"] = round(sh.spread_m, 4)
            if sh.crest_m is not None:
                det["height_from"] = (f"the crest's ray over the spot (pairs {', '.join(sh.pairs)}: the spot is at a "
                                      f"crest of their view; {sh.count} stereo points within {sh.radius_m:.3f} m)")
                if sh.points_m is not None:
                    det["stereo_points_height_m"] = round(sh.points_m, 4)
    return np.array([n, e, -h]), sigma, det


def navcam_point(ws: Workspace, station: Station, model: RoverModel, pair: str, u: float, v: float,
                 snap_px: float = 6.0, edge_jump_px: float = 3.0):
    """3-D point (site, m), its depth sigma (m) and the pixel offset used (px) of left-image pixel (u, v) of a
    pair, via its disparity.

    The point lies on the clicked pixel's own ray.  Where the disparity has no value at (u, v) itself (a rock's
    outline: the stereo drops the band SGBM's windows fatten around it), the range comes from the nearest pixel
    within ``snap_px`` (full-resolution px) that has one; where the pixels within ``snap_px`` hold two surfaces
    (their disparities apart by more than ``edge_jump_px`` somewhere: an occlusion edge), from the nearest pixel
    of the nearer surface: a click on a rock's crest means the rock, not the ground behind it, which the MSCam,
    looking from beside the navcams, would not see past the crest either.  (None, None, None) when there is none.
    """
    d16 = load_disparity16(ws, pair)
    if d16 is None:
        return None, None, None
    rect = load_rectification(ws)
    cam = model.camera(station.navcam.camera_left).scaled(rect.scale)
    r = int(np.ceil(snap_px))
    du, dv = np.meshgrid(np.arange(-r, r + 1), np.arange(-r, r + 1))
    off = np.column_stack([du.ravel(), dv.ravel()]).astype(float)
    off = off[np.hypot(off[:, 0], off[:, 1]) <= snap_px]
    off = off[np.argsort(np.hypot(off[:, 0], off[:, 1]), kind="stable")]
    uv = np.array([u, v], float) + off
    us, vs = (uv[:, 0] + 0.5) / rect.scale - 0.5, (uv[:, 1] + 0.5) / rect.scale - 0.5
    p_left, ruvd, sigma = points_at_pixels(rect, cam, d16, np.column_stack([us, vs]), min_valid=1,
                                           max_spread_px=np.inf)
    ok = np.flatnonzero(np.all(np.isfinite(p_left), axis=1))
    if ok.size == 0:
        return None, None, None
    if ok[0] != 0:  # the clicked pixel has no disparity of its own
        d = np.sort(ruvd[ok, 2])
        gaps = np.diff(d)
        if gaps.size and gaps.max() > edge_jump_px:
            front = d[int(np.argmax(gaps)) + 1]  # the smallest disparity of the nearer surface
            ok = ok[ruvd[ok, 2] >= front]
    dist = np.hypot(off[ok, 0], off[ok, 1])
    near = ok[dist <= dist.min() + 1e-9]
    k = int(near[np.argmax(ruvd[near, 2])])  # the largest disparity: the nearer surface
    # on the clicked pixel's ray (rectified u, v of offset 0) at that range
    p_rect = rect_points(rect, ruvd[:1, 0], ruvd[:1, 1], ruvd[k:k + 1, 2])[0]
    p = station.pair(pair)
    T = T_site_rect(station, model, cam.frame, rect, p)
    return transform_points(T, p_rect), float(sigma[k]), float(np.hypot(*off[k]))


def pick(t: Target, station: Station, ws: Workspace, model: RoverModel, terrain: TerrainProducts,
         force: bool = False, settings: PickSettings | None = None) -> PickedTarget:
    """Resolve one target of a targets file at this station (refusals raise TargetRefused)."""
    ps = settings or PickSettings()

    def stereo(n, e, h, radius, min_points, max_radius):
        return stereo_height(ws, station, model, n, e, h, radius, min_points, max_radius,
                             crest_jump_px=ps.navcam_edge_jump_px if ps.crest_reach_px > 0 else None,
                             crest_reach_px=ps.crest_reach_px, crest_depth_m=ps.crest_depth_m,
                             crest_raise_m=ps.crest_raise_m)

    common = dict(range_m=tuple(t.range_m), block=t.block.model_dump() if t.block else None,
                  bands_nm=list(t.bands_nm) if t.bands_nm else None, note=t.note)
    if t.rover_m is not None:
        p = transform_points(station.T_site_rover(), np.array(t.rover_m, float))
        return PickedTarget(id=t.id, site_ned_m=tuple(p), sigma_m=t.sigma_m if t.sigma_m is not None else 0.02,
                            picked_by="rover_m", **common)
    if t.site_ned_m is not None:
        n, e, dn = t.site_ned_m
        p, s, det = _from_dem(t.id, terrain, n, e, force, ps, given_down_m=dn, stereo=stereo)
        det["given_down_m"] = dn
        return PickedTarget(id=t.id, site_ned_m=tuple(p), sigma_m=t.sigma_m if t.sigma_m is not None else s,
                            picked_by="site_ned_m", detail=det, **common)
    if t.dom_px is not None:
        n, e = terrain.dom_px_to_ne(*t.dom_px)
        p, s, det = _from_dem(t.id, terrain, n, e, force, ps, stereo=stereo)
        det["dom_px"] = list(t.dom_px)
        return PickedTarget(id=t.id, site_ned_m=tuple(p), sigma_m=s, picked_by="dom_px", detail=det, **common)
    nv = t.navcam
    station.pair(nv.pair)
    p, s, moved = navcam_point(ws, station, model, nv.pair, nv.u, nv.v, ps.navcam_snap_px, ps.navcam_edge_jump_px)
    if p is None:
        raise TargetRefused(t.id, "pick", f"no valid disparity at navcam pair {nv.pair} pixel ({nv.u}, {nv.v}) "
                                         f"nor within {ps.navcam_snap_px:g} px of it")
    sigma = float(np.hypot(s, 0.005))
    det = {"pair": nv.pair, "u": nv.u, "v": nv.v}
    if moved:
        det["snapped_px"] = round(moved, 2)
    return PickedTarget(id=t.id, site_ned_m=tuple(p), sigma_m=sigma, picked_by="navcam", detail=det, **common)
