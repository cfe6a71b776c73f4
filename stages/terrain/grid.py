"""Gridding the cleaned cloud: DEM (height up, m), DOM, counts, filled mask, sigma_z -- range-adaptive.

Node (i, j) sits at north0 + i*cell, east0 + j*cell.  Its height is a weighted
(1/sigma^2) local plane fit to the points around it, evaluated at the node,
with Gaussian weights of a width chosen per node: the finest of
``scales_cells`` that holds enough points around the node (not all on one
side of it), and never wider than the pixel footprint there allows
(``footprint_factor`` x the along-slope ground spacing of one navcam pixel,
from the slant range and the incidence on the local plane).  So the near field
keeps its 2-cm detail while the far field, whose pixel rows land several cells
apart, is still measured in every cell.  Such nodes are *measured*.  A fit
wider than the finest must also fit its points as one plane: where its
weighted RMS residual exceeds ``max_misfit`` x the points' own sigma, the
kernel straddles a step (a rock's top on one side of the node, the ground
behind its occluding edge on the other) and its plane would carry the upper
level over the lower; such a fit is refused, for measuring and for filling.

Nodes without measured support but within ``fill_holes_cells`` of measured
ones are *filled* from the widest scale, their sigma growing with the distance
d to measured data: sigma = hypot(sigma_fit, fill_sigma_per_m * d).  Wider
gaps (occlusion shadows) stay nodata.

sigma_z of a measured node: hypot(the points' own sigma (z^2 sigma_d / (f B),
not divided by their number: neighbouring SGBM matches share their errors),
the weighted RMS residual of the plane fit (roughness, rock edges)).
"""

from __future__ import annotations

from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, fields

import cv2
import numpy as np

from pipeline.formats.geotiff import GridSpec
from pipeline.inputs.settings import GridSettings


@dataclass
class Grids:
    grid: GridSpec
    dem: np.ndarray  # float32 height up (m), NaN = nodata
    dom: np.ndarray  # float32 in [0, 1], NaN = nodata
    count: np.ndarray  # uint16 points per cell
    filled: np.ndarray  # uint8, 1 where filled (no measured support), 0 measured or nodata
    sigma_z: np.ndarray  # float32 (m), NaN = nodata
    kernel_m: np.ndarray  # float32: Gaussian sigma (m) of the fit of a measured node, NaN otherwise


@dataclass(frozen=True)
class Viewpoint:
    """Where the cloud was seen from: the navcam head in site (N, E, Up, m) and the focal length (px)."""

    head_neu_m: tuple[float, float, float]
    f_px: float


def grid_spec(gs: GridSettings, rover_ne: np.ndarray) -> GridSpec:
    c = gs.cell_m
    n_r = gs.north_range_m or (rover_ne[0] - gs.half_extent_m, rover_ne[0] + gs.half_extent_m)
    e_r = gs.east_range_m or (rover_ne[1] - gs.half_extent_m, rover_ne[1] + gs.half_extent_m)
    n0 = np.floor(n_r[0] / c) * c
    e0 = np.floor(e_r[0] / c) * c
    nn = int(np.floor((n_r[1] - n0) / c)) + 1
    ne = int(np.floor((e_r[1] - e0) / c)) + 1
    return GridSpec(float(n0), float(e0), c, nn, ne)


def _gauss(img: np.ndarray, s_cells: float) -> np.ndarray:
    """Correlation with a peak-1 Gaussian of sigma ``s_cells`` (zero outside the grid)."""
    r = int(np.ceil(3 * s_cells))
    k = np.exp(-0.5 * (np.arange(-r, r + 1) / s_cells) ** 2)
    return cv2.sepFilter2D(img, cv2.CV_64F, k, k, borderType=cv2.BORDER_CONSTANT)


@dataclass
class _Fit:
    h: np.ndarray  # height at the node
    slope: tuple[np.ndarray, np.ndarray]  # dh/dn, dh/de
    sigma: np.ndarray  # sigma_z of the node
    support: np.ndarray  # Gaussian-weighted number of points
    offset: np.ndarray  # distance (m) of the weighted centroid from the node
    dom: np.ndarray
    misfit: np.ndarray  # weighted RMS residual of the plane over the points' own sigma (~<1 on one surface)


def _plane_fits(M: dict[str, np.ndarray], X: np.ndarray, Y: np.ndarray, s_m: float) -> _Fit:
    """Weighted plane h = a + b dx + c dy about each node (X, Y) from blurred global moments."""
    m0 = M["w"]
    with np.errstate(invalid="ignore", divide="ignore"):
        mx = M["x"] - X * m0
        my = M["y"] - Y * m0
        mxx = M["xx"] - 2 * X * M["x"] + X * X * m0
        mxy = M["xy"] - X * M["y"] - Y * M["x"] + X * Y * m0
        myy = M["yy"] - 2 * Y * M["y"] + Y * Y * m0
        mh, mxh, myh = M["h"], M["xh"] - X * M["h"], M["yh"] - Y * M["h"]
        # a weak prior of zero slope keeps a fit to a single row of points defined
        mu = m0 * (0.25 * s_m) ** 2
        a11, a12, a13, a22, a23, a33 = m0, mx, my, mxx + mu, mxy, myy + mu
        c11 = a22 * a33 - a23 * a23
        c12 = a13 * a23 - a12 * a33
        c13 = a12 * a23 - a13 * a22
        c22 = a11 * a33 - a13 * a13
        c23 = a12 * a13 - a11 * a23
        c33 = a11 * a22 - a12 * a12
        det = a11 * c11 + a12 * c12 + a13 * c13
        a = (c11 * mh + c12 * mxh + c13 * myh) / det
        b = (c12 * mh + c22 * mxh + c23 * myh) / det
        c = (c13 * mh + c23 * mxh + c33 * myh) / det
        # weighted residual of the fit (the unregularised normal matrix)
        rss = (M["hh"] - 2 * (a * mh + b * mxh + c * myh)
               + a * a * m0 + b * b * mxx + c * c * myy + 2 * (a * b * mx + a * c * my + b * c * mxy))
        resid2 = np.maximum(rss / m0, 0.0)
        point_var = M["n"] / m0
        sig = np.sqrt(point_var + resid2)
        misfit = np.sqrt(resid2 / point_var)
        off = np.hypot(mx, my) / m0
        dom = M["i"] / m0
    return _Fit(a, (b, c), sig, M["n"], off, dom, misfit)


def _plane_fits_split(M: dict[str, np.ndarray], X: np.ndarray, Y: np.ndarray, s_m: float, pool) -> _Fit:
    """:func:`_plane_fits` in two halves side by side (element-wise: the same numbers; numpy releases the GIL)."""
    if pool is None or X.size < 100_000:
        return _plane_fits(M, X, Y, s_m)
    h = X.size // 2
    parts = list(pool.map(lambda sl: _plane_fits({k: v[sl] for k, v in M.items()}, X[sl], Y[sl], s_m),
                          (slice(0, h), slice(h, None))))

    def cat(a, b):
        return tuple(np.concatenate(ab) for ab in zip(a, b)) if isinstance(a, tuple) else np.concatenate([a, b])

    return _Fit(**{f.name: cat(getattr(parts[0], f.name), getattr(parts[1], f.name)) for f in fields(_Fit)})


def make_grids(north: np.ndarray, east: np.ndarray, up: np.ndarray, intensity: np.ndarray, sigma: np.ndarray,
               gs: GridSettings, rover_ne: np.ndarray, view: Viewpoint | None = None, workers: int = 1) -> Grids:
    """Grid points (site north, east, height up in m; grey 0-255; sigma_z in m) around the rover.

    ``workers`` > 1: the Gaussian blurs of the moments and the plane fits on that many threads (the same numbers)."""
    if workers > 1:
        with ThreadPoolExecutor(workers) as pool:
            return _make_grids(north, east, up, intensity, sigma, gs, rover_ne, view, pool)
    return _make_grids(north, east, up, intensity, sigma, gs, rover_ne, view, None)


def _make_grids(north, east, up, intensity, sigma, gs: GridSettings, rover_ne, view: Viewpoint | None, pool) -> Grids:
    g = grid_spec(gs, rover_ne)
    c = g.cell_m
    i = np.rint((north - g.north0_m) / c).astype(np.int64)
    j = np.rint((east - g.east0_m) / c).astype(np.int64)
    ok = (i >= 0) & (i < g.n_north) & (j >= 0) & (j < g.n_east)
    i, j = i[ok], j[ok]
    shape = (g.n_north, g.n_east)
    k = i * g.n_east + j
    n = g.n_north * g.n_east
    # moments about the grid centre (float64: keeps the centred second moments exact to ~1e-12 m^2)
    nc, ec = g.north0_m + c * (g.n_north - 1) / 2, g.east0_m + c * (g.n_east - 1) / 2
    x = north[ok].astype(np.float64) - nc
    y = east[ok].astype(np.float64) - ec
    h_ref = float(np.median(up[ok])) if ok.any() else 0.0
    h = up[ok].astype(np.float64) - h_ref
    w = 1.0 / np.maximum(sigma[ok].astype(np.float64), 1e-4) ** 2
    # each term made when summed (the grid stage's memory, and its cost in page faults, is its arrays)
    terms = {"w": lambda: w, "x": lambda: w * x, "y": lambda: w * y, "xx": lambda: w * x * x, "xy": lambda: w * x * y,
             "yy": lambda: w * y * y, "h": lambda: w * h, "xh": lambda: w * x * h, "yh": lambda: w * y * h,
             "hh": lambda: w * h * h, "n": None, "i": lambda: w * intensity[ok] / 255.0}
    S = {}
    for key, v in terms.items():
        S[key] = (np.bincount(k, minlength=n) if v is None else np.bincount(k, weights=v(), minlength=n)
                  ).astype(np.float64, copy=False).reshape(shape)
    count = S["n"]
    # node coordinates about the grid centre (xs north, ys east) and in site, by row and by column
    xs, ys = g.north - nc, g.east - ec
    ns, es = xs + nc, ys + ec
    in_range = np.hypot((ns - rover_ne[0])[:, None], (es - rover_ne[1])[None, :]) <= gs.max_range_m

    def fit(k: int, idx: np.ndarray) -> tuple[_Fit, np.ndarray]:
        """The plane fits of scale k at the flat node indices ``idx``, and which of them are good."""
        s = gs.scales_cells[k]

        def blurred(key):
            return _gauss(S[key], s).ravel()[idx]

        M = dict(zip(S, pool.map(blurred, S) if pool is not None else map(blurred, S)))
        f = _plane_fits_split(M, xs[idx // g.n_east], ys[idx % g.n_east], s * c, pool)
        good = (f.support >= gs.min_support) & (f.offset <= gs.max_offset * s * c) & np.isfinite(f.h)
        if k > 0:  # the finest kernel is as sharp as the DEM gets: at a step it holds a height between the two
            good &= f.misfit <= gs.max_misfit
        return f, good

    dem = np.full(n, np.nan)
    sig = np.full(n, np.nan)
    dom = np.full(n, np.nan)
    kern = np.full(n, np.nan)
    measured = np.zeros(n, bool)

    def take(at: np.ndarray, f: _Fit, sel: np.ndarray, s: float) -> None:
        dem[at], sig[at], dom[at], kern[at] = f.h[sel], f.sigma[sel], f.dom[sel], s * c
        measured[at] = True

    # the finest kernel first, at every node near data
    K = len(gs.scales_cells) - 1
    near = np.flatnonzero((_gauss(count, gs.scales_cells[K]) > 0).ravel() & in_range.ravel())
    f0, g0 = fit(0, near)
    take(near[g0], f0, g0, gs.scales_cells[0])
    # the rest: the widest fit gives the local plane (for the footprint) and the fill
    rest = near[~g0]
    fw, gw = fit(K, rest)
    if view is not None and rest.size:
        # the widest kernel the pixel footprint allows: slant / f / sin(incidence on the local plane)
        hN, hE, hU = view.head_neu_m
        dn, de, du = ns[rest // g.n_east] - hN, es[rest % g.n_east] - hE, fw.h + h_ref - hU
        slant = np.sqrt(dn * dn + de * de + du * du)
        nx, ny = -fw.slope[0], -fw.slope[1]
        with np.errstate(invalid="ignore"):
            sin_inc = np.abs(nx * dn + ny * de + du) / (np.sqrt(nx * nx + ny * ny + 1.0) * slant)
        footprint = slant / view.f_px / np.clip(sin_inc, 0.05, 1.0)
        allowed = np.where(np.isfinite(footprint), gs.footprint_factor * footprint, 0.0)
    else:
        allowed = np.zeros(rest.size)
    for k in range(1, K + 1):
        s = gs.scales_cells[k]
        todo = ~measured[rest] & (s * c <= allowed + 1e-9)
        if not todo.any():
            continue
        if k == K:
            sel = todo & gw
            take(rest[sel], fw, sel, s)
        else:
            f, good = fit(k, rest[todo])
            take(rest[todo][good], f, good, s)
    measured = measured.reshape(shape)
    # filling: from the widest fit, sigma growing with the distance to measured data
    filled = np.zeros(shape, np.uint8)
    if gs.fill_holes_cells > 0 and measured.any() and rest.size:
        dist = (cv2.distanceTransform((~measured).astype(np.uint8), cv2.DIST_L2, 5) * c).ravel()
        fill = ~measured.ravel()[rest] & gw & (dist[rest] <= gs.fill_holes_cells * c)
        at = rest[fill]
        dem[at], dom[at] = fw.h[fill], fw.dom[fill]
        sig[at] = np.hypot(fw.sigma[fill], gs.fill_sigma_per_m * dist[at])
        filled.ravel()[at] = 1
    dem, sig, dom, kern = dem.reshape(shape), sig.reshape(shape), dom.reshape(shape), kern.reshape(shape)
    nan = np.float32(np.nan)
    keep = np.isfinite(dem)
    return Grids(g, np.where(keep, dem + h_ref, nan).astype(np.float32),
                 np.where(keep, np.clip(dom, 0, 1), nan).astype(np.float32),
                 np.minimum(count, 65535).astype(np.uint16), filled, np.where(keep, sig, nan).astype(np.float32),
                 kern.astype(np.float32))


def hillshade(dem: np.ndarray, cell_m: float, azimuth_deg: float = 315.0, elevation_deg: float = 45.0) -> np.ndarray:
    """8-bit hillshade of a north-up DEM array [i_north, j_east] (rows flipped for display)."""
    ok = np.isfinite(dem)
    d = np.where(ok, dem, np.float32(dem[ok].mean()) if ok.any() else np.float32(0)).astype(np.float32)
    dzdn, dzde = np.gradient(d, np.float32(cell_m))
    a, e = np.deg2rad(azimuth_deg), np.deg2rad(elevation_deg)
    # surface normal (N, E, Up) ~ (-dz/dn, -dz/de, 1); sun from azimuth a (clockwise from north)
    sun = np.array([np.cos(e) * np.cos(a), np.cos(e) * np.sin(a), np.sin(e)], np.float32)
    hs = (sun[2] - sun[0] * dzdn - sun[1] * dzde) / np.sqrt(dzdn * dzdn + dzde * dzde + np.float32(1))
    hs = np.clip(hs, 0, 1) * np.float32(255)
    hs[~ok] = 0
    return hs.astype(np.uint8)[::-1]


def dom_png(dom: np.ndarray) -> np.ndarray:
    """8-bit DOM quicklook, north up, contrast stretched to the 1-99 % range."""
    if not np.any(np.isfinite(dom)):
        return np.zeros(dom.shape, np.uint8)
    lo, hi = np.nanpercentile(dom, [1, 99])
    img = np.clip((dom - lo) / max(hi - lo, 1e-6), 0, 1) * 254 + 1
    img[~np.isfinite(dom)] = 0
    return img.astype(np.uint8)[::-1]


def local_plane_residual(h: np.ndarray, sigma: np.ndarray, cell_m: float, window_m: float, out_m: float,
                         out_sigma: float, min_cells: int = 10) -> np.ndarray:
    """Each cell's height (m, NaN = nodata) minus a robust plane through the other valid cells of its
    ``window_m`` square (window sums of the plane's normal equations, the cell itself left out, solved at the cell
    by Cramer's rule in coordinates about it; robust: fitted again without the cells the first fit puts more than
    max(``out_m``, ``out_sigma`` x sigma) away).  NaN where fewer than ``min_cells`` other cells support it."""
    w = round(window_m / cell_m) | 1
    ok = np.isfinite(h)
    ii, jj = np.indices(h.shape, dtype=np.float64)
    x, y = ii * cell_m, jj * cell_m
    z = np.where(ok, h, 0.0).astype(np.float64)
    use = ok.astype(np.float64)
    res = np.full(h.shape, np.nan)

    def box(t):  # window sums without the cell itself
        return cv2.boxFilter(t, cv2.CV_64F, (w, w), normalize=False, borderType=cv2.BORDER_CONSTANT) - t

    for _ in range(2):
        # moments of the window about its own cell: u = x - x_cell, v = y - y_cell
        n, sx, sy, sz = box(use), box(use * x), box(use * y), box(use * z)
        su, sv = sx - n * x, sy - n * y
        suu = box(use * x * x) - 2 * x * sx + n * x * x
        svv = box(use * y * y) - 2 * y * sy + n * y * y
        suv = box(use * x * y) - x * sy - y * sx + n * x * y
        suz, svz = box(use * x * z) - x * sz, box(use * y * z) - y * sz
        # the plane's height at the cell: the intercept of [[n su sv] [su suu suv] [sv suv svv]] p = [sz suz svz]
        c11, c12, c13 = suu * svv - suv * suv, suv * sv - su * svv, su * suv - suu * sv
        det = n * c11 + su * c12 + sv * c13
        with np.errstate(invalid="ignore", divide="ignore"):
            fit = (sz * c11 + suz * c12 + svz * c13) / det
            good = ok & (n >= min_cells) & (np.abs(det) > 1e-12 * np.maximum(n, 1.0) ** 3 * cell_m ** 4)
        res = np.where(good, h - fit, np.nan)
        with np.errstate(invalid="ignore"):
            use = (ok & ~(np.abs(res) > np.maximum(out_m, out_sigma * sigma))).astype(np.float64)
    return res


def lone_spikes(h: np.ndarray, sigma: np.ndarray, cell_m: float, gs: GridSettings) -> np.ndarray:
    """Cells (bool) more than ``gs.despike_m`` and ``gs.despike_sigma`` x sigma_z from the robust plane of their
    neighbourhood (:func:`local_plane_residual`) with no such cell among their 8 neighbours: stray points, since
    ground and rocks span many cells.  None when ``gs.despike_m`` is 0."""
    if gs.despike_m <= 0:
        return np.zeros(h.shape, bool)
    res = local_plane_residual(h, sigma, cell_m, gs.despike_window_m, gs.despike_m, gs.despike_sigma)
    with np.errstate(invalid="ignore"):
        spike = (np.abs(res) > gs.despike_m) & (np.abs(res) > gs.despike_sigma * sigma)
    s8 = spike.astype(np.uint8)
    around = cv2.boxFilter(s8, cv2.CV_16U, (3, 3), normalize=False, borderType=cv2.BORDER_CONSTANT) - s8
    return spike & (around == 0)
