"""The terrain products of a workspace (DEM, DOM, sigma_z, filled) and what is computed on them.

The DEM lives in the ``site`` frame of the station's telemetry pose
(``T_site_rover`` recorded in station.yaml); everything here that involves the
rover converts through that same pose, so a later pose correction (cross-station)
stays consistent with the terrain that was built.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property
from pathlib import Path

import numpy as np

from .errors import BadInput
from .geotiff import GridSpec, read_geotiff
from .workspace import Workspace


@dataclass
class TerrainProducts:
    grid: GridSpec
    dem: np.ndarray  # height up (m), NaN nodata, [i_north, j_east]
    sigma_z: np.ndarray
    filled: np.ndarray
    dom: np.ndarray
    source: Path

    @classmethod
    def load(cls, ws: str | Path) -> "TerrainProducts":
        w = Workspace(ws)
        if w.manifest("dem") is None:
            raise BadInput("the workspace has no terrain (run mastaim terrain first)", file=str(w.root))
        d = w.stage_dir("dem")
        dem, grid, _ = read_geotiff(d / "dem.tif")
        sz, _, _ = read_geotiff(d / "sigma_z.tif")
        fl, _, _ = read_geotiff(d / "filled.tif")
        dom, _, _ = read_geotiff(d / "dom.tif")
        return cls(grid, dem.astype(np.float32), sz.astype(np.float32), fl.astype(np.uint8), dom.astype(np.float32), d)

    def _bilinear(self, arr: np.ndarray, n, e) -> np.ndarray:
        i, j = self.grid.ij_of(np.atleast_1d(n), np.atleast_1d(e))
        i0, j0 = np.floor(i).astype(int), np.floor(j).astype(int)
        ok = (i0 >= 0) & (j0 >= 0) & (i0 < self.grid.n_north - 1) & (j0 < self.grid.n_east - 1)
        out = np.full(i.shape, np.nan)
        a, b, fi, fj = i0[ok], j0[ok], (i - i0)[ok], (j - j0)[ok]
        out[ok] = ((arr[a, b] * (1 - fj) + arr[a, b + 1] * fj) * (1 - fi) + (arr[a + 1, b] * (1 - fj) + arr[a + 1, b + 1] * fj) * fi)
        return out

    def height_at(self, n, e) -> np.ndarray:
        """DEM height up (m) at site (N, E), bilinear; NaN where any of the 4 nodes is nodata."""
        return self._bilinear(self.dem, n, e)

    def sigma_at(self, n, e) -> np.ndarray:
        return self._bilinear(self.sigma_z, n, e)

    def dom_at(self, n, e) -> np.ndarray:
        """DOM reflectance (0-1) at site (N, E), bilinear; NaN where any of the 4 nodes is nodata."""
        return self._bilinear(self.dom, n, e)

    def filled_at(self, n, e) -> np.ndarray:
        i, j = self.grid.ij_of(np.atleast_1d(n), np.atleast_1d(e))
        i, j = np.rint(i).astype(int), np.rint(j).astype(int)
        ok = (i >= 0) & (j >= 0) & (i < self.grid.n_north) & (j < self.grid.n_east)
        out = np.ones(i.shape, bool)
        out[ok] = self.filled[i[ok], j[ok]] > 0
        return out

    def dom_px_to_ne(self, row: float, col: float) -> tuple[float, float]:
        """DOM/DEM GeoTIFF pixel (row from the north edge, col from the west edge) to site (N, E)."""
        i = self.grid.n_north - 1 - row
        return self.grid.north0_m + i * self.grid.cell_m, self.grid.east0_m + col * self.grid.cell_m

    @cached_property
    def scene(self):
        """open3d RaycastingScene of the DEM surface (site NED), triangles only between valid nodes."""
        import open3d as o3d

        g = self.grid
        N, E = np.meshgrid(g.north.astype(np.float32), g.east.astype(np.float32), indexing="ij")
        z = np.where(np.isfinite(self.dem), -self.dem, 0).astype(np.float32)
        V = np.column_stack([N.ravel(), E.ravel(), z.ravel()])
        ok = np.isfinite(self.dem)
        nx = g.n_east
        I, J = np.meshgrid(np.arange(g.n_north - 1), np.arange(nx - 1), indexing="ij")
        a = (I * nx + J).ravel()
        b, c = a + 1, a + nx
        d = c + 1
        okf = ok.ravel()
        t1 = np.column_stack([a, b, c])[okf[a] & okf[b] & okf[c]]
        t2 = np.column_stack([b, d, c])[okf[b] & okf[d] & okf[c]]
        mesh = o3d.t.geometry.TriangleMesh()
        mesh.vertex.positions = o3d.core.Tensor(V)
        mesh.triangle.indices = o3d.core.Tensor(np.concatenate([t1, t2]).astype(np.uint32))
        sc = o3d.t.geometry.RaycastingScene()
        sc.add_triangles(mesh)
        return sc

    def cast(self, origin_site: np.ndarray, dirs_site: np.ndarray) -> np.ndarray:
        """Distances (N,) along unit rays from one origin to the DEM surface (inf where they miss)."""
        import open3d as o3d

        rays = np.concatenate([np.broadcast_to(origin_site, dirs_site.shape), dirs_site], axis=1).astype(np.float32)
        return self.scene.cast_rays(o3d.core.Tensor(np.ascontiguousarray(rays)))["t_hit"].numpy()

    def first_hit(self, origin_site: np.ndarray, target_site: np.ndarray) -> tuple[float, np.ndarray | None]:
        """Distance along the ray origin -> target to the first DEM hit (inf if none) and the hit point."""
        import open3d as o3d

        d = np.asarray(target_site, float) - origin_site
        dist = float(np.linalg.norm(d))
        ray = np.concatenate([origin_site, d / dist]).astype(np.float32)[None]
        t = float(self.scene.cast_rays(o3d.core.Tensor(ray))["t_hit"].numpy()[0])
        return t, (origin_site + d / dist * t if np.isfinite(t) else None)

    def visibility(self, origin_site: np.ndarray, target_site: np.ndarray, tol_m: float = 0.05) -> tuple[bool, str]:
        """Whether the terrain leaves the line of sight free up to ``tol_m`` before the target."""
        dist = float(np.linalg.norm(np.asarray(target_site) - origin_site))
        t, hit = self.first_hit(origin_site, target_site)
        if not np.isfinite(t) or t >= dist - tol_m:
            return True, "clear"
        h = -hit[2]
        ground = self.height_at(hit[0], hit[1])[0]
        return False, (f"the line of sight hits the terrain {t:.2f} m from the MSCam ({dist - t:.2f} m before the target), "
                       f"at site N {hit[0]:.2f} E {hit[1]:.2f}, height {h:.2f} m"
                       + (f" (a feature {h - ground:.2f} m above the local ground)" if np.isfinite(ground) else ""))
