"""The terrain products of a workspace (DEM, DOM, sigma_z, filled) and what is computed on them.

The DEM lives in the ``site`` frame of the station's telemetry pose
(``T_site_rover`` recorded in station.yaml); everything here that involves the
rover converts through that same pose, so a later pose correction (cross-station)
stays consistent with the terrain that was built.  A node is *measured* when it
has a height and is not flagged filled; filled nodes carry an interpolation
sigma that grows with their distance to measured data.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import cached_property
from pathlib import Path

import numpy as np

from pipeline.errors import BadInput
from pipeline.formats.geotiff import GridSpec, read_geotiff
from pipeline.run.workspace import Workspace


@dataclass
class TerrainProducts:
    grid: GridSpec
    dem: np.ndarray  # height up (m), NaN nodata, [i_north, j_east]
    sigma_z: np.ndarray
    filled: np.ndarray
    dom: np.ndarray
    source: Path
    kernel_m: np.ndarray | None = None  # Gaussian sigma (m) of a measured node's fit (its resolution), NaN elsewhere
    # where the navcams looked from: their head in site (N, E, Up, m) and the matched images' focal length (px)
    view_head_neu_m: tuple[float, float, float] | None = None
    view_f_px: float | None = None

    @classmethod
    def load(cls, ws: str | Path) -> "TerrainProducts":
        w = Workspace(ws)
        if w.manifest("dem") is None:
            raise BadInput("the workspace has no terrain (run mastaim terrain first)", file=str(w.root))
        d = w.stage_dir("dem")
        dem, grid, tags = read_geotiff(d / "dem.tif")
        sz, _, _ = read_geotiff(d / "sigma_z.tif")
        fl, _, _ = read_geotiff(d / "filled.tif")
        dom, _, _ = read_geotiff(d / "dom.tif")
        kern = read_geotiff(d / "kernel_m.tif")[0].astype(np.float32) if (d / "kernel_m.tif").exists() else None
        head, f_px = None, None
        if "navcam_head_neu_m" in tags and "navcam_f_px" in tags:
            head, f_px = tuple(float(x) for x in tags["navcam_head_neu_m"].split(",")), float(tags["navcam_f_px"])
        return cls(grid, dem.astype(np.float32), sz.astype(np.float32), fl.astype(np.uint8), dom.astype(np.float32), d,
                   kern, head, f_px)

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

    def surface_at(self, n: float, e: float) -> "SurfacePoint":
        """The DEM's height up (m) and sigma_z (m) at site (N, E) for a target on it: from the *measured*
        nodes of the bilinear stencil where it has any (their bilinear weights renormalised), from all four
        (filled) nodes only where none of them is measured.

        Filled nodes are interpolated from the widest fit: behind a rock's crest as the navcams saw it,
        they are the ground behind the rock, centimetres below the crest the measured nodes hold, and a
        plain bilinear height there mixes the two.  NaN where the stencil has no measured node and a
        node without height (the caller may snap to the nearest node with one).
        """
        g = self.grid
        fi, fj = g.ij_of(n, e)
        i0, j0 = int(np.floor(fi)), int(np.floor(fj))
        if not (0 <= i0 < g.n_north - 1 and 0 <= j0 < g.n_east - 1):
            return SurfacePoint(float("nan"), float("nan"), 0.0, False)
        a, b = fi - i0, fj - j0
        w = np.array([[(1 - a) * (1 - b), (1 - a) * b], [a * (1 - b), a * b]])
        h = self.dem[i0:i0 + 2, j0:j0 + 2].astype(float)
        s = self.sigma_z[i0:i0 + 2, j0:j0 + 2].astype(float)
        m = self.measured[i0:i0 + 2, j0:j0 + 2]
        wm = float(w[m].sum())
        if wm > 1e-9:
            return SurfacePoint(float(w[m] @ h[m] / wm), float(w[m] @ s[m] / wm), wm, False)
        if np.isfinite(h).all():
            return SurfacePoint(float((w * h).sum()), float((w * s).sum()), 0.0, True)
        return SurfacePoint(float("nan"), float("nan"), 0.0, False)

    def dom_at(self, n, e) -> np.ndarray:
        """DOM reflectance (0-1) at site (N, E), bilinear; NaN where any of the 4 nodes is nodata."""
        return self._bilinear(self.dom, n, e)

    @cached_property
    def measured(self) -> np.ndarray:
        """Nodes with a measured (not filled) height."""
        return np.isfinite(self.dem) & (self.filled == 0)

    def window(self, n: float, e: float, radius_m: float):
        """The grid window around site (N, E) that holds every node within ``radius_m``: (rows, cols) slices and
        the nodes' offsets from the spot (cells, north and east), or None where it lies off the grid."""
        g = self.grid
        fi, fj = g.ij_of(n, e)
        r = int(np.ceil(radius_m / g.cell_m))
        i0, j0 = int(np.floor(fi)) - r, int(np.floor(fj)) - r
        a0, b0 = max(i0, 0), max(j0, 0)
        a1, b1 = min(i0 + 2 * r + 2, g.n_north), min(j0 + 2 * r + 2, g.n_east)
        if a0 >= a1 or b0 >= b1:
            return None
        ii, jj = np.mgrid[a0:a1, b0:b1]
        return (slice(a0, a1), slice(b0, b1)), ii - fi, jj - fj

    def resolution_at(self, n: float, e: float, search_m: float = 0.2) -> float:
        """The DEM's resolution near site (N, E): the fit kernel sigma (m) of the nearest measured node
        within ``search_m`` (one cell without kernels or measured nodes)."""
        g = self.grid
        w = self.window(n, e, search_m) if self.kernel_m is not None else None
        if w is None:
            return g.cell_m
        win, di, dj = w
        k = self.kernel_m[win]
        d = np.where(self.measured[win] & np.isfinite(k), np.hypot(di, dj), np.inf)
        m = int(np.argmin(d))
        return float(k.flat[m]) if np.isfinite(d.flat[m]) and d.flat[m] * g.cell_m <= search_m else g.cell_m

    def pixel_footprint_at(self, n: float, e: float, plane_m: float = 0.2) -> float | None:
        """Ground spacing (m) of one navcam pixel at site (N, E) along the line of sight: the level-ground
        spacing there, slant^2 / (f (head up - height)), or less where the local plane (least squares through
        the *measured* nodes within ``plane_m``) faces the navcams more squarely, slant / f / sin(incidence).
        The spacing of the pixel rows, so that a gap that narrow is the sampling, not a hole; a slope turned
        towards grazing or away (where occlusion shadows fall, and where a plane through noisy far-field
        nodes is least sure) widens nothing beyond level ground.  None without a recorded viewpoint, without
        DEM heights within ``plane_m``, or where the spot is not below the navcams."""
        if self.view_head_neu_m is None or not self.view_f_px:
            return None
        g = self.grid
        w = self.window(n, e, plane_m)
        if w is None:
            return None
        win, di, dj = w
        dem = self.dem[win]
        near = np.hypot(di, dj) * g.cell_m <= plane_m
        known = near & np.isfinite(dem)
        if not known.any():
            return None
        hN, hE, hU = self.view_head_neu_m
        f = self.view_f_px
        h0, normal = float(dem[known].mean()), None
        ok = near & self.measured[win]
        if ok.sum() >= 3:
            h = dem[ok].astype(float)
            dn, de = di[ok] * g.cell_m, dj[ok] * g.cell_m
            (c0, sn, se), _, rank, _ = np.linalg.lstsq(np.column_stack([np.ones(dn.size), dn, de]), h - h.mean(),
                                                       rcond=None)
            if rank == 3:
                h0, normal = float(c0 + h.mean()), np.array([-sn, -se, 1.0])  # the plane's upward normal
        if hU - h0 <= 0:
            return None
        v = np.array([n - hN, e - hE, h0 - hU])  # head -> spot, (N, E, Up)
        slant = float(np.linalg.norm(v))
        level = slant * slant / (f * (hU - h0))
        if normal is None:
            return level
        facing = -float(normal @ v) / (float(np.linalg.norm(normal)) * slant)  # sin(incidence), > 0 when seen
        return min(slant / f / facing, level) if facing > 0 else level

    def support(self, n: float, e: float, radius_m: float, search_m: float = 1.0) -> "Support":
        """Measured support of site (N, E): measured nodes within ``radius_m``, and the nearest
        measured node within ``search_m`` (its distance and place)."""
        g = self.grid
        w = self.window(n, e, max(radius_m, search_m))
        if w is None:
            return Support(0, 0, None, None, None)
        win, di, dj = w
        d = np.hypot(di, dj) * g.cell_m
        m = self.measured[win]
        disc = d <= radius_m
        known = np.isfinite(self.dem[win])
        near = None
        if m.any():
            k = np.argmin(np.where(m, d, np.inf))
            if d.flat[k] <= search_m:
                near = (float(d.flat[k]), float(n + di.flat[k] * g.cell_m), float(e + dj.flat[k] * g.cell_m))
        return Support(int((m & disc).sum()), int((known & disc).sum()), *(near or (None, None, None)),
                       nodata=int((~known & disc).sum()))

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
        # node (i, j) is a = i*nx + j; cell (i, j) has a, b = a+1 (east), c = a+nx (north), d = c+1
        abc = ok[:-1, :-1] & ok[:-1, 1:] & ok[1:, :-1]
        bdc = ok[:-1, 1:] & ok[1:, 1:] & ok[1:, :-1]

        def nodes(cells: np.ndarray) -> np.ndarray:
            i, j = np.nonzero(cells)
            return i.astype(np.int64) * nx + j

        a = nodes(abc)
        t1 = np.column_stack([a, a + 1, a + nx])
        a = nodes(bdc)
        t2 = np.column_stack([a + 1, a + nx + 1, a + nx])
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

    def line_of_sight(self, origin_site: np.ndarray, target_site: np.ndarray, target_sigma_m: float = 0.0,
                      k_sigma: float = 3.0, min_depth_m: float = 0.01) -> "LineOfSight":
        """The line of sight origin -> target over the DEM, sampled every half cell.

        At a sample a fraction f of the way, the clearance is the ray's height minus the DEM's;
        its sigma combines the DEM's sigma_z there and the target's height sigma carried along
        the ray (f * target_sigma_m).  The ray is blocked where the DEM rises above it by more
        than ``k_sigma`` of that sigma and more than ``min_depth_m``.

        A target whose own spot has no DEM lies in ground the navcams did not see: an occlusion
        shadow behind a crest, say, which the MSCam, beside them on the head, may not see past
        either.  The terrain over the line's last stretch without DEM is taken as high as the higher
        of its ends, the last measured sample before it (the crest) and the target; where the ray
        passes below that by the same margins, its visibility is unconfirmed and the line is not
        clear (``unseen_*``).  (A ray rising to a target above unseen ground is judged against the
        target's height.)
        """
        o = np.asarray(origin_site, float)
        p = np.asarray(target_site, float)
        L = float(np.linalg.norm(p - o))
        step = 0.5 * self.grid.cell_m
        f = np.linspace(0.0, 1.0, max(2, int(np.ceil(L / step)) + 1))
        q = o + f[:, None] * (p - o)
        H = self.height_at(q[:, 0], q[:, 1])
        S = self.sigma_at(q[:, 0], q[:, 1])
        clear = -q[:, 2] - H
        sig = np.sqrt(np.nan_to_num(S, nan=0.0) ** 2 + (f * target_sigma_m) ** 2)
        known = np.isfinite(clear)
        blocked = known & (clear < -k_sigma * sig) & (clear < -min_depth_m)
        ds = L / (len(f) - 1)
        unseen = _unseen_below(-q[:, 2], H, np.nan_to_num(S, nan=0.0), f * target_sigma_m, -p[2], k_sigma, min_depth_m)
        los = LineOfSight(L, bool(not blocked.any() and not unseen.any()), float(blocked.sum() * ds),
                          float((~known).sum() * ds))
        if unseen.any() and not blocked.any():
            k = int(np.argmax(unseen))
            los.unseen_m = float(unseen.sum() * ds)
            los.unseen_from_m = float(f[k] * L)
            j = k
            while j > 0 and not known[j]:
                j -= 1
            if known[j] and H[j] >= -p[2]:  # the cap: the crest before the stretch, not the target itself
                los.unseen_crest = (float(q[j, 0]), float(q[j, 1]), float(H[j]))
                los.blocker = self.feature_at(q[j, 0], q[j, 1])
        if blocked.any():
            depth = np.where(blocked, -clear, -np.inf)
            k = int(np.argmax(depth))
            los.first_block_m = float(f[np.argmax(blocked)] * L)
            los.max_depth_m = float(-clear[k])
            los.max_depth_sigma = float(-clear[k] / max(sig[k], 1e-6))
            los.blocker = self.feature_at(q[k, 0], q[k, 1], q[blocked][:, :2])
        return los

    def feature_at(self, n: float, e: float, along: np.ndarray | None = None, radius_m: float = 0.3,
                   ground_m: float = 1.0) -> "Feature":
        """The terrain feature around site (N, E): its top (the highest DEM node within ``radius_m``
        of the point or of the ``along`` points) and its height above the local ground (the
        10th percentile of the DEM within ``ground_m``)."""
        g = self.grid
        pts = np.atleast_2d(along) if along is not None else np.array([[n, e]])
        lo_n, hi_n = pts[:, 0].min() - ground_m, pts[:, 0].max() + ground_m
        lo_e, hi_e = pts[:, 1].min() - ground_m, pts[:, 1].max() + ground_m
        a0 = max(int(np.floor((lo_n - g.north0_m) / g.cell_m)), 0)
        a1 = min(int(np.ceil((hi_n - g.north0_m) / g.cell_m)) + 1, g.n_north)
        b0 = max(int(np.floor((lo_e - g.east0_m) / g.cell_m)), 0)
        b1 = min(int(np.ceil((hi_e - g.east0_m) / g.cell_m)) + 1, g.n_east)
        win = self.dem[a0:a1, b0:b1]
        N = np.broadcast_to(g.north0_m + g.cell_m * np.arange(a0, a1)[:, None], win.shape)
        E = np.broadcast_to(g.east0_m + g.cell_m * np.arange(b0, b1)[None, :], win.shape)
        from scipy.spatial import cKDTree

        dist, _ = cKDTree(pts).query(np.column_stack([N.ravel(), E.ravel()]))
        dist = dist.reshape(win.shape)
        ok = np.isfinite(win)
        top_m = ok & (dist <= radius_m)
        gr = ok & (dist <= ground_m)
        if not top_m.any() or not gr.any():
            return Feature(float(n), float(e), float("nan"), float("nan"))
        k = int(np.argmax(np.where(top_m, win, -np.inf)))
        top = float(win.flat[k])
        ground = float(np.percentile(win[gr], 10))
        return Feature(float(N.flat[k]), float(E.flat[k]), top, top - ground)

    def visibility(self, origin_site: np.ndarray, target_site: np.ndarray, target_sigma_m: float = 0.0,
                   k_sigma: float = 3.0) -> tuple[bool, str]:
        """Whether the terrain leaves the line of sight free (see :meth:`line_of_sight`), and why not."""
        los = self.line_of_sight(origin_site, target_site, target_sigma_m, k_sigma)
        return los.clear, los.describe()


def _unseen_below(ray_up: np.ndarray, H: np.ndarray, S: np.ndarray, target_sig: np.ndarray, target_up: float,
                  k_sigma: float, min_depth_m: float) -> np.ndarray:
    """Samples of the stretch without DEM that reaches the target where the ray passes below its higher end.

    ``ray_up``, ``H``, ``S``: the ray's height, the DEM's (NaN: no data) and its sigma at each sample (m, up);
    ``target_sig``: the target's sigma carried along the ray; ``target_up``: the target's height.  The
    stretch's ends are the last measured sample before it (a crest casting the shadow the target lies in)
    and the target.  A sample counts where the ray is below the higher end by more than ``k_sigma`` sigmas
    (of that end and the target's) and by more than ``min_depth_m``.  A gap between two measured samples
    is not judged here: a straight ray above both its ends is above the straight line between them.
    """
    out = np.zeros(len(H), bool)
    known = np.isfinite(H)
    if known[-1]:
        return out
    i = len(H) - 1
    while i > 0 and not known[i - 1]:
        i -= 1
    ends = ([(H[i - 1], S[i - 1])] if i > 0 else []) + [(target_up, 0.0)]
    cap, cap_sig = max(ends)
    depth = cap - ray_up[i:]
    out[i:] = (depth > k_sigma * np.sqrt(cap_sig ** 2 + target_sig[i:] ** 2)) & (depth > min_depth_m)
    return out


@dataclass
class SurfacePoint:
    """The DEM at a target (see :meth:`TerrainProducts.surface_at`): height up (m), its sigma (m), the share
    of the bilinear weight on measured nodes, and whether the height came from filled nodes only."""

    height_m: float
    sigma_z_m: float
    measured_weight: float
    from_filled: bool


@dataclass
class Support:
    """DEM nodes within a pick's footprint: ``measured`` of the ``cells`` that have a height (measured or
    filled), ``nodata`` more without one (beyond an occlusion edge, say), and the nearest measured node.

    The support fraction is counted over the cells with a height: a rock's crest seen from one side has
    data only on that side, and the shadow behind it neither supports the pick nor counts against it.
    """

    measured: int
    cells: int
    nearest_m: float | None
    nearest_n: float | None
    nearest_e: float | None
    nodata: int = 0

    @property
    def fraction(self) -> float:
        return self.measured / self.cells if self.cells else 0.0


@dataclass
class Feature:
    """A terrain feature: its top (site N, E, height up, m) and its height above the local ground (m)."""

    north_m: float
    east_m: float
    top_up_m: float
    height_m: float

    def describe(self) -> str:
        if not self.height_m >= 0.03:
            return (f"the ground itself near site N {self.north_m:.2f} E {self.east_m:.2f} (height {self.top_up_m:.2f} m up, "
                    "no raised feature: the target lies below the DEM's surface there)")
        return (f"a {self.height_m:.2f} m high feature (top {self.top_up_m:.2f} m up) at site N {self.north_m:.2f} "
                f"E {self.east_m:.2f}")


@dataclass
class LineOfSight:
    """How the terrain meets a line of sight: blocked stretch, depth, blocker; stretches without DEM."""

    length_m: float
    clear: bool
    blocked_m: float = 0.0
    unknown_m: float = 0.0
    first_block_m: float | None = None
    max_depth_m: float = 0.0
    max_depth_sigma: float = 0.0
    blocker: Feature | None = field(default=None)
    unseen_m: float = 0.0  # ray below the higher end of the target's stretch without DEM (see line_of_sight)
    unseen_from_m: float | None = None
    unseen_crest: tuple[float, float, float] | None = None  # that end when it is the last measured sample (N, E, up)

    def describe(self) -> str:
        unk = f"; {self.unknown_m:.2f} m of it over no DEM data" if self.unknown_m > 0.05 else ""
        if self.clear:
            return f"clear over {self.length_m:.2f} m{unk}"
        if self.first_block_m is None and self.unseen_from_m is not None:
            if self.unseen_crest is not None:
                n, e, up = self.unseen_crest
                b = f"the last ground the navcams measured before the target ({up:.2f} m up at site N {n:.2f} E {e:.2f}"
                b += (f", on a {self.blocker.height_m:.2f} m high feature)" if self.blocker is not None
                      and self.blocker.height_m >= 0.03 else ")")
            else:
                b = "the target's own height, rising to it"
            return (f"the line of sight cannot be confirmed: {self.unseen_from_m:.2f} m from the MSCam "
                    f"({self.length_m - self.unseen_from_m:.2f} m before the target) it passes below {b}, over "
                    f"ground the navcams did not see around the target (an occlusion shadow), for "
                    f"{self.unseen_m:.2f} m of its {self.length_m:.2f} m")
        b = self.blocker.describe() if self.blocker is not None else "the terrain"
        return (f"the line of sight hits the terrain {self.first_block_m:.2f} m from the MSCam "
                f"({self.length_m - self.first_block_m:.2f} m before the target): blocked over {self.blocked_m:.2f} m "
                f"of its {self.length_m:.2f} m, by up to {self.max_depth_m:.2f} m ({self.max_depth_sigma:.0f} sigma), "
                f"by {b}{unk}")
