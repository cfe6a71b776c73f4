"""Sub-pixel refinement of SGBM's disparity: windowed 1-D Lucas-Kanade on the rectified pair.

SGBM's sub-pixel step (a parabola through its aggregated costs at d-1, d, d+1) pulls the disparity toward
whole pixels ("pixel-locking"): on the simulated stations (sample A, dunes A) the fractional parts of the
matched disparities are 2.7-5x denser within 1/8 px of an integer than within 1/8 px of a half
(:func:`locking_ratio`), and the error against the true disparity swings by +-0.1 px with the true fractional
part.  Triangulated, that terraces the ground in steps of Z^2 / (f B) (0.25 m at 12.5 m), which the DEM's
hillshade shows as stripes across the far field.

The refinement, per pixel p with SGBM's disparity d (rectified px, d = u_left - u_right):

    D(p) = argmin_D  sum_{q in W(p)} ( L(q) - R(x_q - D, y_q - e(q)) )^2

over the ``window_px`` square window W(p), linearised around every pixel's current disparity d(q):
R(x_q - D) ~ R(x_q - d(q)) - (D - d(q)) g(q), so that

    D(p) = [ sum_W g^2 d - sum_W g r ] / sum_W g^2,      r = L - R(x - d, y - e),

the gradient-weighted mean over the window of what each pixel's residual says its disparity is (a slanted
surface's disparity varies across the window; each pixel's own warp carries that).  One Gauss-Newton step: one
bilinear remap of the right image and one of its slope, three box filters (vectorised, O(1) per pixel whatever
the window; ~0.06 CPU s for a 2048 x 2048 pair, 2-3 % of its two SGBM passes).  g is the slope of the very
bilinear interpolant R was sampled from (R(x0 + 1) - R(x0), x0 = floor(x - d)), which makes the step exact
within a pixel: with a central difference instead (or its mean with the left image's) one step over- or
undershoots by the texture's fine-scale share and leaves a fraction of SGBM's locking, inverted (measured on
band-limited synthetic pairs: 0.1-0.2 px swing).  ``e`` is the pair's residual row offset, the affine model
dy = a + b x + c y the epipolar check measured (zero where it already corrected the pair): rows that disagree
by 0.05 px bias a horizontal-only estimate by 0.03-0.04 px on the ground's oriented texture (its x and y
gradients correlate), measured on the simulated stations against their true disparity.

Kept from SGBM where the window has too little x gradient to say anything (mean g^2 below ``MIN_GRAD2_DN2``)
and where the step moves the disparity by more than ``MAX_STEP_PX`` (a window straddling an occlusion edge,
where the linearisation does not hold).
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

ITERATIONS = 1  # from SGBM's start one is enough: a second moves the error by < 0.003 px (sample station A, measured)
# a refined disparity this far from SGBM's keeps SGBM's (measured: 1 px lets windows that straddle an occlusion edge
# carry the near side's disparity further; 0.3 px starts keeping SGBM's locked values on smooth ground)
MAX_STEP_PX = 0.5
MIN_GRAD2_DN2 = 1.0  # the window's mean squared x gradient (8-bit DN^2 per px^2) below which SGBM's stays


@dataclass(frozen=True)
class SubpixelFigures:
    """What the refinement did to one pair's disparity."""

    refined: float  # fraction of the valid matches refined
    kept_flat: float  # fraction kept from SGBM: too little x gradient in the window
    kept_step: float  # fraction kept from SGBM: the refinement moved them by more than MAX_STEP_PX
    median_abs_change_px: float
    locking_before: float  # locking_ratio of SGBM's disparity and of the refined one
    locking_after: float

    def as_dict(self) -> dict:
        return {k: round(float(v), 4) if np.isfinite(v) else None for k, v in self.__dict__.items()}


def locking_ratio(d: np.ndarray) -> float:
    """Pixel-locking of a disparity map: the density of its fractional parts within 1/8 px of an integer over
    their density within 1/8 px of a half (1 for a uniform spread; SGBM's own sub-pixel step gives 3-5).
    Half-open bins, so that disparities on the 1/16-px grid of SGBM and of the stored form fall 4 steps in each."""
    v = d[np.isfinite(d)]
    if not v.size:
        return float("nan")
    f = v - np.floor(v)
    near = np.count_nonzero((f < 0.125) | (f >= 0.875))
    mid = np.count_nonzero((f >= 0.375) & (f < 0.625))
    return near / mid if mid else float("nan")


def refine(d: np.ndarray, left_r: np.ndarray, right_r: np.ndarray, window_px: int,
           row_model_px=(0.0, 0.0, 0.0), min_disparity_px: float = -np.inf,
           iterations: int = ITERATIONS) -> tuple[np.ndarray, SubpixelFigures]:
    """The disparity ``d`` (px, NaN invalid) of the rectified pair refined (a new array, NaN where ``d`` is),
    and what was done.  ``row_model_px``: (a, b, c) of the right image's residual row offset dy = a + b x + c y
    (the left row y matches the right row y - dy); ``min_disparity_px``: the lowest disparity the matcher can
    give (refined values are not taken below it)."""
    valid = np.isfinite(d)
    n = int(valid.sum())
    if window_px < 1 or iterations < 1 or n == 0:
        lr = locking_ratio(d[::4, ::4])
        return d.copy(), SubpixelFigures(0.0, 0.0, 0.0, 0.0, lr, lr)
    h, w = d.shape
    L = left_r.astype(np.float32)
    R = right_r.astype(np.float32)
    # the right image's forward difference: the x slope of its bilinear interpolant between columns x and x + 1
    fx = np.empty_like(R)
    fx[:, -1] = 0
    np.subtract(R[:, 1:], R[:, :-1], out=fx[:, :-1])
    d0 = np.where(valid, d, np.float32(0)).astype(np.float32, copy=False)
    xs = np.arange(w, dtype=np.float32)[None, :]
    a, b, c = (float(v) for v in row_model_px)
    ys = (np.arange(h, dtype=np.float32)[:, None] * np.float32(1.0 - c) - np.float32(a)
          - np.float32(b) * xs)  # y - dy(x, y)
    win = (int(window_px), int(window_px))
    least = np.float32(MIN_GRAD2_DN2 * win[0] * win[1])
    # work images, written in place (each fresh one costs its page faults, on a worker thread every call)
    mx, Rw, g, gg, sgg, tmp = (np.empty_like(R) for _ in range(6))
    cur, num = d0, np.empty_like(R)
    for _ in range(iterations):
        np.subtract(xs, cur, out=mx)
        cv2.remap(R, mx, ys, cv2.INTER_LINEAR, dst=Rw, borderMode=cv2.BORDER_REPLICATE)
        # the slope of the very interpolant Rw was sampled from (bilinear: linear in x between x0 and x0 + 1)
        cv2.remap(fx, np.floor(mx, out=mx), ys, cv2.INTER_LINEAR, dst=g, borderMode=cv2.BORDER_REPLICATE)
        np.multiply(g, valid, out=g)  # invalid pixels take no part (g = 0: none of the sums below sees them)
        np.multiply(g, g, out=gg)
        cv2.boxFilter(gg, -1, win, dst=sgg, normalize=False)
        np.multiply(gg, cur, out=gg)
        cv2.boxFilter(gg, -1, win, dst=num, normalize=False)  # sum g^2 d
        np.subtract(L, Rw, out=Rw)  # the residual r
        np.multiply(g, Rw, out=g)
        cv2.boxFilter(g, -1, win, dst=tmp, normalize=False)
        np.subtract(num, tmp, out=num)  # sum g^2 d - sum g r
        enough = sgg > least
        np.divide(num, sgg, out=num, where=enough)
        np.copyto(num, cur, where=~enough)
        cur, num = num, (np.empty_like(R) if cur is d0 else cur)
    np.subtract(cur, d0, out=tmp)
    step = np.abs(tmp, out=tmp) > MAX_STEP_PX
    keep = ~enough
    keep |= step
    keep |= ~valid
    out = np.maximum(cur, np.float32(min_disparity_px), out=cur)
    np.copyto(out, d0, where=keep)
    out[~valid] = np.nan
    # the figures on every 4th row and column (a full-size median and histogram would cost a quarter of the refinement)
    sub = (slice(None, None, 4), slice(None, None, 4))
    vs, ks = valid[sub], keep[sub]
    ns = max(int(vs.sum()), 1)
    figs = SubpixelFigures(float((vs & ~ks).sum() / ns), float((vs & ~enough[sub]).sum() / ns),
                           float((vs & enough[sub] & step[sub]).sum() / ns),
                           float(np.median(np.abs(out[sub] - d[sub])[vs])) if vs.any() else 0.0,
                           locking_ratio(d[sub]), locking_ratio(out[sub]))
    return out, figs
