"""A picked spot's height from the stereo points themselves, not from the gridded DEM.

The DEM smooths what is smaller than its fit kernel: a rock's top, a few centimetres across
and at the edge of the navcams' view of it, comes out low (each node a fit over points down
the rock's flanks).  The full-resolution points the stereo stage measured lie on the surface
itself: every pair whose rectified left image sees the spot gives the points of its valid
disparities near the spot's image, triangulated (``pipeline.stereo.points``) and taken
into ``site`` through the mast at the pair's capture angles and the station pose; those
within ``radius_m`` horizontally of (N, E) give the height, their median (robust to the odd
wrong match at an occlusion edge).

A spot at a crest has no points of its own: where a rock's top is the navcams' skyline, the
stereo stage drops the band around the occlusion edge (SGBM's windows carry the ground behind
onto the rock's first rows), and the nearest points lie lower down the rock's near face.  Then
(fewer than ``min_points`` within ``radius_m``; in some pair the spot's image lies on the near
half of such a band or within ``reach_px`` rows below it; the spot lies behind the band's first
near match, the rock's face, by at most ``max_depth_m`` in depth, not ground far behind a fold
or a rock, nor ground in front of a ridge; and the ray is at most ``max_raise_m`` above the
points: the centimetre the stereo loses at a crest, not more) the height is that of the crest's own ray where it passes over the spot: the
ray through the band's middle row (between the last far match above and the first near one
below), which grazes the rock's outline.  Nothing in front of the outline rises above that
ray: it bounds the spot's height from above, and meets a top that is itself the grazing point
(a flat-topped rock seen from a few metres); a rounded top in front of its grazing point lies
below it by a few millimetres (``benchmarks/bench_terrain.py``, ``bench_calibrate.py``).
Frames: ``site`` NED (m); heights are up (m); rows are rectified pixels of the matched images.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from pipeline.geometry.frames import transform_points
from pipeline.inputs.station import Station
from pipeline.products.artifacts import load_disparity16, load_rectification
from pipeline.rover.model import RoverModel
from pipeline.run.workspace import Workspace
from pipeline.stereo.points import T_base_rect, disparity_px, rect_points

#: the height band (m) around the DEM's height within which the spot's image is searched
SEARCH_BAND_M = 0.05


@dataclass(frozen=True)
class StereoHeight:
    """Height up (m) at a spot from ``count`` stereo points of ``pairs`` within ``radius_m``; their spread
    (1.4826 x median absolute deviation, m; NaN when fewer than the minimum were found).  ``crest_m``: where the spot lies at a crest, the height of the
    crest's ray over it (then ``height_m``) and ``points_m`` the points' median it replaced; ``pairs`` are then
    the pairs whose crest gave it."""

    height_m: float
    count: int
    radius_m: float
    spread_m: float
    pairs: tuple[str, ...]
    crest_m: float | None = None
    points_m: float | None = None


def crest_band_row(col: np.ndarray, v: float, jump_px: float, reach_px: float) -> tuple[float, float] | None:
    """The middle row of the crest band a spot imaged at row ``v`` lies at, in one column ``col`` (H,) of a
    rectified disparity (px, NaN where dropped), and the disparity of the band's first near match (px): a run of
    dropped rows between a far match above and a near one below (disparity larger by more than ``jump_px``), with
    ``v`` on its near half or at most ``reach_px`` rows below its last row.  None where there is none."""
    h = col.shape[0]
    ok = np.isfinite(col)
    if not 0 <= v < h:
        return None
    # the nearest dropped row at or above the spot's row, at most reach_px above it ...
    top = max(int(np.ceil(v - reach_px)), 1)
    b = next((r for r in range(int(np.floor(v)), top - 1, -1) if not ok[r]), None)
    if b is None:
        return None
    while b + 1 < h and not ok[b + 1]:  # ... and its run (the spot may lie inside it)
        b += 1
    a = b
    while a > 0 and not ok[a - 1]:
        a -= 1
    if a == 0 or b + 1 >= h:
        return None
    mid = 0.5 * (a + b)
    if col[b + 1] - col[a - 1] > jump_px and mid <= v:  # (b >= v - reach_px: the search's own bound)
        return mid, float(col[b + 1])
    return None


def crest_height(ws: Workspace, station: Station, model: RoverModel, n: float, e: float, height_m: float,
                 jump_px: float, reach_px: float, max_depth_m: float = 0.06, max_raise_m: float = 0.012
                 ) -> tuple[float, tuple[str, ...]] | None:
    """Height up (m) of the crest's ray over (n, e), the median over the pairs whose left image has the spot
    (at ``height_m`` up) at a crest (:func:`crest_band_row`) where the ray's point over the spot lies behind the
    band's first near match (the rock's face below its top) by at most ``max_depth_m`` in rectified depth, and at
    most ``max_raise_m`` above ``height_m``; and those pairs.  None where none has."""
    rect = load_rectification(ws)
    w, h = rect.size
    ups, used = [], []
    for p, T, u, v, _ in spot_in_pairs(station, model, rect, np.array([n, e, -height_m])):
        R, t = T[:3, :3], T[:3, 3]
        c = int(np.rint(u))
        if not (0 <= c < w and 0 <= v < h):
            continue
        d16 = load_disparity16(ws, p.id)
        if d16 is None:
            continue
        band = crest_band_row(disparity_px(d16[:, c]).astype(float), v, jump_px, reach_px)
        if band is None:
            continue
        mid, d_near = band
        ray = R @ np.array([(u - rect.cx_px) / rect.f_px, (mid - rect.cy_px) / rect.f_px, 1.0])
        horiz = ray[:2] @ ray[:2]
        if horiz <= 0:
            continue
        # the ray's point nearest the spot's vertical; the ray has unit rectified depth, so s is that point's depth
        s = (np.array([n, e]) - t[:2]) @ ray[:2] / horiz
        if s <= 0 or not 0.0 < s - rect.f_px * rect.baseline_m / d_near <= max_depth_m:
            continue  # the spot is not the top of the rock whose face the band's first near match is
        up = -(t[2] + s * ray[2])
        if up - height_m > max_raise_m:  # (never below it: the spot's image lies on or under the middle row)
            continue  # more than the centimetre the stereo loses at a crest: not this spot's crest
        ups.append(up)
        used.append(p.id)
    return (float(np.median(ups)), tuple(sorted(used))) if ups else None


def T_site_rect(station: Station, model: RoverModel, cam_frame: str, rect, pair) -> np.ndarray:
    """A pair's rectified left camera in ``site`` (``pipeline.stereo.points.T_base_rect``, the station's pose)."""
    return T_base_rect(model, rect, cam_frame, pair.yaw_deg, pair.pitch_deg, station.T_site_rover())


def spot_in_pairs(station: Station, model: RoverModel, rect, X_site: np.ndarray):
    """Each pair whose rectified left camera has the site point ``X_site`` (NED, m) more than 0.1 m in front:
    (pair, its ``T_site_rect``, rectified column u and row v (px), rectified depth (m))."""
    cam = model.camera(station.navcam.camera_left).scaled(rect.scale)
    for p in station.navcam.pairs:
        T = T_site_rect(station, model, cam.frame, rect, p)
        x = T[:3, :3].T @ (X_site - T[:3, 3])
        if x[2] > 0.1:
            yield p, T, rect.f_px * x[0] / x[2] + rect.cx_px, rect.f_px * x[1] / x[2] + rect.cy_px, float(x[2])


def stereo_points_near(ws: Workspace, station: Station, model: RoverModel, n: float, e: float, height_m: float,
                       radius_m: float, margin_px: int = 2) -> tuple[np.ndarray, np.ndarray]:
    """Stereo points (site NED, (M, 3) m) within ``radius_m`` horizontally of (n, e), from every pair whose
    rectified left image holds the spot (at ``height_m`` up, +- ``SEARCH_BAND_M``), and each one's pair id (M,)."""
    rect = load_rectification(ws)
    w, h = rect.size
    out, used = [], []
    for p, T, u, v, depth in spot_in_pairs(station, model, rect, np.array([n, e, -height_m])):
        half = int(np.ceil(rect.f_px * (radius_m + SEARCH_BAND_M) / depth)) + margin_px
        u0, u1 = max(int(np.floor(u)) - half, 0), min(int(np.ceil(u)) + half + 1, w)
        v0, v1 = max(int(np.floor(v)) - half, 0), min(int(np.ceil(v)) + half + 1, h)
        if u0 >= u1 or v0 >= v1:
            continue
        d16 = load_disparity16(ws, p.id)
        if d16 is None:
            continue
        d = disparity_px(d16[v0:v1, u0:u1]).astype(float)
        vv, uu = np.nonzero(np.isfinite(d) & (d > 0))
        if vv.size == 0:
            continue
        P = transform_points(T, rect_points(rect, uu + u0, vv + v0, d[vv, uu]))
        near = np.hypot(P[:, 0] - n, P[:, 1] - e) <= radius_m
        if near.any():
            out.append(P[near])
            used += [p.id] * int(near.sum())
    return (np.vstack(out) if out else np.zeros((0, 3))), np.array(used, dtype=object)


def stereo_height(ws: Workspace | None, station: Station | None, model: RoverModel | None, n: float, e: float,
                  height_m: float, radius_m: float, min_points: int, max_radius_m: float | None = None,
                  crest_jump_px: float | None = None, crest_reach_px: float = 5.0, crest_depth_m: float = 0.06,
                  crest_raise_m: float = 0.012) -> StereoHeight | None:
    """The median height up (m) of the stereo points within ``radius_m`` of (n, e); where fewer than
    ``min_points`` are that close, of the nearest ``min_points`` within ``max_radius_m`` (the pick's support
    radius), unless the spot lies at a crest (``crest_jump_px`` given: :func:`crest_height`), whose ray's height
    it then takes; and where even those points are too few, the crest's ray's height (from ``height_m``), or
    None where it lies at no crest (or the workspace has no stereo: a DEM given on its own)."""
    if ws is None or station is None or model is None or not ws.path("stereo", "rectification.json").exists():
        return None
    reach = max(radius_m, max_radius_m or 0.0)
    P, ids = stereo_points_near(ws, station, model, n, e, height_m, reach)
    min_points = max(min_points, 1)
    if len(P) < min_points:  # not even the nearest few: a crest's ray where the spot is at one (from the DEM's height)
        crest = crest_height(ws, station, model, n, e, height_m, crest_jump_px, crest_reach_px, crest_depth_m,
                             crest_raise_m) \
            if crest_jump_px is not None else None
        if crest is None:
            return None
        med = float(np.median(-P[:, 2])) if len(P) else None
        return StereoHeight(crest[0], len(P), reach, float("nan"), crest[1], crest_m=crest[0], points_m=med)
    dist = np.hypot(P[:, 0] - n, P[:, 1] - e)
    near = dist <= radius_m
    own = near.sum() >= min_points
    if not own:
        near = np.argsort(dist, kind="stable")[:min_points]
    up, r = -P[near, 2], float(max(radius_m, dist[near].max()))
    med = float(np.median(up))
    spread = float(1.4826 * np.median(np.abs(up - med)))
    if not own and crest_jump_px is not None:
        crest = crest_height(ws, station, model, n, e, med, crest_jump_px, crest_reach_px, crest_depth_m,
                             crest_raise_m)
        if crest is not None:
            return StereoHeight(crest[0], len(up), r, spread, crest[1], crest_m=crest[0], points_m=med)
    return StereoHeight(med, len(up), r, spread, tuple(sorted(set(ids[near]))))
