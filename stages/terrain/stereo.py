"""Stereo of one navcam pair: rectification from the rover model, SGBM, triangulation.

Frames: the rectified left camera ``rect`` relates to the left optical frame by
``p_rect = R1 @ p_left`` (OpenCV stereoRectify).  Disparity d = u_left - u_right
in rectified pixels; depth Z = f B / d; sigma_z = Z^2 sigma_d / (f B).
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from pipeline.camera import PinholeCamera
from pipeline.rover_model import RoverModel
from pipeline.settings import StereoSettings


def scaled(cam: PinholeCamera, s: int) -> PinholeCamera:
    """The same camera for an image downsampled by ``s`` (pixel-centre convention kept)."""
    if s == 1:
        return cam
    return PinholeCamera(cam.name, cam.frame, cam.width_px // s, cam.height_px // s, cam.fx_px / s, cam.fy_px / s,
                         (cam.cx_px + 0.5) / s - 0.5, (cam.cy_px + 0.5) / s - 0.5, cam.distortion, cam.bit_depth)


@dataclass
class Rectification:
    R1: np.ndarray  # p_rect = R1 p_left
    f_px: float
    cx_px: float
    cy_px: float
    baseline_m: float
    maps_left: tuple[np.ndarray, np.ndarray]
    maps_right: tuple[np.ndarray, np.ndarray]
    size: tuple[int, int]  # (width, height) of the matched images
    scale: int


def rectification(model: RoverModel, left: str, right: str, downscale: int = 1) -> Rectification:
    """Rectifying maps for the pair, from the model's intrinsics and the right-from-left pose."""
    cl = scaled(model.camera(left), downscale)
    cr = scaled(model.camera(right), downscale)
    T_r_l = model.T(cr.frame, cl.frame)  # both on the mast head: independent of the mast angles
    size = (cl.width_px, cl.height_px)
    R1, R2, P1, P2, Q, _, _ = cv2.stereoRectify(cl.K, cl.dist, cr.K, cr.dist, size, T_r_l[:3, :3].copy(), T_r_l[:3, 3].reshape(3, 1).copy(),
                                                flags=cv2.CALIB_ZERO_DISPARITY, alpha=0)
    ml = cv2.initUndistortRectifyMap(cl.K, cl.dist, R1, P1, size, cv2.CV_32FC1)
    mr = cv2.initUndistortRectifyMap(cr.K, cr.dist, R2, P2, size, cv2.CV_32FC1)
    f = float(P1[0, 0])
    return Rectification(R1, f, float(P1[0, 2]), float(P1[1, 2]), float(-P2[0, 3] / P2[0, 0]), ml, mr, size, downscale)


def to_u8(img: np.ndarray) -> np.ndarray:
    """8-bit matching image from uint8, uint16 (scaled down) or float in [0, 1]."""
    if img.dtype == np.uint8:
        return img
    if img.dtype == np.uint16:
        return (img >> 8).astype(np.uint8)
    return np.clip(np.rint(img * 255.0), 0, 255).astype(np.uint8)


def rectify_pair(rect: Rectification, left: np.ndarray, right: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Rectified uint8 images (downsampled first when the rectification is scaled)."""
    imgs = []
    for img, maps in ((left, rect.maps_left), (right, rect.maps_right)):
        if img is None:
            imgs.append(None)
            continue
        img = to_u8(img)
        if rect.scale > 1:
            img = cv2.resize(img, rect.size, interpolation=cv2.INTER_AREA)
        imgs.append(cv2.remap(img, maps[0], maps[1], cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT, borderValue=0))
    return imgs[0], imgs[1]


MODES = {"sgbm": cv2.STEREO_SGBM_MODE_SGBM, "3way": cv2.STEREO_SGBM_MODE_SGBM_3WAY, "hh": cv2.STEREO_SGBM_MODE_HH}


def sgbm(s: StereoSettings, scale: int) -> cv2.StereoSGBM:
    nd = max(16, (s.num_disparities_px // scale + 15) // 16 * 16)
    bs = s.block_size_px
    return cv2.StereoSGBM_create(minDisparity=s.min_disparity_px // scale, numDisparities=nd, blockSize=bs,
                                 P1=s.p1_per_px2 * bs * bs, P2=s.p2_per_px2 * bs * bs, disp12MaxDiff=s.lr_max_diff_px,
                                 uniquenessRatio=s.uniqueness_ratio, speckleWindowSize=s.speckle_window_px,
                                 speckleRange=s.speckle_range_px, mode=MODES[s.mode])


def disparity(matcher: cv2.StereoSGBM, left_r: np.ndarray, right_r: np.ndarray) -> np.ndarray:
    """SGBM disparity (px, float32; NaN where invalid).  Left-right checked by SGBM (disp12MaxDiff)."""
    raw = matcher.compute(left_r, right_r)
    d = raw.astype(np.float32) / 16.0
    d[raw <= (matcher.getMinDisparity() - 1) * 16] = np.nan
    # pixels outside either rectified image carry no information
    d[(left_r == 0)] = np.nan
    return d


def pixel_rays(rect: Rectification) -> np.ndarray:
    """Per-pixel direction (H, W, 3) in the left optical frame with unit rectified depth."""
    w, h = rect.size
    u, v = np.meshgrid(np.arange(w, dtype=np.float32), np.arange(h, dtype=np.float32))
    r = np.stack([(u - rect.cx_px) / rect.f_px, (v - rect.cy_px) / rect.f_px, np.ones_like(u)], axis=-1)
    return r @ rect.R1.astype(np.float32)  # R1^T applied to row vectors


def triangulate(rect: Rectification, disp: np.ndarray, rays: np.ndarray, sigma_d_px: float, max_range_m: float,
                thin_near_m: tuple[float, float] = (0.0, 0.0)):
    """Points in the left optical frame (N, 3) float32, their pixel (row, col) and depth sigma (m).

    Near pixels are thinned where they are far denser than any DEM cell: every 4th row
    and column nearer than thin_near_m[0], every 2nd nearer than thin_near_m[1].
    """
    fb = np.float32(rect.f_px * rect.baseline_m)
    with np.errstate(invalid="ignore", divide="ignore"):
        Z = fb / disp
    ok = np.isfinite(Z) & (Z > 0) & (Z <= max_range_m)
    if thin_near_m[1] > 0:
        h, w = disp.shape
        rr = np.arange(h)[:, None]
        cc = np.arange(w)[None, :]
        odd2 = (rr % 2 != 0) | (cc % 2 != 0)
        odd4 = (rr % 4 != 0) | (cc % 4 != 0)
        ok &= ~((Z < thin_near_m[1]) & odd2) & ~((Z < thin_near_m[0]) & odd4)
    v, u = np.nonzero(ok)
    z = Z[v, u]
    p = rays[v, u] * z[:, None]
    sigma = z * z * np.float32(sigma_d_px) / fb
    return p, v, u, sigma


def disparity_path(stage_dir, pair_id: str):
    from pathlib import Path

    return Path(stage_dir) / f"disp_{pair_id}.npy"


def save_disparity16(stage_dir, pair_id: str, disp: np.ndarray) -> None:
    """Disparity stored as uint16 sixteenths of a pixel plus one (0 = invalid), raw .npy (fast to write and read)."""
    d16 = np.where(np.isfinite(disp), np.rint(disp * 16.0) + 1, 0).astype(np.uint16)
    np.save(disparity_path(stage_dir, pair_id), d16)


def load_disparity16(stage_dir, pair_id: str) -> np.ndarray | None:
    """The stored uint16 disparity of a pair (see save_disparity16), or None if there is none."""
    p = disparity_path(stage_dir, pair_id)
    return np.load(p) if p.exists() else None


def disparity_px(d16: np.ndarray) -> np.ndarray:
    """float32 disparity (px) from the stored uint16 form, NaN where invalid."""
    return np.where(d16 > 0, (d16.astype(np.float32) - 1) / 16.0, np.nan).astype(np.float32)


def load_rectification(stage_dir) -> Rectification:
    """The rectification a stereo stage recorded (``rectification.json``; no remap tables)."""
    import json
    from pathlib import Path

    m = json.loads((Path(stage_dir) / "rectification.json").read_text())
    return Rectification(np.array(m["R1"]), m["f_px"], m["cx_px"], m["cy_px"], m["baseline_m"], None, None,
                         tuple(m["size"]), m["scale"])
