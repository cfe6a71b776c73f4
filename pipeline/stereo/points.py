"""Stereo geometry shared by the stages: rectified pixel + disparity -> 3-D point, with its sigma.

Frames (``pipeline.stereo.rectify``): ``p_rect = R1 @ (p_left - origin_left_m)``; rectified
pixels are an ideal pinhole (f_px, cx_px, cy_px); disparity d = u_left - u_right;
depth Z = f B / d; depth sigma sigma_z = Z^2 sigma_d / (f B).  The cloud stage
triangulates whole disparity images, the pick stage one navcam pixel, the
displacement stage its keypoints: all through these functions.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from pipeline.geometry.frames import transform_points
from pipeline.stereo.rectify import Rectification, rectify_points

if TYPE_CHECKING:
    from pipeline.rover.model import RoverModel

#: 1-sigma disparity error of SGBM matches (px) used for point sigmas (SPEC §6: 0.2-0.3 px)
SIGMA_DISPARITY_PX = 0.25


def pixel_rays(rect: Rectification, u: np.ndarray | None = None, v: np.ndarray | None = None) -> np.ndarray:
    """Direction in the left optical frame with unit rectified depth: of every pixel (H, W, 3), or of the
    rectified pixels (``u`` column, ``v`` row) given (N, 3)."""
    if u is None:
        w, h = rect.size
        u, v = np.meshgrid(np.arange(w, dtype=np.float32), np.arange(h, dtype=np.float32))
    else:
        u, v = np.asarray(u).astype(np.float32), np.asarray(v).astype(np.float32)
    r = np.stack([(u - rect.cx_px) / rect.f_px, (v - rect.cy_px) / rect.f_px, np.ones_like(u)], axis=-1)
    return r @ rect.R1.astype(np.float32)  # R1^T applied to row vectors


def rect_points(rect: Rectification, u, v, d) -> np.ndarray:
    """Points (N, 3) m in the rectified left frame of rectified pixels (``u`` column, ``v`` row) with disparity ``d``
    px: depth Z = f B / d (NaN where d is NaN; inf where it is 0)."""
    u, v, d = (np.asarray(x, float) for x in (u, v, d))
    with np.errstate(invalid="ignore", divide="ignore"):
        Z = rect.f_px * rect.baseline_m / d
    return np.column_stack([(u - rect.cx_px) / rect.f_px * Z, (v - rect.cy_px) / rect.f_px * Z, Z])


def T_left_rect(rect: Rectification) -> np.ndarray:
    """4 x 4: the rectified left frame in the left optical frame (p_left = R1^T p_rect + origin_left_m)."""
    T = np.eye(4)
    T[:3, :3], T[:3, 3] = np.asarray(rect.R1, float).T, np.asarray(rect.origin_left_m, float)
    return T


def T_base_rect(model: RoverModel, rect: Rectification, cam_frame: str, yaw_deg: float, pitch_deg: float,
                T_base_rover: np.ndarray | None = None) -> np.ndarray:
    """4 x 4: a pair's rectified left frame in ``rover`` at its mast angles (deg), or, given ``T_base_rover``,
    in that frame (e.g. ``site``): ``T_base_rover @ T_rover_left @ T_left_rect``.  ``model``: a
    :class:`pipeline.rover.model.RoverModel`; ``cam_frame``: the left camera's optical frame."""
    T = model.T_rover(cam_frame, yaw_deg, pitch_deg)
    if T_base_rover is not None:
        T = T_base_rover @ T
    return T @ T_left_rect(rect)


def _keeps_stride(n: int) -> np.ndarray:
    """Per index 0..n-1, the thinning ratio from which :func:`triangulate` drops it (float32; NaN: never).

    A pixel is kept where its index is a multiple of the stride, the largest of 2, 4, 8 that the
    ratio reaches (1 below 2): odd indices go from ratio 2, those = 2 mod 4 from 4, = 4 mod 8 from 8."""
    idx = np.arange(n)
    thr = np.full(n, np.nan, np.float32)
    thr[idx % 8 == 4] = 8
    thr[idx % 4 == 2] = 4
    thr[idx % 2 == 1] = 2
    return thr


def triangulate(rect: Rectification, disp: np.ndarray, rays: np.ndarray | None, sigma_d_px: float, max_range_m: float,
                thin_near_m: tuple[float, float] = (0.0, 0.0), thin: tuple[float, float] | None = None):
    """Points in the left optical frame (N, 3) float32, their pixel (row, col) and depth sigma (m).

    ``rays``: :func:`pixel_rays` of every pixel, or None to compute those of the points only (cheaper).
    Thinning where pixels are far denser than any DEM cell, either by range bands (every 4th
    row and column nearer than thin_near_m[0], every 2nd nearer than thin_near_m[1]) or by the
    surface step between neighbouring pixels, ``thin = (cell_m, samples_per_cell)``: every s-th
    column and every r-th row (powers of 2, up to 8) so that about ``samples_per_cell`` remain
    across a cell, the step from one pixel to the next being hypot(Z / f, the change of Z).
    """
    fb = np.float32(rect.f_px * rect.baseline_m)
    with np.errstate(invalid="ignore", divide="ignore"):
        Z = fb / disp
        ok = (Z > 0) & (Z <= max_range_m)  # NaN (no match) and inf compare False
    h, w = disp.shape
    if thin is not None:
        cell, per = thin
        Zc = np.where(ok, Z, np.float32(np.nan))
        lat2 = Zc / np.float32(rect.f_px)
        lat2 *= lat2
        for axis, thr in ((1, _keeps_stride(w)[None, :]), (0, _keeps_stride(h)[:, None])):
            # ratio = cell / (per * hypot(Z / f, |dZ|)), in place; NaN (no neighbour) counts as no change
            q = np.gradient(Zc, axis=axis)
            np.nan_to_num(q, copy=False, nan=0.0)
            q *= q
            q += lat2
            np.sqrt(q, out=q)
            q *= per
            with np.errstate(divide="ignore"):
                np.divide(cell, q, out=q)
            ok &= ~(q >= thr)
            del q
    elif thin_near_m[1] > 0:
        rr = np.arange(h)[:, None]
        cc = np.arange(w)[None, :]
        odd2 = (rr % 2 != 0) | (cc % 2 != 0)
        odd4 = (rr % 4 != 0) | (cc % 4 != 0)
        ok &= ~((Z < thin_near_m[1]) & odd2) & ~((Z < thin_near_m[0]) & odd4)
    v, u = np.nonzero(ok)
    z = Z[v, u]
    r = pixel_rays(rect, u, v) if rays is None else rays[v, u]
    p = r * z[:, None] + np.asarray(rect.origin_left_m, np.float32)
    sigma = z * z * np.float32(sigma_d_px) / fb
    return p, v, u, sigma


def disparity16(disp: np.ndarray) -> np.ndarray:
    """The stored form of a disparity map (px, NaN where invalid): uint16 sixteenths of a pixel plus one, 0 =
    invalid (OpenCV's fixed-point disparity, shifted so that 0 stays free)."""
    return np.where(np.isfinite(disp), np.rint(disp * 16.0) + 1, 0).astype(np.uint16)


def disparity_px(d16: np.ndarray) -> np.ndarray:
    """float32 disparity (px) from the stored uint16 form (:func:`disparity16`), NaN where invalid."""
    return np.where(d16 > 0, (d16.astype(np.float32) - 1) / 16.0, np.nan).astype(np.float32)


def disparity_at(disp16: np.ndarray, ru: np.ndarray, rv: np.ndarray, min_valid: int = 5, max_spread_px: float = 1.0):
    """Disparity (px, NaN where unknown) at rectified pixels: the median of the valid ones in the 3x3 around,
    kept where at least ``min_valid`` of them are valid and they agree within ``max_spread_px``."""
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
    p_rect = rect_points(rect, ruv[:, 0], ruv[:, 1], d)
    Z, fb = p_rect[:, 2], rect.f_px * rect.baseline_m
    return transform_points(T_left_rect(rect), p_rect), np.column_stack([ruv, d]), Z * Z * sigma_d_px / fb
