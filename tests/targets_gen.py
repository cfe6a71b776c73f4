"""Seeded random targets on the ground plane around the rover (shared by tests and benchmarks)."""

import numpy as np


def ground_targets(model, n: int, seed: int = 0, r_min: float = 1.5, r_max: float = 15.0, plane_x_m: float = -0.3):
    """``n`` points on the plane X = plane_x_m, at horizontal distance r_min..r_max from the
    yaw axis, at all bearings (uniform in area)."""
    rng = np.random.default_rng(seed)
    r = np.sqrt(rng.uniform(r_min**2, r_max**2, n))
    th = rng.uniform(-np.pi, np.pi, n)
    axis = model.T_rover("mast_yaw")[:3, 3]
    return np.column_stack([np.full(n, plane_x_m), axis[1] + r * np.sin(th), axis[2] + r * np.cos(th)])


def dem_targets(terrain, T_site_rover, model, n: int, seed: int = 0, r_min: float = 2.5, r_max: float = 6.0,
                bearing_deg: tuple[float, float] = (-60.0, 60.0), prefix: str = "dem") -> list[dict]:
    """``n`` targets a scientist would pick on a station's rebuilt terrain: site (N, E) at seeded bearings (from the
    rover heading, clockwise) and ranges (from the mast), each moved to the nearest DEM node that was measured (not
    hole-filled) within 10 cm; targets-file entries ``{id, site_ned_m, range_m}``."""
    rng = np.random.default_rng(seed)
    g = terrain.grid
    mast = (T_site_rover @ np.r_[model.T_rover(model.pan_frame)[:3, 3], 1.0])[:2]
    fwd = T_site_rover[:3, 2]
    heading = np.arctan2(fwd[1], fwd[0])
    out = []
    for k in range(n):
        b = np.deg2rad(rng.uniform(*bearing_deg))
        r = rng.uniform(r_min, r_max)
        ne = mast + r * np.array([np.cos(heading + b), np.sin(heading + b)])
        i0, j0 = (int(round(float(x[0]))) for x in g.ij_of(ne[:1], ne[1:]))
        best = None
        for di in range(-5, 6):
            for dj in range(-5, 6):
                i, j = i0 + di, j0 + dj
                if 0 <= i < g.n_north and 0 <= j < g.n_east and np.isfinite(terrain.dem[i, j]) and not terrain.filled[i, j]:
                    d = di * di + dj * dj
                    if best is None or d < best[0]:
                        best = (d, i, j)
        if best is None:
            continue
        _, i, j = best
        n_, e_ = float(g.north[i]), float(g.east[j])
        out.append({"id": f"{prefix}_{k:02d}", "site_ned_m": [round(n_, 4), round(e_, 4), round(-float(terrain.dem[i, j]), 4)],
                    "range_m": [1.5, 8.0], "note": "picked on the DEM (tests/targets_gen.dem_targets)"})
    return out
