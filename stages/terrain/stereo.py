"""Stereo matching of one navcam pair: rectified images (``pipeline.rectify``, any camera model) and SGBM.

Disparity d = u_left - u_right in rectified pixels (the geometry that turns it
into points is ``pipeline.stereo_geometry``).
"""

from __future__ import annotations

import cv2
import numpy as np

from pipeline.rectify import Rectification, rectify_pair_models
from pipeline.rover_model import RoverModel
from pipeline.settings import StereoSettings


def rectification(model: RoverModel, left: str, right: str, downscale: int = 1) -> Rectification:
    """Rectifying maps for the pair from the rover model (both cameras on the mast head: independent of the angles)."""
    cl, cr = model.camera(left), model.camera(right)
    return rectify_pair_models(cl, cr, model.T(cr.frame, cl.frame), downscale)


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
