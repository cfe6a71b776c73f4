"""Gridding the cleaned cloud: DEM (height up, m), DOM, counts, hole mask, expected sigma_z.

Cell (i, j) is centred on the grid node north0 + i*cell, east0 + j*cell and
averages the points inside it, weighted by 1/sigma^2.  Small holes (no point,
but valid cells around) are filled by normalised convolution and flagged.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from pipeline.geotiff import GridSpec
from pipeline.settings import GridSettings


@dataclass
class Grids:
    grid: GridSpec
    dem: np.ndarray  # float32, NaN = nodata
    dom: np.ndarray  # float32 in [0, 1], NaN = nodata
    count: np.ndarray  # uint16 points per cell
    filled: np.ndarray  # uint8, 1 where hole-filled
    sigma_z: np.ndarray  # float32 (m), NaN = nodata


def grid_spec(gs: GridSettings, rover_ne: np.ndarray) -> GridSpec:
    c = gs.cell_m
    n_r = gs.north_range_m or (rover_ne[0] - gs.half_extent_m, rover_ne[0] + gs.half_extent_m)
    e_r = gs.east_range_m or (rover_ne[1] - gs.half_extent_m, rover_ne[1] + gs.half_extent_m)
    n0 = np.floor(n_r[0] / c) * c
    e0 = np.floor(e_r[0] / c) * c
    nn = int(np.floor((n_r[1] - n0) / c)) + 1
    ne = int(np.floor((e_r[1] - e0) / c)) + 1
    return GridSpec(float(n0), float(e0), c, nn, ne)


def make_grids(xyz: np.ndarray, intensity: np.ndarray, sigma: np.ndarray, gs: GridSettings,
               rover_ne: np.ndarray) -> Grids:
    g = grid_spec(gs, rover_ne)
    i = np.rint((xyz[:, 0] - g.north0_m) / g.cell_m).astype(np.int64)
    j = np.rint((xyz[:, 1] - g.east0_m) / g.cell_m).astype(np.int64)
    inside = (i >= 0) & (i < g.n_north) & (j >= 0) & (j < g.n_east)
    i, j = i[inside], j[inside]
    h = -xyz[inside, 2].astype(np.float64)
    w = 1.0 / np.maximum(sigma[inside].astype(np.float64), 1e-4) ** 2
    k = i * g.n_east + j
    n = g.n_north * g.n_east
    cnt = np.bincount(k, minlength=n)
    sw = np.bincount(k, weights=w, minlength=n)
    with np.errstate(invalid="ignore", divide="ignore"):
        dem = np.bincount(k, weights=w * h, minlength=n) / sw
        dom = np.bincount(k, weights=w * intensity[inside] / 255.0, minlength=n) / sw
        sig = np.sqrt(cnt / sw)
    shape = (g.n_north, g.n_east)
    dem, dom, sig, cnt = dem.reshape(shape), dom.reshape(shape), sig.reshape(shape), cnt.reshape(shape)
    valid = cnt > 0
    # range limit from the rover
    nn, ee = np.meshgrid(g.north, g.east, indexing="ij")
    in_range = np.hypot(nn - rover_ne[0], ee - rover_ne[1]) <= gs.max_range_m
    filled = np.zeros(shape, np.uint8)
    r = gs.fill_holes_cells
    if r > 0:
        ksz = (2 * r + 1, 2 * r + 1)
        vf = valid.astype(np.float32)
        num = cv2.blur(np.where(valid, dem, 0).astype(np.float32), ksz, borderType=cv2.BORDER_CONSTANT)
        den = cv2.blur(vf, ksz, borderType=cv2.BORDER_CONSTANT)
        numd = cv2.blur(np.where(valid, dom, 0).astype(np.float32), ksz, borderType=cv2.BORDER_CONSTANT)
        nums = cv2.blur(np.where(valid, sig, 0).astype(np.float32), ksz, borderType=cv2.BORDER_CONSTANT)
        # a hole is small when at least half of its neighbourhood is measured
        hole = ~valid & (den >= 0.5) & in_range
        dem = np.where(hole, num / np.maximum(den, 1e-6), dem)
        dom = np.where(hole, numd / np.maximum(den, 1e-6), dom)
        sig = np.where(hole, nums / np.maximum(den, 1e-6), sig)
        filled[hole] = 1
        valid = valid | hole
    keep = valid & in_range
    nan = np.float32(np.nan)
    return Grids(g, np.where(keep, dem, nan).astype(np.float32), np.where(keep, dom, nan).astype(np.float32),
                 np.minimum(cnt, 65535).astype(np.uint16), (filled & keep).astype(np.uint8),
                 np.where(keep, sig, nan).astype(np.float32))


def hillshade(dem: np.ndarray, cell_m: float, azimuth_deg: float = 315.0, elevation_deg: float = 45.0) -> np.ndarray:
    """8-bit hillshade of a north-up DEM array [i_north, j_east] (rows flipped for display)."""
    d = np.nan_to_num(dem, nan=float(np.nanmean(dem)) if np.any(np.isfinite(dem)) else 0.0)
    dzdn, dzde = np.gradient(d, cell_m)
    a, e = np.deg2rad(azimuth_deg), np.deg2rad(elevation_deg)
    # surface normal (N, E, Up) ~ (-dz/dn, -dz/de, 1); sun from azimuth a (clockwise from north)
    nrm = np.stack([-dzdn, -dzde, np.ones_like(d)], axis=-1)
    nrm /= np.linalg.norm(nrm, axis=-1, keepdims=True)
    sun = np.array([np.cos(e) * np.cos(a), np.cos(e) * np.sin(a), np.sin(e)])
    hs = np.clip(nrm @ sun, 0, 1) * 255.0
    hs[~np.isfinite(dem)] = 0
    return hs.astype(np.uint8)[::-1]


def dom_png(dom: np.ndarray) -> np.ndarray:
    """8-bit DOM quicklook, north up, contrast stretched to the 1-99 % range."""
    if not np.any(np.isfinite(dom)):
        return np.zeros(dom.shape, np.uint8)
    lo, hi = np.nanpercentile(dom, [1, 99])
    img = np.clip((dom - lo) / max(hi - lo, 1e-6), 0, 1) * 254 + 1
    img[~np.isfinite(dom)] = 0
    return img.astype(np.uint8)[::-1]
