"""A picked spot's height from the stereo points themselves, not from the gridded DEM.

The DEM smooths what is smaller than its fit kernel: a rock's top, a few centimetres across
and at the edge of the navcams' view of it, comes out low (each node a fit over points down
the rock's flanks).  The full-resolution points the stereo stage measured lie on the surface
itself: every pair whose rectified left image sees the spot gives the points of its valid
disparities near the spot's image, triangulated (``pipeline.stereo_geometry``) and taken
into ``site`` through the mast at the pair's capture angles and the station pose; those
within ``radius_m`` horizontally of (N, E) give the height, their median (robust to the odd
wrong match at an occlusion edge).  Frames: ``site`` NED (m); heights are up (m).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from pipeline.frames import transform_points
from pipeline.products import disparity_px, load_disparity16, load_rectification
from pipeline.rover_model import RoverModel
from pipeline.station import Station
from pipeline.stereo_geometry import T_left_rect, rect_points
from pipeline.workspace import Workspace

#: the height band (m) around the DEM's height within which the spot's image is searched
SEARCH_BAND_M = 0.05


@dataclass(frozen=True)
class StereoHeight:
    """Height up (m) at a spot from ``count`` stereo points of ``pairs`` within ``radius_m``; their spread
    (1.4826 x median absolute deviation, m)."""

    height_m: float
    count: int
    radius_m: float
    spread_m: float
    pairs: tuple[str, ...]


def T_site_rect(station: Station, model: RoverModel, cam_frame: str, rect, pair) -> np.ndarray:
    """A pair's rectified left camera in ``site``."""
    return station.T_site_rover() @ model.T_rover(cam_frame, pair.yaw_deg, pair.pitch_deg) @ T_left_rect(rect)


def stereo_points_near(ws: Workspace, station: Station, model: RoverModel, n: float, e: float, height_m: float,
                       radius_m: float, margin_px: int = 2) -> tuple[np.ndarray, np.ndarray]:
    """Stereo points (site NED, (M, 3) m) within ``radius_m`` horizontally of (n, e), from every pair whose
    rectified left image holds the spot (at ``height_m`` up, +- ``SEARCH_BAND_M``), and each one's pair id (M,)."""
    rect = load_rectification(ws)
    cam = model.camera(station.navcam.camera_left).scaled(rect.scale)
    w, h = rect.size
    X = np.array([n, e, -height_m])
    out, used = [], []
    for p in station.navcam.pairs:
        T = T_site_rect(station, model, cam.frame, rect, p)
        x = T[:3, :3].T @ (X - T[:3, 3])
        if x[2] <= 0.1:
            continue
        u = rect.f_px * x[0] / x[2] + rect.cx_px
        v = rect.f_px * x[1] / x[2] + rect.cy_px
        half = int(np.ceil(rect.f_px * (radius_m + SEARCH_BAND_M) / x[2])) + margin_px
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
                  height_m: float, radius_m: float, min_points: int, max_radius_m: float | None = None
                  ) -> StereoHeight | None:
    """The median height up (m) of the stereo points within ``radius_m`` of (n, e); where fewer than
    ``min_points`` are that close, of the nearest ``min_points`` within ``max_radius_m`` (the pick's support
    radius).  None where even those are too few (or the workspace has no stereo: a DEM given on its own)."""
    if ws is None or station is None or model is None or not ws.path("stereo", "rectification.json").exists():
        return None
    reach = max(radius_m, max_radius_m or 0.0)
    P, ids = stereo_points_near(ws, station, model, n, e, height_m, reach)
    min_points = max(min_points, 1)
    if len(P) < min_points:
        return None
    dist = np.hypot(P[:, 0] - n, P[:, 1] - e)
    near = dist <= radius_m
    if near.sum() < min_points:
        near = np.argsort(dist, kind="stable")[:min_points]
    up, r = -P[near, 2], float(max(radius_m, dist[near].max()))
    med = float(np.median(up))
    return StereoHeight(med, len(up), r, float(1.4826 * np.median(np.abs(up - med))), tuple(sorted(set(ids[near]))))
