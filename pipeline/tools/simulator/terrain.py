"""Deterministic Mars-like terrain: relief, craters, faceted rocks, regolith albedo.

Site frame: X north, Y east, Z down (metres).  The terrain is a heightfield
``h(N, E)`` (height *up*, metres) on a regular grid, plus rocks as closed convex
polyhedra sitting on it, plus an albedo made of a coarse raster on the same
grid (cm-m scale: soil patches, dust, rock colour) times two quasi-periodic
detail tiles (mm-cm scale, at incommensurate periods and rotations so that no
pattern repeats over the scene).  Optional dunes (asymmetric ripples with
meandering crests) ride on the relief.  Beyond the raster's edge a coarse far
field (1 m facets, ``far_extent_m`` wide, blended into the raster's edge)
carries the terrain to a horizon; above it the renderer draws the sky.
Everything follows from ``TerrainParams`` and its seed.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import cv2
import numpy as np
from pydantic import BaseModel, ConfigDict, Field
from scipy.spatial import ConvexHull


class RockSpec(BaseModel):
    """A placed rock: centre (site N, E, m), diameter (m), height/diameter ratio, albedo."""

    model_config = ConfigDict(extra="forbid")
    north_m: float
    east_m: float
    diameter_m: float = Field(gt=0)
    height_ratio: float = Field(0.55, gt=0, le=1.5)
    albedo: float = Field(0.16, gt=0, le=1)


class PatchSpec(BaseModel):
    """A soil patch: albedo multiplier over a fuzzy disc (site N, E, radius in m)."""

    model_config = ConfigDict(extra="forbid")
    north_m: float
    east_m: float
    radius_m: float = Field(gt=0)
    albedo_factor: float = Field(1.5, gt=0)


class TerrainParams(BaseModel):
    """Everything that defines a synthetic terrain."""

    model_config = ConfigDict(extra="forbid")
    seed: int = 7
    north_range_m: tuple[float, float] = (-24.0, 24.0)
    east_range_m: tuple[float, float] = (-24.0, 24.0)
    cell_m: float = Field(0.02, gt=0)
    slope_deg: float = 2.0
    slope_azimuth_deg: float = 60.0
    relief_m: float = 0.15  # amplitude (1 sigma) of the largest relief octave (16 m wavelength)
    relief_falloff: float = 2.8  # amplitude ratio between successive octaves (> 2: smoother at small scale)
    n_craters: int = 14
    rock_density_per_m2: float = 0.8  # rocks with diameter >= rock_min_m
    rock_min_m: float = 0.05
    rock_max_m: float = 0.6
    rock_power: float = 2.5  # cumulative N(>D) ~ D^-power
    clearings: list[tuple[float, float, float]] = []  # (north, east, radius) kept free of random rocks
    rocks: list[RockSpec] = []  # placed rocks (targets, occluders)
    patches: list[PatchSpec] = []
    base_albedo: float = 0.22
    detail_contrast: float = 0.28
    dune_height_m: float = Field(0.0, ge=0)  # crest-to-trough height of the dunes (0: none)
    dune_wavelength_m: float = Field(7.0, gt=0)  # crest spacing
    dune_azimuth_deg: float = 0.0  # direction the lee faces point to (clockwise from north)
    dune_lee_fraction: float = Field(0.3, gt=0, lt=1)  # part of a wavelength on the steep lee side
    far_extent_m: float = Field(250.0, ge=0)  # far field beyond the raster's edge (0: none)
    far_cell_m: float = Field(1.0, gt=0)


def _smooth_noise(rng, shape, cells_per_sample: float) -> np.ndarray:
    """Zero-mean, unit-std smooth noise: random lattice values upsampled with bicubic interpolation."""
    ny = int(np.ceil(shape[0] / cells_per_sample)) + 4
    nx = int(np.ceil(shape[1] / cells_per_sample)) + 4
    coarse = rng.standard_normal((ny, nx)).astype(np.float32)
    full = cv2.resize(coarse, (int(nx * cells_per_sample), int(ny * cells_per_sample)), interpolation=cv2.INTER_CUBIC)
    off = int(2 * cells_per_sample)
    out = full[off:off + shape[0], off:off + shape[1]]
    return (out - out.mean()) / (out.std() + 1e-12)


def _tile(rng, n: int) -> np.ndarray:
    """Periodic zero-mean detail tile (n x n) with a 1/f-like spectrum, unit std."""
    f = np.fft.fftfreq(n)
    fx, fy = np.meshgrid(f, f)
    fr = np.hypot(fx, fy)
    spec = (rng.standard_normal((n, n)) + 1j * rng.standard_normal((n, n)))
    amp = np.power(np.where(fr > 0, fr, 1.0), -0.9) * (fr > 0) * np.exp(-(fr / 0.35) ** 2)
    t = np.real(np.fft.ifft2(spec * amp)).astype(np.float32)
    # a little non-linearity: grains and pebbles read as bright/dark speckles
    t = (t - t.mean()) / t.std()
    t = np.tanh(0.9 * t) + 0.25 * np.sign(t) * (np.abs(t) > 2.2)
    return ((t - t.mean()) / t.std()).astype(np.float32)


@dataclass
class DetailTile:
    """A periodic tile sampled at site (N, E) with texel ``texel_m`` and rotation ``angle_rad``."""

    levels: list[np.ndarray]  # mip pyramid, level 0 = full resolution
    texel_m: float
    angle_rad: float
    offset_m: tuple[float, float]

    def sample(self, n: np.ndarray, e: np.ndarray, footprint_m: np.ndarray) -> np.ndarray:
        """Band-limited sample: trilinear between the mip levels matching the pixel footprint."""
        c, s = np.cos(self.angle_rad), np.sin(self.angle_rad)
        x = (c * (e - self.offset_m[1]) - s * (n - self.offset_m[0])) / self.texel_m
        y = (s * (e - self.offset_m[1]) + c * (n - self.offset_m[0])) / self.texel_m
        lev = np.clip(np.log2(np.maximum(footprint_m / self.texel_m, 1e-6)), 0, len(self.levels) - 1.001)
        out = np.zeros_like(x, dtype=np.float32)
        l0 = np.floor(lev).astype(np.uint8)  # small ints: the stable sort below is a radix sort
        frac = (lev - l0).astype(np.float32)
        # each sample blends its level l0 (weight 1 - frac) and l0 + 1 (weight frac), added in that order
        order = np.argsort(l0, kind="stable")
        edges = np.searchsorted(l0[order], np.arange(len(self.levels) + 1))
        lower = [order[edges[li]:edges[li + 1]] for li in range(len(self.levels))]
        for li, sel in enumerate(lower):
            if sel.size:
                out[sel] += (1.0 - frac[sel]) * _level_sample(self.levels[li], li, x[sel], y[sel])
        for li in range(1, len(self.levels)):
            sel = lower[li - 1]
            sel = sel[frac[sel] > 0]
            if sel.size:
                out[sel] += frac[sel] * _level_sample(self.levels[li], li, x[sel], y[sel])
        return out


def _level_sample(img: np.ndarray, level: int, x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """Bilinear sample of mip ``level`` at level-0 texel coordinates (x, y).

    A level-L texel k averages level-0 texels k 2^L ... (k + 1) 2^L - 1 (see ``_pyramid``): its centre is at
    level-0 coordinate k 2^L + (2^L - 1) / 2, not k 2^L.  Without that half-texel offset the texture would slide by
    (2^L - 1) / 2 texels with the view's mip level, i.e. with its range, and one ground spot would lie at
    different places in views from different ranges.
    """
    half = 0.5 * (2**level - 1)
    return _bilinear_wrap(img, (x - half) / 2**level, (y - half) / 2**level)


def _bilinear_wrap(img: np.ndarray, x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """Bilinear sample of a periodic image at pixel coordinates (x, y): pixel (0, 0) at the origin."""
    h, w = img.shape
    x0 = np.floor(x)
    y0 = np.floor(y)
    fx = (x - x0).astype(np.float32)
    fy = (y - y0).astype(np.float32)
    gx = 1 - fx
    xi, yi = x0.astype(np.int64), y0.astype(np.int64)
    if w & (w - 1) == 0 and h & (h - 1) == 0:  # the tiles' sizes: a mask is the (floor) modulo, and cheaper
        xi &= w - 1
        yi &= h - 1
        xj = (xi + 1) & (w - 1)
        yi *= w  # flat row offsets
        yj = (yi + w) & (h * w - 1)
    else:
        xi %= w
        yi %= h
        xj = (xi + 1) % w
        yi *= w
        yj = (yi + w) % (h * w)
    flat = img.ravel()
    return (flat[yi + xi] * gx + flat[yi + xj] * fx) * (1 - fy) + (flat[yj + xi] * gx + flat[yj + xj] * fx) * fy


def _pyramid(tile: np.ndarray) -> list[np.ndarray]:
    levels = [tile]
    while levels[-1].shape[0] > 8:
        t = levels[-1]
        t = 0.25 * (t[0::2, 0::2] + t[1::2, 0::2] + t[0::2, 1::2] + t[1::2, 1::2])
        levels.append(t.astype(np.float32))
    return levels


@dataclass
class Rock:
    """A convex rock: vertices (site NED, m) and outward-wound triangles; base albedo."""

    vertices: np.ndarray
    triangles: np.ndarray
    albedo: float
    top_ned: np.ndarray


class SyntheticTerrain:
    """The generated terrain: heightfield grid, rocks, albedo raster and detail tiles."""

    def __init__(self, params: TerrainParams):
        self.params = params
        p = params
        rng = np.random.default_rng(p.seed)
        self.north = np.arange(p.north_range_m[0], p.north_range_m[1] + 1e-9, p.cell_m)
        self.east = np.arange(p.east_range_m[0], p.east_range_m[1] + 1e-9, p.cell_m)
        shape = (self.north.size, self.east.size)
        N, E = np.meshgrid(self.north, self.east, indexing="ij")
        # relief: a gentle plane, then octaves of smooth noise (wavelength halves, amplitude halves)
        az = np.deg2rad(p.slope_azimuth_deg)
        h = np.tan(np.deg2rad(p.slope_deg)) * (N * np.cos(az) + E * np.sin(az))
        wl = 16.0
        amp = p.relief_m
        while wl >= 4 * p.cell_m:
            h += amp * _smooth_noise(rng, shape, wl / p.cell_m / 2.0)
            wl /= 2.0
            amp /= p.relief_falloff
        h = h.astype(np.float64)
        # craters: bowl + raised rim, degraded (depth/diameter ~ 0.08-0.15)
        for _ in range(p.n_craters):
            cn = rng.uniform(*p.north_range_m)
            ce = rng.uniform(*p.east_range_m)
            R = float(np.exp(rng.uniform(np.log(0.3), np.log(3.0))))
            if any(np.hypot(cn - a, ce - b) < R + r + 0.5 for a, b, r in p.clearings):
                continue
            d = R * 2 * rng.uniform(0.08, 0.15)
            rim = 0.25 * d
            sl = self._window(cn, ce, 3 * R)
            rr = np.hypot(N[sl] - cn, E[sl] - ce) / R
            prof = np.where(rr < 1, -d + (d + rim) * rr**2, rim * np.clip(rr, 1, None) ** -3)
            h[sl] += prof
        if p.dune_height_m > 0:
            h += self._dunes(N, E, p.cell_m)
        # the site origin is a surface point: h(0, 0) = 0
        h -= self.height_at(np.array([0.0]), np.array([0.0]), h)[0]
        self.h = h.astype(np.float32)
        # albedo raster (cm-m scale)
        # octaves from dust streaks (2 m) down to granules (8 cm): the texture far views can match
        alb = p.base_albedo * (1 + 0.12 * _smooth_noise(rng, shape, 2.0 / p.cell_m) + 0.08 * _smooth_noise(rng, shape, 0.6 / p.cell_m)
                               + 0.08 * _smooth_noise(rng, shape, 0.25 / p.cell_m) + 0.09 * _smooth_noise(rng, shape, 0.08 / p.cell_m))
        for pt in p.patches:
            sl = self._window(pt.north_m, pt.east_m, 2 * pt.radius_m)
            rr = np.hypot(N[sl] - pt.north_m, E[sl] - pt.east_m) / pt.radius_m
            wgt = 1.0 / (1.0 + np.exp((rr - 1.0) * 12.0))
            alb[sl] *= 1.0 + (pt.albedo_factor - 1.0) * wgt
        self.albedo_ground = np.clip(alb, 0.02, 0.95).astype(np.float32)
        self.rocks = self._make_rocks(rng)
        # detail tiles (mm-cm scale): two tiles, incommensurate texels and rotations
        self.tiles = [
            DetailTile(_pyramid(_tile(rng, 2048)), 0.0011, np.deg2rad(17.0), (0.13, 0.71)),
            DetailTile(_pyramid(_tile(rng, 1024)), 0.0029, np.deg2rad(-41.0), (0.37, 0.05)),
        ]

    # ------------------------------------------------------------------
    def _dunes(self, N: np.ndarray, E: np.ndarray, cell_m: float) -> np.ndarray:
        """Dune relief (m) on a grid of ``cell_m``: an asymmetric ripple (gentle stoss, steep lee)
        facing ``dune_azimuth_deg``, crests meandering and varying in height (own seeded noise)."""
        p = self.params
        rng = np.random.default_rng([p.seed, 17])
        az = np.deg2rad(p.dune_azimuth_deg)
        s = N * np.cos(az) + E * np.sin(az)
        meander = 0.6 * p.dune_wavelength_m * _smooth_noise(rng, N.shape, 12.0 / cell_m / 2.0)
        scale = np.clip(1.0 + 0.3 * _smooth_noise(rng, N.shape, 16.0 / cell_m / 2.0), 0.3, None)
        f = np.mod((s + meander) / p.dune_wavelength_m, 1.0)
        a = 1.0 - p.dune_lee_fraction
        prof = np.where(f < a, f / a, (1.0 - f) / (1.0 - a)) - 0.5
        d = (p.dune_height_m * scale * prof).astype(np.float32)
        k = 0.3 / cell_m  # round the crests and troughs (about 0.3 m)
        if k > 0.5:
            d = cv2.GaussianBlur(d, (0, 0), k, borderType=cv2.BORDER_REFLECT)
        return d.astype(np.float64)

    def inside(self, n: np.ndarray, e: np.ndarray) -> np.ndarray:
        """True where site (N, E) lies on the raster (not in the far field)."""
        p = self.params
        return ((n >= p.north_range_m[0]) & (n <= p.north_range_m[1]) & (e >= p.east_range_m[0])
                & (e <= p.east_range_m[1]))

    @cached_property
    def far_mesh(self) -> tuple[np.ndarray, np.ndarray] | None:
        """(vertices site NED float32, triangles uint32) of the far field around the raster, or None.

        Heights continue the raster's slope (levelling off over ~30 m), its long-wave relief
        and its dunes; within 8 m of the raster they blend into its edge heights.  Under the
        raster the far field stays 5 cm lower (hidden); triangles wholly under it are dropped.
        """
        p = self.params
        if p.far_extent_m <= 0:
            return None
        c = p.far_cell_m
        n0, n1 = p.north_range_m[0] - p.far_extent_m, p.north_range_m[1] + p.far_extent_m
        e0, e1 = p.east_range_m[0] - p.far_extent_m, p.east_range_m[1] + p.far_extent_m
        fn = np.arange(n0, n1 + 1e-9, c)
        fe = np.arange(e0, e1 + 1e-9, c)
        N, E = np.meshgrid(fn, fe, indexing="ij")
        rng = np.random.default_rng([p.seed, 29])
        az = np.deg2rad(p.slope_azimuth_deg)
        s = N * np.cos(az) + E * np.sin(az)
        L0, L = 30.0, 30.0
        st = np.where(np.abs(s) < L0, s, np.sign(s) * (L0 + L * np.tanh((np.abs(s) - L0) / L)))
        h = np.tan(np.deg2rad(p.slope_deg)) * st
        wl, amp = 64.0, p.relief_m * 2.0
        while wl >= 4 * c:
            h += amp * _smooth_noise(rng, N.shape, wl / c / 2.0)
            wl /= 2.0
            amp /= p.relief_falloff
        if p.dune_height_m > 0:
            h += self._dunes(N, E, c)
        # distance outside the raster (0 inside)
        dn = np.maximum(p.north_range_m[0] - N, 0) + np.maximum(N - p.north_range_m[1], 0)
        de = np.maximum(p.east_range_m[0] - E, 0) + np.maximum(E - p.east_range_m[1], 0)
        out = np.hypot(dn, de)
        edge = self.height_at(N.ravel(), E.ravel()).reshape(N.shape)  # clamped: the raster's edge heights
        w = np.clip(out / 8.0, 0, 1)
        w = w * w * (3 - 2 * w)
        h = (1 - w) * edge + w * (h - h.mean() + edge.mean())
        inside = out == 0
        h = np.where(inside, h - 0.05, h)
        V = np.column_stack([N.ravel(), E.ravel(), -h.ravel()]).astype(np.float32)
        ny, nx = N.shape
        I, J = np.meshgrid(np.arange(ny - 1, dtype=np.int64), np.arange(nx - 1, dtype=np.int64), indexing="ij")
        a = (I * nx + J).ravel()
        b, cc = a + 1, a + nx
        d = cc + 1
        # drop quads whose four corners lie more than one far cell inside the raster
        deep = ((N > p.north_range_m[0] + c) & (N < p.north_range_m[1] - c) & (E > p.east_range_m[0] + c)
                & (E < p.east_range_m[1] - c)).ravel()
        keep = ~(deep[a] & deep[b] & deep[cc] & deep[d])
        a, b, cc, d = a[keep], b[keep], cc[keep], d[keep]
        T = np.concatenate([np.column_stack([a, b, cc]), np.column_stack([b, d, cc])]).astype(np.uint32)
        return V, T

    @cached_property
    def far_tile(self) -> "DetailTile":
        """Large-scale albedo variation of the far field (0.25 m texels, 256 m period)."""
        rng = np.random.default_rng([self.params.seed, 31])
        return DetailTile(_pyramid(_tile(rng, 1024)), 0.25, np.deg2rad(23.0), (0.0, 0.0))

    def albedo_far(self, n: np.ndarray, e: np.ndarray, footprint_m: np.ndarray) -> np.ndarray:
        """Coarse albedo of the far field at site (N, E)."""
        v = self.params.base_albedo * (1.0 + 0.15 * self.far_tile.sample(n, e, footprint_m))
        return v.astype(np.float32)

    def _window(self, n: float, e: float, r: float):
        p = self.params
        i0 = max(0, int((n - r - p.north_range_m[0]) / p.cell_m))
        i1 = min(self.north.size, int((n + r - p.north_range_m[0]) / p.cell_m) + 2)
        j0 = max(0, int((e - r - p.east_range_m[0]) / p.cell_m))
        j1 = min(self.east.size, int((e + r - p.east_range_m[0]) / p.cell_m) + 2)
        return (slice(i0, i1), slice(j0, j1))

    def height_at(self, n: np.ndarray, e: np.ndarray, h: np.ndarray | None = None) -> np.ndarray:
        """Ground height up (m) at site (N, E), bilinear on the grid (rocks excluded)."""
        h = self.h if h is None else h
        p = self.params
        x = (np.asarray(e, float) - p.east_range_m[0]) / p.cell_m
        y = (np.asarray(n, float) - p.north_range_m[0]) / p.cell_m
        x = np.clip(x, 0, h.shape[1] - 1.000001)
        y = np.clip(y, 0, h.shape[0] - 1.000001)
        x0 = np.floor(x).astype(int)
        y0 = np.floor(y).astype(int)
        fx, fy = x - x0, y - y0
        return ((h[y0, x0] * (1 - fx) + h[y0, x0 + 1] * fx) * (1 - fy) + (h[y0 + 1, x0] * (1 - fx) + h[y0 + 1, x0 + 1] * fx) * fy)

    def _rock_mesh(self, rng, n: float, e: float, D: float, hr: float, albedo: float) -> Rock:
        k = 48
        u = rng.standard_normal((k, 3))
        u /= np.linalg.norm(u, axis=1, keepdims=True)
        ax = np.array([D / 2, D / 2 * rng.uniform(0.6, 1.0), D * hr / 2])
        pts = u * ax * rng.uniform(0.85, 1.15, (k, 1))
        yaw = rng.uniform(0, 2 * np.pi)
        c, s = np.cos(yaw), np.sin(yaw)
        pts = pts @ np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]]).T
        hull = ConvexHull(pts)
        v = pts[hull.vertices]
        remap = {old: i for i, old in enumerate(hull.vertices)}
        tris = np.array([[remap[a] for a in simplex] for simplex in hull.simplices])
        # outward winding
        cen = v.mean(axis=0)
        nrm = np.cross(v[tris[:, 1]] - v[tris[:, 0]], v[tris[:, 2]] - v[tris[:, 0]])
        flip = np.einsum("ij,ij->i", nrm, v[tris[:, 0]] - cen) < 0
        tris[flip] = tris[flip][:, ::-1]
        # sit on the ground, buried by ~35 % of its height; local frame is (N, E, Up)
        g = float(self.height_at(np.array([n]), np.array([e]))[0])
        zmin = v[:, 2].min()
        bury = 0.35 * (v[:, 2].max() - zmin)
        up = v[:, 2] - zmin - bury + g
        ned = np.column_stack([v[:, 0] + n, v[:, 1] + e, -up])
        # NED is left-handed w.r.t. (N, E, Up): flip winding to stay outward
        tris = tris[:, ::-1].copy()
        top = ned[np.argmin(ned[:, 2])]
        return Rock(ned, tris.astype(np.int64), albedo, top)

    def _make_rocks(self, rng) -> list[Rock]:
        p = self.params
        area = (p.north_range_m[1] - p.north_range_m[0]) * (p.east_range_m[1] - p.east_range_m[0])
        n_rocks = rng.poisson(p.rock_density_per_m2 * area)
        rocks = []
        # inverse-CDF of a truncated power law on [min, max]
        a, b, q = p.rock_min_m, p.rock_max_m, p.rock_power
        uu = rng.uniform(0, 1, n_rocks)
        D = (a**-q - uu * (a**-q - b**-q)) ** (-1 / q)
        cn = rng.uniform(*p.north_range_m, n_rocks)
        ce = rng.uniform(*p.east_range_m, n_rocks)
        hr = rng.uniform(0.35, 0.8, n_rocks)
        alb = p.base_albedo * rng.uniform(0.55, 0.95, n_rocks)
        margin = 0.8
        for i in range(n_rocks):
            if not (p.north_range_m[0] + margin < cn[i] < p.north_range_m[1] - margin
                    and p.east_range_m[0] + margin < ce[i] < p.east_range_m[1] - margin):
                continue
            if any(np.hypot(cn[i] - cn_, ce[i] - ce_) < r for cn_, ce_, r in p.clearings):
                continue
            rocks.append(self._rock_mesh(rng, cn[i], ce[i], D[i], hr[i], alb[i]))
        for rs in p.rocks:
            rocks.append(self._rock_mesh(rng, rs.north_m, rs.east_m, rs.diameter_m, rs.height_ratio, rs.albedo))
        return rocks

    # ------------------------------------------------------------------
    @cached_property
    def ground_mesh(self) -> tuple[np.ndarray, np.ndarray]:
        """(vertices (V, 3) float32 site NED, triangles (T, 3) uint32) of the heightfield."""
        N, E = np.meshgrid(self.north.astype(np.float32), self.east.astype(np.float32), indexing="ij")
        V = np.column_stack([N.ravel(), E.ravel(), -self.h.ravel()]).astype(np.float32)
        ny, nx = self.h.shape
        I, J = np.meshgrid(np.arange(ny - 1, dtype=np.uint32), np.arange(nx - 1, dtype=np.uint32), indexing="ij")
        a = (I * nx + J).ravel()
        b = a + 1
        c = a + nx
        d = c + 1
        # winding so that normals point up (-Z in NED): (a, c, b) with N down rows, E across
        T = np.concatenate([np.column_stack([a, b, c]), np.column_stack([b, d, c])]).astype(np.uint32)
        return V, T

    def albedo_at(self, n: np.ndarray, e: np.ndarray) -> np.ndarray:
        """Coarse ground albedo at site (N, E), bilinear."""
        return self.height_at(n, e, self.albedo_ground).astype(np.float32)
