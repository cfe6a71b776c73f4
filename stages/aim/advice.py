"""Advice for the cross-station flow: a rover position from which the target is in range and visible.

Candidates lie on a circle around the target (radius from the allowed range),
at bearings spread around the direction back to the current station.  A
candidate is kept when the DEM covers the rover's footprint, the fitted plane
is gentle enough to drive (slope and roughness), the solved MSCam distance is
inside the allowed range and the line of sight over the DEM is free.  The
nearest kept candidate to the current position wins.

The advice also prescribes the navcam pairs to take there (``prescribe_pairs``):
the usual panorama, plus look-back pairs toward ground this station's DEM
holds and saw at a comparable range -- what the cross-station displacement
matches on -- and, if the panorama misses it, a pair on the target.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from pipeline.errors import TargetRefused
from pipeline.geometry.frames import (
    hpr_deg_from_T_site_rover,
    invert_T,
    transform_points,
)
from pipeline.geometry.ground import ground_views, rest_on_ground
from pipeline.inputs.settings import DisplacementSettings
from pipeline.pointing.solve import aim_target
from pipeline.products.context import BuiltStation
from pipeline.products.terrain import TerrainProducts
from pipeline.rover.model import RoverModel

PANORAMA = ((80.0, -28.0), (40.0, -28.0), (0.0, -28.0), (-40.0, -28.0), (-80.0, -28.0))


@dataclass
class PairAdvice:
    """A navcam pair to take at the next station: mast angles (deg), why, and the ground it shares (m^2)."""

    yaw_deg: float
    pitch_deg: float
    purpose: str  # "panorama" | "look-back" | "target"
    shared_m2: float


def _shared_cells(model: RoverModel, camera: str, terrain: TerrainProducts, T_site_new: np.ndarray,
                  angles: list[tuple[float, float]],
                  prev_cams: list[np.ndarray], cell_m: float, max_tilt: float, max_scale: float, near_m: float,
                  max_range_m: float, n_rays: int = 24) -> list[dict[tuple[int, int], float]]:
    """Per new-station pair at (yaw, pitch) in ``angles``: the cells of the previous DEM it would share with a
    previous pair, SIFT-matchable.

    Rays on a lattice of the left navcam image meet the previous DEM (every pair's rays in one cast); a hit
    counts when some previous pair (``prev_cams``: T_site_cam) sees it with a view change within
    ``max_tilt`` / ``max_scale`` (``pipeline.geometry.ground.ground_views``), weighted by
    (near_m / farther range)^2 <= 1.
    """
    cam = model.camera(camera)
    u, v = np.meshgrid(np.linspace(40, cam.width_px - 41, n_rays), np.linspace(40, cam.height_px - 41, n_rays))
    rays_c = cam.unproject(np.column_stack([u.ravel(), v.ravel()]))
    Ts = [T_site_new @ model.T_rover(cam.frame, yaw, pitch) for yaw, pitch in angles]
    dirs = [rays_c @ T[:3, :3].T for T in Ts]
    if not Ts:
        return []
    t_all = terrain.cast(np.concatenate([np.broadcast_to(T[:3, 3], d.shape) for T, d in zip(Ts, dirs)]),
                         np.concatenate(dirs))
    prev_inv = [invert_T(Tp) for Tp in prev_cams]
    out = []
    for k, (T, d) in enumerate(zip(Ts, dirs)):
        t = t_all[k * len(rays_c):(k + 1) * len(rays_c)]
        out.append(_cells_seen(cam, T, d, t, prev_inv, cell_m, max_tilt, max_scale, near_m, max_range_m))
    return out


def _cells_seen(cam, T: np.ndarray, dirs: np.ndarray, t: np.ndarray, prev_inv: list[np.ndarray], cell_m: float,
                max_tilt: float, max_scale: float, near_m: float, max_range_m: float) -> dict[tuple[int, int], float]:
    """The weighted shared cells of one new pair (pose ``T``, rays ``dirs`` meeting the DEM at ``t``)."""
    ok = np.isfinite(t) & (t <= max_range_m)
    if not ok.any():
        return {}
    hit = T[:3, 3] + dirs[ok] * t[ok, None]
    T_new_site = invert_T(T)
    best = np.zeros(len(hit))
    for Tc in prev_inv:
        pc = transform_points(Tc, hit)
        front = pc[:, 2] > 0.3
        seen = front.copy()
        seen[front] = cam.in_image(cam.project(pc[front]), 20.0)
        rp = np.linalg.norm(pc, axis=1)
        v = ground_views(Tc, cam.fx_px, T_new_site, cam.fx_px, hit, near_m, range_a_m=rp, range_b_m=t[ok])
        good = seen & (rp <= max_range_m) & v.matchable(max_tilt, max_scale)
        best = np.where(good, np.maximum(best, v.weight), best)
    out: dict[tuple[int, int], float] = {}
    for (a, b), w in zip(np.floor(hit[best > 0, :2] / cell_m).astype(int), best[best > 0]):
        out[(int(a), int(b))] = max(out.get((int(a), int(b)), 0.0), float(w))
    return out


def prescribe_pairs(model: RoverModel, terrain: TerrainProducts, T_site_prev: np.ndarray, prev_pairs, T_site_new: np.ndarray,
                    target_site: np.ndarray | None = None, ds: DisplacementSettings | None = None, panorama=PANORAMA,
                    max_lookback: int = 3, min_gain_m2: float = 1.0, second_view_deg: float = 15.0,
                    camera: str = "navcam_left") -> list[PairAdvice]:
    """The navcam pairs to take at a new station posed ``T_site_new`` (e.g. the odometry pose on arrival).

    ``terrain`` is the previous station's DEM (posed ``T_site_prev``, its pairs' mast
    angles ``prev_pairs``); ``camera`` the left navcam the station's ``navcam.yaml`` names.  Look-back pairs are chosen greedily from a grid of mast
    angles, each adding the most precision-weighted shared ground (the same tests as
    the displacement's pair selection), while it adds ``min_gain_m2`` (half that for the
    second look-back pair).  Ground already
    looked back at counts again, at half weight, for a pair whose yaw differs by at least
    ``second_view_deg`` from the pairs that saw it: a second view with its own mast
    angles averages their errors, which bound the heading.
    """
    ds = ds or DisplacementSettings()
    cam = model.camera(camera)
    prev_cams = [T_site_prev @ model.T_rover(cam.frame, y, p) for y, p in prev_pairs]
    lo, hi = model.limits_deg("yaw")
    plo, phi = model.limits_deg("pitch")
    area = ds.footprint_cell_m**2

    def cells(angles):
        return _shared_cells(model, camera, terrain, T_site_new, angles, prev_cams, ds.footprint_cell_m, ds.max_tilt,
                             ds.max_scale_ratio, ds.near_m, ds.footprint_max_range_m)

    def gain(c, have, yaw=None):
        g = sum(w - have.get(k, 0.0) for k, w in c.items() if w > have.get(k, 0.0))
        if yaw is not None:  # a second view of ground looked back at from another yaw
            g += 0.5 * sum(w for k, w in c.items() if len(seen.get(k, ())) == 1
                           and all(abs((yaw - y + 180) % 360 - 180) >= second_view_deg for y in seen[k]))
        return g * area

    out, have, seen = [], {}, {}
    grid = [(float(y), float(p)) for y in np.arange(-170.0, 181.0, 10.0) for p in (-15.0, -25.0, -35.0, -45.0)
            if lo <= y <= hi and plo <= p <= phi and (y, p) not in set(panorama)]
    every = cells(list(panorama) + grid)  # one cast for all
    for (y, p), c in zip(panorama, every):
        out.append(PairAdvice(float(y), float(p), "panorama", gain(c, have)))
        for k, w in c.items():
            have[k] = max(have.get(k, 0.0), w)
    cand = dict(zip(grid, every[len(panorama):]))
    for k in range(max_lookback):
        gains = {g: gain(c, have, g[0]) for g, c in cand.items()}
        g = max(gains, key=gains.get) if gains else None
        if g is None or gains[g] < min_gain_m2 * (0.5 if k == 1 else 1.0):  # a second view is worth half as much
            break
        out.append(PairAdvice(g[0], g[1], "look-back", gains[g]))
        for k, w in cand.pop(g).items():
            have[k] = max(have.get(k, 0.0), w)
            seen.setdefault(k, []).append(g[0])
    if target_site is not None:
        def offset(y, p):
            pc = transform_points(invert_T(T_site_new @ model.T_rover(cam.frame, y, p)), target_site)
            if pc[2] <= 0:
                return np.inf
            uv = cam.project(pc[None])[0]
            return float(np.hypot(uv[0] - cam.cx_px, uv[1] - cam.cy_px)) if cam.in_image(uv[None], 150)[0] else np.inf

        if not any(np.isfinite(offset(a.yaw_deg, a.pitch_deg)) for a in out):
            d = {g: offset(*g) for g in grid}
            g = min(d, key=d.get)
            if np.isfinite(d[g]):
                out.append(PairAdvice(g[0], g[1], "target", 0.0))
    return out


def pairs_text(pairs: list[PairAdvice]) -> str:
    look = [p for p in pairs if p.purpose != "panorama"]
    pano = [p for p in pairs if p.purpose == "panorama"]
    txt = f"navcam pairs there: the panorama (yaw {', '.join(f'{p.yaw_deg:.0f}' for p in pano)} deg)"
    if look:
        txt += " plus " + ", ".join(f"{p.purpose} yaw {p.yaw_deg:.0f} / pitch {p.pitch_deg:.0f} deg"
                                    + (f" ({p.shared_m2:.0f} m2 shared)" if p.shared_m2 else "") for p in look)
    return txt


FOOT_Y = np.linspace(-1.5, 1.5, 7)
FOOT_Z = np.linspace(-1.3, 1.3, 7)


#: the footprint's contact points (rover Y right, Z forward; m) the DEM plane is fitted to: a 7 x 7 grid
FOOTPRINT_YZ_M = np.column_stack([a.ravel() for a in np.meshgrid(FOOT_Y, FOOT_Z)])


def suggest_station(built: BuiltStation, target_site: np.ndarray, range_m: tuple[float, float],
                    max_slope_deg: float = 15.0, max_rough_m: float = 0.25) -> dict | None:
    """Where to drive from ``built`` to image the target at ``target_site`` (site NED, m) from inside ``range_m``
    (dict: position_ned_m, heading_deg, drive_m, range_m, slope_deg, roughness_m; None: no such place on its DEM).

    The candidates are aimed with the default block's aim pixel; the dict also holds ``navcam_pairs``: the
    pairs to take there (:func:`prescribe_pairs` from the station's pose and pair angles)."""
    model, terrain, T_site_current = built.model, built.terrain(), built.T_site_rover
    current_ne, aim_px = T_site_current[:2, 3], built.aim_px()
    current_pairs = [(p.yaw_deg, p.pitch_deg) for p in built.station.navcam.pairs]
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
            placed = rest_on_ground(terrain.height_at, n, e, heading, FOOTPRINT_YZ_M)  # the DEM under the footprint
            if placed is None:
                continue
            T, slope, rough = placed.T_site_rover, placed.slope_deg, placed.rough_m
            if slope > max_slope_deg or rough > max_rough_m:
                continue
            p_rover = transform_points(np.linalg.inv(T), target_site)
            try:
                sol = aim_target(model, p_rover, aim_px, target_id="advice")
            except TargetRefused:
                continue
            if not lo <= sol.range_m <= hi:
                continue
            T_cam = T @ model.T_rover(model.mscam.frame, sol.yaw_deg, sol.pitch_deg)
            ok, _ = terrain.visibility(T_cam[:3, 3], target_site)
            if not ok:
                continue
            drive = float(np.hypot(n - current_ne[0], e - current_ne[1]))
            if best is None or drive < best["drive_m"]:
                best_T = T
                _, hpr = hpr_deg_from_T_site_rover(T)
                best = {"position_ned_m": [float(n), float(e), float(T[2, 3])], "heading_deg": float(hpr[0]),
                        "drive_m": drive, "range_m": sol.range_m, "slope_deg": slope, "roughness_m": rough}
        if best is not None and abs(db) >= np.deg2rad(30):
            break
    if best is not None and current_pairs:
        best["navcam_pairs"] = prescribe_pairs(model, terrain, T_site_current, current_pairs, best_T, target_site,
                                               built.settings.displacement, camera=built.station.navcam.camera_left)
    return best


def advice_text(s: dict | None) -> str:
    if s is None:
        return "cross-station flow: no reachable, visible station was found on this DEM; plan the drive by hand"
    n, e, _ = s["position_ned_m"]
    return (f"cross-station flow: drive to site N {n:.2f} E {e:.2f} ({s['drive_m']:.1f} m), heading {s['heading_deg']:.0f} deg; "
            f"from there the target is {s['range_m']:.1f} m from the MSCam and visible over this DEM "
            f"(ground slope {s['slope_deg']:.1f} deg)" + (f"; {pairs_text(s['navcam_pairs'])}" if s.get("navcam_pairs") else ""))
