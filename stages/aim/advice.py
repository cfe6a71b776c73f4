"""Advice for the cross-station flow: a rover position from which the target is in range and visible.

Candidates lie on a circle around the target (radius from the allowed range),
at bearings spread around the direction back to the current station.  A
candidate is kept when the DEM covers the rover's footprint, the fitted plane
is gentle enough to drive (slope and roughness), the solved MSCam distance is
inside the allowed range and the line of sight over the DEM is free.  The
nearest kept candidate to the current position wins.
"""

from __future__ import annotations

import numpy as np

from pipeline.errors import TargetRefused
from pipeline.frames import hpr_deg_from_T_site_rover, make_T, transform_points
from pipeline.rover_model import RoverModel
from pipeline.terrain_products import TerrainProducts
from pipeline.pointing.solve import aim_target

FOOT_Y = np.linspace(-1.5, 1.5, 7)
FOOT_Z = np.linspace(-1.3, 1.3, 7)


def rover_pose_on_dem(terrain: TerrainProducts, n: float, e: float, heading_deg: float):
    """T_site_rover resting on the DEM plane fitted under the footprint, slope (deg), roughness (m); None if unknown."""
    h = np.deg2rad(heading_deg)
    fwd, right = np.array([np.cos(h), np.sin(h)]), np.array([-np.sin(h), np.cos(h)])
    Y, Z = np.meshgrid(FOOT_Y, FOOT_Z)
    ne = np.array([n, e]) + Z.ravel()[:, None] * fwd + Y.ravel()[:, None] * right
    hh = terrain.height_at(ne[:, 0], ne[:, 1])
    if not np.all(np.isfinite(hh)):
        return None
    A = np.column_stack([ne[:, 0] - n, ne[:, 1] - e, np.ones(len(hh))])
    (a, b, c), *_ = np.linalg.lstsq(A, hh, rcond=None)
    rough = float(np.max(np.abs(A @ [a, b, c] - hh)))
    up = np.array([-a, -b, -1.0])
    up /= np.linalg.norm(up)  # NED, pointing up (negative D)
    f = np.array([fwd[0], fwd[1], 0.0])
    f -= (f @ up) * up
    f /= np.linalg.norm(f)
    R = np.column_stack([up, np.cross(f, up), f])
    slope = float(np.degrees(np.arccos(abs(up[2]))))
    return make_T(R, np.array([n, e, -c]) + 0.3 * up), slope, rough


def suggest_station(model: RoverModel, terrain: TerrainProducts, target_site: np.ndarray, range_m: tuple[float, float],
                    current_ne: np.ndarray, aim_px, max_slope_deg: float = 15.0, max_rough_m: float = 0.25) -> dict | None:
    lo, hi = max(range_m[0], model.mscam.min_range_m), range_m[1]
    want = 0.5 * (lo + hi) if hi < 50 else lo + 2.5
    height = 1.85
    horiz = np.sqrt(max(want**2 - height**2, 1.0))
    back = np.arctan2(current_ne[1] - target_site[1], current_ne[0] - target_site[0])
    best = None
    for db in np.deg2rad([0, 15, -15, 30, -30, 45, -45, 60, -60, 90, -90, 120, -120, 180]):
        for rr in (horiz, horiz * 0.8, horiz * 1.2):
            b = back + db
            # the mast sits ~1 m ahead of the rover origin: put the mast, not the origin, at rr
            heading = np.rad2deg(b + np.pi)
            mast = target_site[:2] + rr * np.array([np.cos(b), np.sin(b)])
            n, e = mast - 1.0 * np.array([np.cos(b + np.pi), np.sin(b + np.pi)])
            placed = rover_pose_on_dem(terrain, n, e, heading)
            if placed is None:
                continue
            T, slope, rough = placed
            if slope > max_slope_deg or rough > max_rough_m:
                continue
            p_rover = transform_points(np.linalg.inv(T), target_site)
            try:
                sol = aim_target(model, p_rover, aim_px, target_id="advice")
            except TargetRefused:
                continue
            if not lo <= sol.range_m <= hi:
                continue
            T_cam = T @ model.T_rover("mscam_optical", sol.yaw_deg, sol.pitch_deg)
            ok, _ = terrain.visibility(T_cam[:3, 3], target_site)
            if not ok:
                continue
            drive = float(np.hypot(n - current_ne[0], e - current_ne[1]))
            if best is None or drive < best["drive_m"]:
                _, hpr = hpr_deg_from_T_site_rover(T)
                best = {"position_ned_m": [float(n), float(e), float(T[2, 3])], "heading_deg": float(hpr[0]),
                        "drive_m": drive, "range_m": sol.range_m, "slope_deg": slope, "roughness_m": rough}
        if best is not None and abs(db) >= np.deg2rad(30):
            break
    return best


def advice_text(s: dict | None) -> str:
    if s is None:
        return "cross-station flow: no reachable, visible station was found on this DEM; plan the drive by hand"
    n, e, _ = s["position_ned_m"]
    return (f"cross-station flow: drive to site N {n:.2f} E {e:.2f} ({s['drive_m']:.1f} m), heading {s['heading_deg']:.0f} deg; "
            f"from there the target is {s['range_m']:.1f} m from the MSCam and visible over this DEM "
            f"(ground slope {s['slope_deg']:.1f} deg)")
