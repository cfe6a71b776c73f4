"""Stereo matching of one navcam pair: SGBM on the images rectified by ``pipeline.stereo.rectify`` (any camera
model).

Disparity d = u_left - u_right in rectified pixels (the geometry that turns it
into points is ``pipeline.stereo.points``).
"""

from __future__ import annotations

import cv2
import numpy as np

from pipeline.inputs.settings import StereoSettings

MODES = {"sgbm": cv2.STEREO_SGBM_MODE_SGBM, "3way": cv2.STEREO_SGBM_MODE_SGBM_3WAY, "hh": cv2.STEREO_SGBM_MODE_HH}


def sgbm(s: StereoSettings, scale: int) -> cv2.StereoSGBM:
    nd = max(16, (s.num_disparities_px // scale + 15) // 16 * 16)
    bs = s.block_size_px
    return cv2.StereoSGBM_create(minDisparity=s.min_disparity_px // scale, numDisparities=nd, blockSize=bs,
                                 P1=s.p1_per_px2 * bs * bs, P2=s.p2_per_px2 * bs * bs, disp12MaxDiff=s.lr_max_diff_px,
                                 uniquenessRatio=s.uniqueness_ratio, speckleWindowSize=s.speckle_window_px,
                                 speckleRange=s.speckle_range_px, mode=MODES[s.mode])


#: OpenCV's SGBM rounds its sub-pixel offset as trunc((16 a + D) / 2D), truncating toward zero:
#: offsets below -1/32 px come out 1/16 px too large, +15/512 px on average (uniform fractions)
SUBPIXEL_ROUNDING_PX = 15.0 / 512.0


def disparity(matcher: cv2.StereoSGBM, left_r: np.ndarray, right_r: np.ndarray) -> np.ndarray:
    """One SGBM pass: disparity (px, float32; NaN where invalid), left-right checked (disp12MaxDiff),
    corrected for OpenCV's sub-pixel rounding."""
    # SGBM leaves the first minDisparity + numDisparities columns unmatched (no room to search):
    # pad both images on the left so that the left image's edge is matched too
    pad = matcher.getMinDisparity() + matcher.getNumDisparities()
    lp = cv2.copyMakeBorder(left_r, 0, 0, pad, 0, cv2.BORDER_CONSTANT, value=0)
    rp = cv2.copyMakeBorder(right_r, 0, 0, pad, 0, cv2.BORDER_CONSTANT, value=0)
    raw = matcher.compute(lp, rp)[:, pad:]
    d = raw.astype(np.float32) / 16.0 - np.float32(SUBPIXEL_ROUNDING_PX)
    d[raw <= (matcher.getMinDisparity() - 1) * 16] = np.nan
    # pixels outside either rectified image carry no information
    d[(left_r == 0)] = np.nan
    return d


def match(matcher: cv2.StereoSGBM, left_r: np.ndarray, right_r: np.ndarray, s: StereoSettings) -> np.ndarray:
    """The disparity of a rectified pair: SGBM, and (``flip_pass``) SGBM again on the pair turned
    upside down; the two must agree within ``pass_agreement_px`` and are averaged.

    SGBM aggregates its costs along paths that all run downward (5 paths in mode "sgbm", 3 in
    "3way"), so on the ground, whose disparity grows downward, every match is pulled toward the
    smaller disparities above it: -0.25 px ("sgbm"), -0.11 px ("3way"), i.e. a DEM biased low by
    millimetres near and centimetres far.  The upside-down pass is biased the other way; their
    mean is not, and their disagreement flags unreliable matches.
    """
    d = sgbm_pass(matcher, left_r, right_r, flipped=False)
    if not s.flip_pass:
        return d
    return combine_passes(d, sgbm_pass(matcher, left_r, right_r, flipped=True), s)


def sgbm_pass(matcher: cv2.StereoSGBM, left_r: np.ndarray, right_r: np.ndarray, flipped: bool) -> np.ndarray:
    """One of :func:`match`'s passes: :func:`disparity` of the pair as it is, or (``flipped``) of the
    pair turned upside down, turned back (the two run independently: the stereo stage puts them on two cores)."""
    if not flipped:
        return disparity(matcher, left_r, right_r)
    return disparity(matcher, np.ascontiguousarray(left_r[::-1]), np.ascontiguousarray(right_r[::-1]))[::-1]


def combine_passes(d: np.ndarray, d_flipped: np.ndarray, s: StereoSettings) -> np.ndarray:
    """The mean of the two passes where they agree within ``pass_agreement_px``, NaN elsewhere."""
    with np.errstate(invalid="ignore"):
        agree = np.abs(d - d_flipped) <= s.pass_agreement_px
    return np.where(agree, 0.5 * (d + d_flipped), np.nan).astype(np.float32)


def clean_disparity(d: np.ndarray, left_r: np.ndarray, right_r: np.ndarray, s: StereoSettings) -> dict:
    """Remove, in place, matches that carry no information; returns the count removed per cause.

    - featureless: the left window's grey-level standard deviation is below ``min_texture_dn``
      (the sky, a dark featureless band, where SGBM matches noise to noise);
    - border: the window reaches the rectified images' edge or their black surround, in the
      left image or, through the match, in the right one (partial windows match anything);
    - edge: within ``edge_window_px`` of a disparity jump of more than ``edge_jump_px`` (an
      occlusion edge, where SGBM's windows carry the near surface's disparity onto the far
      one: points floating behind rocks);
    - uncorrelated: the left window and the right window the match points at (each pixel at its own disparity)
      correlate below ``min_match_ncc``: texture is common to both images, noise is not, so a window whose grey
      levels vary (passing ``min_texture_dn``) but do not recur in the other image matched noise to noise (a
      JPEG's blocking and a sensor's noise on smooth sand: whatever DN threshold passes real texture on one
      camera passes another camera's noise).  Checked only where the window's grey std is below
      ``ncc_max_texture_dn``: well above any noise, SGBM's match holds, and a low correlation there is a
      window straddling a rock's occluding edge (its near and far sides warp apart), not noise.
    """
    win = s.texture_window_px
    f = left_r.astype(np.float32)
    m = cv2.boxFilter(f, -1, (win, win), borderType=cv2.BORDER_REFLECT)
    m2 = cv2.boxFilter(f * f, -1, (win, win), borderType=cv2.BORDER_REFLECT)
    var_l = np.maximum(m2 - m * m, 0)
    flat = np.sqrt(var_l) < s.min_texture_dn
    r = s.block_size_px // 2 + s.border_px
    k = np.ones((2 * r + 1, 2 * r + 1), np.uint8)

    def inner(img):
        ok = (img > 0).astype(np.uint8)
        ok[:r], ok[-r:], ok[:, :r], ok[:, -r:] = 0, 0, 0, 0
        return cv2.erode(ok, k).astype(bool)

    okl, okr = inner(left_r), inner(right_r)
    valid = np.isfinite(d)
    h, w = d.shape
    # the right image's pixel of each match: is its window inside the right image?
    mapx = np.where(valid, np.arange(w, dtype=np.float32)[None, :] - d, -10.0).astype(np.float32)
    mapy = np.broadcast_to(np.arange(h, dtype=np.float32)[:, None], (h, w)).astype(np.float32)
    in_right = cv2.remap(okr.astype(np.uint8), mapx, mapy, cv2.INTER_NEAREST, borderMode=cv2.BORDER_CONSTANT,
                         borderValue=0).astype(bool)
    border = valid & (~okl | ~in_right)
    edge = np.zeros(d.shape, bool)
    if s.edge_jump_px > 0:
        edge = occlusion_edges(d, s.edge_jump_px, s.edge_window_px)
    uncorrelated = np.zeros(d.shape, bool)
    if s.min_match_ncc > -1:
        # the window's unmatched pixels sampled at their valid neighbours' mean disparity
        box = lambda a: cv2.boxFilter(a, -1, (win, win), borderType=cv2.BORDER_CONSTANT)  # noqa: E731
        n_valid = box(valid.astype(np.float32))
        with np.errstate(invalid="ignore", divide="ignore"):
            d_fill = np.where(valid, d, box(np.where(valid, d, 0).astype(np.float32)) / n_valid)
        mx = np.where(np.isfinite(d_fill), np.arange(w, dtype=np.float32)[None, :] - d_fill, -10.0).astype(np.float32)
        weak = var_l < s.ncc_max_texture_dn ** 2
        uncorrelated = valid & weak & (match_ncc(f, m, var_l, right_r, mx, mapy, win) < s.min_match_ncc)
    bad = flat | border | edge | uncorrelated
    out = {"featureless": int((valid & flat).sum()), "border": int((border & ~flat).sum()),
           "edge": int((edge & ~flat & ~border).sum()),
           "uncorrelated": int((uncorrelated & ~flat & ~border & ~edge).sum())}
    d[bad] = np.nan
    return out


def occlusion_edges(d: np.ndarray, jump_px: float, k: int, reach_px: int = 64) -> np.ndarray:
    """Valid matches within ``k`` px of an occlusion edge, where SGBM's windows carry the near
    surface's disparity onto the far one (points floating just beyond a rock's outline).

    Two signatures: a jump of more than ``jump_px`` within the (2k+1)^2 window (top and right
    edges of near objects), and, on the left edges, where the far surface is hidden from the
    right camera and the left-right check leaves a hole, the first k valid pixels right of a hole
    whose disparity is above every valid one within ``reach_px`` to the left by more than ``jump_px``.
    """
    valid = np.isfinite(d)
    ke = np.ones((2 * k + 1, 2 * k + 1), np.uint8)
    hi = cv2.dilate(np.where(valid, d, -1e6).astype(np.float32), ke)
    lo = cv2.erode(np.where(valid, d, 1e6).astype(np.float32), ke)
    edge = valid & (hi - lo > jump_px) & (hi > -1e5) & (lo < 1e5)
    # windows over the pixels to the left only: x - n .. x - 1 (kernel of n + 1, anchor at its end)
    left = lambda n: np.r_[np.ones(n, np.uint8), 0][None, :]  # noqa: E731
    left_max = cv2.dilate(np.where(valid, d, -1e6).astype(np.float32), left(reach_px), anchor=(reach_px, 0),
                          borderType=cv2.BORDER_CONSTANT, borderValue=-1e6)
    start = valid.copy()
    start[:, 1:] &= ~valid[:, :-1]  # the first valid pixel right of a hole
    start[:, 0] = False
    with np.errstate(invalid="ignore"):
        start &= d - left_max > jump_px
    # and the k - 1 pixels after it: x - (k - 1) .. x
    band = cv2.dilate(start.astype(np.uint8), np.ones((1, k), np.uint8), anchor=(k - 1, 0),
                      borderType=cv2.BORDER_CONSTANT, borderValue=0).astype(bool) & valid
    return edge | band


def match_ncc(f: np.ndarray, m: np.ndarray, var_l: np.ndarray, right_r: np.ndarray, mapx: np.ndarray,
              mapy: np.ndarray, win: int) -> np.ndarray:
    """The zero-mean normalised correlation of each left window (``f``, its box mean ``m`` and variance ``var_l``)
    with the right image sampled where each of its pixels matched (``mapx``, ``mapy``: bilinear)."""
    r = cv2.remap(right_r.astype(np.float32), mapx, mapy, cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT,
                  borderValue=0)
    box = lambda a: cv2.boxFilter(a, -1, (win, win), borderType=cv2.BORDER_REFLECT)  # noqa: E731
    mr = box(r)
    var_r = np.maximum(box(r * r) - mr * mr, 0)
    cov = box(f * r) - m * mr
    with np.errstate(invalid="ignore", divide="ignore"):
        return cov / np.sqrt(var_l * var_r)
