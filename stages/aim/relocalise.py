"""A handed-over target re-localised at the new station: its height re-measured on the new DEM.

The previous station gives the target in site (its own DEM height, sigma).  The
corrected pose of the new station puts it on the new station's DEM (built with
the telemetry pose ``T_site_rover_dem``); the new DEM's height there, with its
sigma_z and the slope times the horizontal sigma, is fused with the previous
height by inverse variance.  Heights are fused along the new DEM's vertical.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from pipeline.geometry.frames import invert_T, skew, transform_points
from pipeline.products.terrain import TerrainProducts


@dataclass
class Relocalised:
    site_ned_m: np.ndarray  # in the site frame of the previous station (the corrected frame)
    rover_m: np.ndarray  # in the new station's rover frame (corrected pose)
    cov_site_m2: np.ndarray  # (3, 3) target only
    cov_rover_m2: np.ndarray  # (3, 3) target and displacement
    detail: dict = field(default_factory=dict)

    @property
    def sigma_m(self) -> float:
        return float(np.sqrt(np.trace(self.cov_rover_m2) / 3.0))


def _slope(terrain: TerrainProducts, n: float, e: float, step_m: float = 0.1) -> float:
    hn = terrain.height_at(np.array([n - step_m, n + step_m]), np.array([e, e]))
    he = terrain.height_at(np.array([n, n]), np.array([e - step_m, e + step_m]))
    g = np.array([hn[1] - hn[0], he[1] - he[0]]) / (2 * step_m)
    return float(np.hypot(*g)) if np.all(np.isfinite(g)) else 0.0


def relocalise(terrain_new: TerrainProducts, p_site: np.ndarray, sigma_m: float, T_site_rover: np.ndarray,
               cov6: np.ndarray, T_site_rover_dem: np.ndarray) -> Relocalised:
    """The target ``p_site`` (isotropic ``sigma_m``) at the new station with its corrected ``T_site_rover``."""
    T_dem_site = T_site_rover_dem @ invert_T(T_site_rover)  # site (corrected) -> the new DEM's frame
    p_dem = transform_points(T_dem_site, p_site)
    # the displacement's share of the target's horizontal sigma on the new DEM
    R = T_site_rover[:3, :3].T
    v = p_site - T_site_rover[:3, 3]
    J = np.hstack([R @ skew(v), -R])
    Rdem = T_site_rover_dem[:3, :3]
    cov_d = Rdem @ J @ cov6 @ J.T @ Rdem.T  # in the new DEM's frame (attached to the new rover)
    sig_h = float(np.sqrt(sigma_m**2 + 0.5 * (cov_d[0, 0] + cov_d[1, 1])))
    at = terrain_new.surface_at(p_dem[0], p_dem[1])  # as a pick: measured nodes first (a rock's crest)
    h_new, sz_new = at.height_m, at.sigma_z_m
    det = {"previous_down_m": float(p_dem[2])}
    var_prev = sigma_m**2 + cov_d[2, 2]
    if np.isfinite(h_new):
        slope = _slope(terrain_new, p_dem[0], p_dem[1])
        # the DEM's own sigma, and the slope times where on it the target really is (its sigma, half a cell)
        var_new = (sz_new if np.isfinite(sz_new) else 0.05) ** 2 + slope**2 * (sig_h**2 + (0.5 * terrain_new.grid.cell_m) ** 2)
        z = (p_dem[2] / var_prev + (-h_new) / var_new) / (1 / var_prev + 1 / var_new)
        var_z = 1.0 / (1 / var_prev + 1 / var_new)
        det.update(new_dem_down_m=-h_new, new_dem_sigma_m=float(np.sqrt(var_new)), slope=slope,
                   fused_down_m=float(z), height_change_m=float(p_dem[2] - z))
        p_dem = np.array([p_dem[0], p_dem[1], z])
    else:
        var_z = sigma_m**2
        det["new_dem"] = "no data at the target: the previous height is kept"
    det["sigma_down_m"] = float(np.sqrt(var_z))
    T_site_dem = invert_T(T_dem_site)
    p_new = transform_points(T_site_dem, p_dem)
    Rd = T_site_dem[:3, :3]
    cov_site = Rd @ np.diag([sigma_m**2, sigma_m**2, var_z]) @ Rd.T
    p_rover = transform_points(invert_T(T_site_rover), p_new)
    v = p_new - T_site_rover[:3, 3]
    J = np.hstack([R @ skew(v), -R])
    cov_rover = R @ cov_site @ R.T + J @ cov6 @ J.T
    return Relocalised(p_new, p_rover, cov_site, cov_rover, det)
