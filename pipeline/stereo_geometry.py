"""Stereo geometry shared by the stages: rectified pixel + disparity -> 3-D point, with its sigma.

Frames (``pipeline.rectify``): ``p_rect = R1 @ (p_left - origin_left_m)``; rectified
pixels are an ideal pinhole (f_px, cx_px, cy_px); disparity d = u_left - u_right;
depth Z = f B / d; depth sigma sigma_z = Z^2 sigma_d / (f B).  The cloud stage
triangulates whole disparity images, the pick stage one navcam pixel, the
displacement stage its keypoints: all through these functions.
"""

from __future__ import annotations

import numpy as np

from .rectify import Rectification, rectify_points

#: 1-sigma disparity error of SGBM matches (px) used for point sigmas (SPEC §6: 0.2-0.3 px)
SIGMA_DISPARITY_PX = 0.25


def pixel_rays(rect: Rectification) -> np.ndarray:
    """Per-pixel direction (H, W, 3) in the left optical frame with unit rectified depth."""
    w, h = rect.size
    u, v = np.meshgrid(np.arange(w, dtype=np.float32), np.arange(h, dtype=np.float32))
    r = np.stack([(u - rect.cx_px) / rect.f_px, (v - rect.cy_px) / rect.f_px, np.ones_like(u)], axis=-1)
    return r @ rect.R1.astype(np.float32)  # R1^T applied to row vectors


def triangulate(rect: Rectification, disp: np.ndarray, rays: np.ndarray, sigma_d_px: float, max_range_m: float,
                thin_near_m: tuple[float, float] = (0.0, 0.0), thin: tuple[float, float] | None = None):
    """Points in the left optical frame (N, 3) float32, their pixel (row, col) and depth sigma (m).

    Thinning where pixels are far denser than any DEM cell, either by range bands (every 4th
    row and column nearer than thin_near_m[0], every 2nd nearer than thin_near_m[1]) or by the
    surface step between neighbouring pixels, ``thin = (cell_m, samples_per_cell)``: every s-th
    column and every r-th row (powers of 2, up to 8) so that about ``samples_per_cell`` remain
    across a cell, the step from one pixel to the next being hypot(Z / f, the change of Z).
    """
    fb = np.float32(rect.f_px * rect.baseline_m)
    with np.errstate(invalid="ignore", divide="ignore"):
        Z = fb / disp
    ok = np.isfinite(Z) & (Z > 0) & (Z <= max_range_m)
    h, w = disp.shape
    rr = np.arange(h)[:, None]
    cc = np.arange(w)[None, :]
    if thin is not None:
        cell, per = thin
        Zc = np.where(ok, Z, np.nan).astype(np.float32)
        lateral = Zc / np.float32(rect.f_px)
        for axis, idx in ((1, cc), (0, rr)):
            dz = np.abs(np.gradient(Zc, axis=axis))
            with np.errstate(invalid="ignore"):
                ratio = cell / (per * np.sqrt(lateral * lateral + np.nan_to_num(dz, nan=0.0) ** 2))
            stride = np.ones(Z.shape, np.int64)
            for k in (2, 4, 8):
                stride[ratio >= k] = k
            ok &= (idx & (stride - 1)) == 0
    elif thin_near_m[1] > 0:
        odd2 = (rr % 2 != 0) | (cc % 2 != 0)
        odd4 = (rr % 4 != 0) | (cc % 4 != 0)
        ok &= ~((Z < thin_near_m[1]) & odd2) & ~((Z < thin_near_m[0]) & odd4)
    v, u = np.nonzero(ok)
    z = Z[v, u]
    p = rays[v, u] * z[:, None] + np.asarray(rect.origin_left_m, np.float32)
    sigma = z * z * np.float32(sigma_d_px) / fb
    return p, v, u, sigma


def disparity_at(disp16: np.ndarray, ru: np.ndarray, rv: np.ndarray, min_valid: int = 5, max_spread_px: float = 1.0):
    """Disparity (px, NaN where unknown) at rectified pixels: the median of the valid ones in the 3x3 around,
    kept where at least ``min_valid`` of them are valid and they agree within ``max_spread_px``."""
    from .products import disparity_px

    iu, iv = np.rint(ru).astype(int), np.rint(rv).astype(int)
    h, w = disp16.shape
    out = np.full(iu.shape, np.nan)
    inside = (iu >= 1) & (iv >= 1) & (iu < w - 1) & (iv < h - 1)
    idx = np.flatnonzero(inside)
    if idx.size == 0:
        return out
    win = np.stack([disp16[iv[idx] + dy, iu[idx] + dx] for dy in (-1, 0, 1) for dx in (-1, 0, 1)], axis=1)
    win = disparity_px(win).astype(float)
    enough = np.isfinite(win).sum(1) >= min_valid
    win[~enough] = 0.0  # decided below by ``enough``; keeps nan-reductions quiet
    med = np.where(enough, np.nanmedian(win, axis=1), np.nan)
    spread = np.where(enough, np.nanmax(win, axis=1) - np.nanmin(win, axis=1), np.inf)
    ok = np.isfinite(med) & (spread < max_spread_px) & (med > 0)
    out[idx[ok]] = med[ok]
    return out


def points_at_pixels(rect: Rectification, cam_left, disp16: np.ndarray, uv: np.ndarray,
                     sigma_d_px: float = SIGMA_DISPARITY_PX, min_valid: int = 5, max_spread_px: float = 1.0):
    """3-D points of left-image pixels ``uv`` (N, 2) of ``cam_left`` (scaled like ``rect``) through the disparity.

    Returns (p_left (N, 3) m, NaN where there is no disparity; rectified (u, v, d) (N, 3); depth sigma (N,) m).
    """
    ruv = rectify_points(rect, cam_left, "left", np.atleast_2d(np.asarray(uv, float)))
    d = disparity_at(disp16, ruv[:, 0], ruv[:, 1], min_valid=min_valid, max_spread_px=max_spread_px)
    fb = rect.f_px * rect.baseline_m
    with np.errstate(invalid="ignore", divide="ignore"):
        Z = fb / d
    p_rect = np.column_stack([(ruv[:, 0] - rect.cx_px) / rect.f_px * Z, (ruv[:, 1] - rect.cy_px) / rect.f_px * Z, Z])
    p_left = p_rect @ rect.R1 + np.asarray(rect.origin_left_m, float)
    return p_left, np.column_stack([ruv, d]), Z * Z * sigma_d_px / fb
