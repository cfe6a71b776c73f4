"""A rebuilt DEM against the truth of a synthetic station (benchmarks and tests only, never planning).

Grids are the DEM's ``[i_north, j_east]`` arrays; the truth DEM (``truth/dem.tif``)
shares the node lattice (nodes on multiples of the cell).  "Seen" nodes are
those at least one true left navcam has in its image, unoccluded on the true
scene; ground points for picking are true surface points that the true MSCam
can see and the true navcams saw.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from pipeline.formats.geotiff import GridSpec, read_geotiff
from pipeline.geometry.frames import invert_T, transform_points

from .scene import Scene
from .truth import StationTruth

BINS_M = ((2.0, 4.0), (4.0, 7.0), (7.0, 10.0), (10.0, 15.0))


def truth_on_grid(station_dir: str | Path, grid: GridSpec, name: str = "dem") -> np.ndarray:
    """``truth/<name>.tif`` resampled (by node identity) onto ``grid``; NaN outside the truth."""
    t, gt, _ = read_geotiff(Path(station_dir) / "truth" / f"{name}.tif")
    if abs(gt.cell_m - grid.cell_m) > 1e-9:
        raise ValueError(f"the grid's cell {grid.cell_m} m differs from the truth's {gt.cell_m} m")
    i0 = int(round((grid.north0_m - gt.north0_m) / grid.cell_m))
    j0 = int(round((grid.east0_m - gt.east0_m) / grid.cell_m))
    out = np.full((grid.n_north, grid.n_east), np.nan, np.float32)
    a0, b0 = max(0, -i0), max(0, -j0)
    a1, b1 = min(grid.n_north, gt.n_north - i0), min(grid.n_east, gt.n_east - j0)
    out[a0:a1, b0:b1] = t[a0 + i0:a1 + i0, b0 + j0:b1 + j0]
    return out


def envelope_error(dem: np.ndarray, dem_true: np.ndarray, r: int = 1) -> np.ndarray:
    """How far (m) each DEM cell lies outside the true heights of its (2r+1)^2 nodes (0 inside).

    A cell on a rock's edge may hold any height between the rock's and the ground's; only a
    height above or below every true height around it is an error of the reconstruction.
    """
    from scipy.ndimage import maximum_filter, minimum_filter

    t = np.where(np.isfinite(dem_true), dem_true, np.nan)
    hi = maximum_filter(np.nan_to_num(t, nan=-1e9), size=2 * r + 1)
    lo = minimum_filter(np.nan_to_num(t, nan=1e9), size=2 * r + 1)
    return np.maximum(np.maximum(dem - hi, lo - dem), 0.0)


def seen_nodes(truth: StationTruth, station, grid: GridSpec, dem_true: np.ndarray, max_range_m: float,
               scene: Scene | None = None) -> np.ndarray:
    """Grid nodes that both true navcams of at least one pair see (in their images and not occluded)."""
    scene = scene or Scene(truth.terrain)
    nn, ee = np.meshgrid(grid.north, grid.east, indexing="ij")
    rover = truth.T_site_rover[:3, 3]
    cand = np.isfinite(dem_true) & (np.hypot(nn - rover[0], ee - rover[1]) <= max_range_m)
    idx = np.flatnonzero(cand)
    P = np.column_stack([nn.ravel()[idx], ee.ravel()[idx], -dem_true.ravel()[idx]])
    seen = navcams_see(truth, station, P, scene, both=True)
    out = np.zeros(dem_true.size, bool)
    out[idx[seen]] = True
    return out.reshape(dem_true.shape)


def navcams_see(truth: StationTruth, station, P: np.ndarray, scene: Scene, both: bool = False) -> np.ndarray:
    """(N,) True where a true left navcam (``both``: and its right partner) sees site point P unoccluded."""
    seen = np.zeros(len(P), bool)
    sides = ("left", "right") if both else ("left",)
    for p in station.navcam.pairs:
        yaw, pitch = truth.mast[p.id]
        ok = ~seen
        for side in sides:
            cam = truth.rover.camera(getattr(station.navcam, f"camera_{side}"))
            T = truth.T_site_rover @ truth.rover.T_rover(cam.frame, yaw, pitch)
            pc = transform_points(invert_T(T), P)
            front = pc[:, 2] > 0.5
            uv = np.full((len(P), 2), -1e9)
            uv[front] = cam.project(pc[front])
            ok &= front & cam.in_image(uv, 2.0)
            sel = np.flatnonzero(ok)
            if sel.size:
                o = T[:3, 3]
                d = P[sel] - o
                dist = np.linalg.norm(d, axis=1)
                t, _, _ = scene.cast(o[None], (d / dist[:, None]).astype(np.float32))
                ok[sel[t < dist - 0.02]] = False
        seen |= ok
    return seen


def mscam_centre(model, T_site_rover: np.ndarray, p_site: np.ndarray, pitch_deg: float = -20.0) -> np.ndarray:
    """The MSCam's optical centre (site) with the mast yawed toward ``p_site`` (+yaw turns to rover -Y)."""
    pr = transform_points(invert_T(T_site_rover), p_site)
    yaw = float(np.rad2deg(np.arctan2(-pr[1], pr[2])))
    return transform_points(T_site_rover, model.T_rover(model.mscam.frame, yaw, pitch_deg)[:3, 3])


@dataclass
class GroundPoint:
    site_ned_m: np.ndarray  # true surface point (site NED, m)
    range_m: float  # horizontal distance from the rover origin
    mscam_site: np.ndarray  # the true MSCam centre looking at it


def ground_points(truth: StationTruth, station, n: int, seed: int, r_range_m=(2.0, 15.0),
                  scene: Scene | None = None) -> list[GroundPoint]:
    """``n`` random true surface points (rocks included), uniform in range, that the true MSCam
    sees (line of sight free on the true scene, at least its minimum range) and both true
    navcams of some pair saw."""
    scene = scene or Scene(truth.terrain)
    rng = np.random.default_rng(seed)
    T = truth.T_site_rover
    out: list[GroundPoint] = []
    top = 50.0
    while len(out) < n:
        m = 4 * n
        r = rng.uniform(*r_range_m, m)
        a = rng.uniform(-np.pi, np.pi, m)
        ne = T[:2, 3] + np.column_stack([r * np.cos(a), r * np.sin(a)])
        o = np.column_stack([ne, np.full(m, -top)]).astype(np.float32)
        t, _, _ = scene.cast(o, np.tile(np.array([0, 0, 1], np.float32), (m, 1)))
        P = np.column_stack([ne, -top + t])
        ok = np.isfinite(t)
        ok[ok] &= navcams_see(truth, station, P[ok], scene, both=True)
        for k in np.flatnonzero(ok):
            c = mscam_centre(truth.rover, T, P[k])
            d = P[k] - c
            dist = float(np.linalg.norm(d))
            if dist < truth.rover.mscam.min_range_m:
                continue
            th, _, _ = scene.cast(c[None].astype(np.float32), (d / dist)[None].astype(np.float32))
            if th[0] >= dist - 0.01:
                out.append(GroundPoint(P[k], float(r[k]), c))
            if len(out) == n:
                break
    return out
