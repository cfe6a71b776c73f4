"""Residual epipolar misalignment of a rectified pair, measured on feature matches and corrected (SPEC §12).

Rectification puts a point on the same row of both images only if the camera
models are right; a real pair's models drift with temperature and epoch, and
the rows then disagree by a (nearly) constant offset: 1.5 px on the real
Curiosity sol-1431 pair.  SGBM searches along rows only, so such an offset
costs matches and biases them.

Measured per pair: SIFT features of the two rectified images, matched (ratio
test, mutual), kept where the match is a plausible stereo match (|dy| <
``MAX_DY_PX``, disparity > -2 px); ``dy = y_left - y_right`` (rectified px).
An affine model ``dy = a + b x + c y`` (x, y rectified left pixels) is fitted
by least squares with 3-sigma clipping (sigma from the MAD).  Corrected when
the model's rms over the matches exceeds ``THRESHOLD_PX`` (0.2 px) and at
least ``MIN_MATCHES`` matches support it: the right image is rectified again
from the original with its remap rows moved by the model, ``R'(x, y) =
R(x, y - dy(x, y))`` (one interpolation, as without the correction; dy taken
at the right pixel's (x, y): with b ~ 1e-3 px/px and disparities below 100 px
that differs from the left pixel's by < 0.1 px), and measured again on new
matches of the corrected pair.  Below the threshold the pair is left exactly
as it was (the measurement is reported all the same).
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from pipeline.stereo.rectify import Rectification, rectify_pair

THRESHOLD_PX = 0.2
MAX_WIDTH_PX = 1024  # wider pairs are measured on a k x k area-averaged copy (k = ceil(width / 1024))
MIN_MATCHES = 30
MAX_DY_PX = 8.0
N_FEATURES = 1500
RATIO = 0.75


@dataclass(frozen=True)
class EpipolarAlignment:
    """One pair's vertical disparity of matches (px, ``dy = y_left - y_right``) before and after the correction."""

    n_matches: int
    median_dy_px: float
    median_abs_dy_px: float
    p90_abs_dy_px: float
    model_px: tuple[float, float, float]  # dy = a + b x + c y (px, px/px, px/px)
    model_rms_px: float  # rms of the model over the matches: the size of the misalignment
    corrected: bool
    median_abs_dy_after_px: float  # the matches' |dy| after the correction (= before when not corrected)
    p90_abs_dy_after_px: float

    def as_dict(self) -> dict:
        r = lambda v: None if not np.isfinite(v) else round(float(v), 4)  # noqa: E731
        return {"n_matches": self.n_matches, "median_dy_px": r(self.median_dy_px),
                "median_abs_dy_px": r(self.median_abs_dy_px), "p90_abs_dy_px": r(self.p90_abs_dy_px),
                "model_px": [float(v) for v in self.model_px], "model_rms_px": r(self.model_rms_px),
                "corrected": self.corrected, "median_abs_dy_after_px": r(self.median_abs_dy_after_px),
                "p90_abs_dy_after_px": r(self.p90_abs_dy_after_px)}


def stereo_matches(left_r: np.ndarray, right_r: np.ndarray, n_features: int = N_FEATURES) -> tuple[np.ndarray, np.ndarray]:
    """Matched SIFT keypoints (N, 2) of two rectified uint8 images (ratio test and mutual best match), kept where
    they could be a stereo match: |dy| < ``MAX_DY_PX`` and disparity > -2 px."""
    sift = cv2.SIFT_create(n_features)
    kl, dl = sift.detectAndCompute(left_r, (left_r > 0).astype(np.uint8))
    kr, dr = sift.detectAndCompute(right_r, (right_r > 0).astype(np.uint8))
    if dl is None or dr is None or len(kl) < 2 or len(kr) < 2:
        return np.zeros((0, 2)), np.zeros((0, 2))
    bf = cv2.BFMatcher(cv2.NORM_L2)
    fwd = bf.knnMatch(dl, dr, k=2)
    back = {m.queryIdx: m.trainIdx for m in bf.match(dr, dl)}
    good = [a for a, b in (p for p in fwd if len(p) == 2) if a.distance < RATIO * b.distance
            and back.get(a.trainIdx) == a.queryIdx]
    pl = np.array([kl[g.queryIdx].pt for g in good]).reshape(-1, 2)
    pr = np.array([kr[g.trainIdx].pt for g in good]).reshape(-1, 2)
    dy, dx = pl[:, 1] - pr[:, 1], pl[:, 0] - pr[:, 0]
    ok = (np.abs(dy) < MAX_DY_PX) & (dx > -2.0)
    return pl[ok], pr[ok]


def fit_dy(pl: np.ndarray, pr: np.ndarray, clip: float = 3.0, iters: int = 5) -> tuple[np.ndarray, np.ndarray]:
    """The affine model (a, b, c) of dy = a + b x + c y over matches, least squares with ``clip``-sigma clipping
    (sigma = 1.4826 MAD, at least 0.05 px); returns (model, inlier mask)."""
    dy = pl[:, 1] - pr[:, 1]
    A = np.column_stack([np.ones(len(dy)), pl[:, 0], pl[:, 1]])
    keep = np.ones(len(dy), bool)
    c = np.zeros(3)
    for _ in range(iters):
        if keep.sum() < 3:
            break
        c, *_ = np.linalg.lstsq(A[keep], dy[keep], rcond=None)
        r = dy - A @ c
        sig = max(1.4826 * float(np.median(np.abs(r[keep] - np.median(r[keep])))), 0.05)
        new = np.abs(r) <= clip * sig
        if np.array_equal(new, keep):
            break
        keep = new
    return c, keep


def _matches(left_r: np.ndarray, right_r: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """:func:`stereo_matches` in full-image pixels; a pair wider than ``MAX_WIDTH_PX`` matched on k x k
    area-averaged copies (pixel centres: x = k x_k + (k - 1) / 2), which costs SIFT's 1/k^2 of the time."""
    k = -(-left_r.shape[1] // MAX_WIDTH_PX)
    if k <= 1:
        return stereo_matches(left_r, right_r)
    size = (left_r.shape[1] // k, left_r.shape[0] // k)
    small = [cv2.resize(im[: size[1] * k, : size[0] * k], size, interpolation=cv2.INTER_AREA) for im in (left_r, right_r)]
    pl, pr = stereo_matches(*small)
    return k * pl + 0.5 * (k - 1), k * pr + 0.5 * (k - 1)


def measure(left_r: np.ndarray, right_r: np.ndarray) -> tuple[EpipolarAlignment, np.ndarray, np.ndarray]:
    """The alignment of a rectified pair as it is (not corrected); also the matches (left, right pixels)."""
    pl, pr = _matches(left_r, right_r)
    if len(pl) < MIN_MATCHES:
        nan = float("nan")
        return EpipolarAlignment(len(pl), nan, nan, nan, (0.0, 0.0, 0.0), nan, False, nan, nan), pl, pr
    c, keep = fit_dy(pl, pr)
    dy = (pl[:, 1] - pr[:, 1])[keep]
    A = np.column_stack([np.ones(keep.sum()), pl[keep, 0], pl[keep, 1]])
    rms = float(np.sqrt(np.mean((A @ c) ** 2)))
    ady = np.abs(dy)
    return EpipolarAlignment(int(keep.sum()), float(np.median(dy)), float(np.median(ady)), float(np.percentile(ady, 90)),
                             tuple(float(v) for v in c), rms, False, float(np.median(ady)),
                             float(np.percentile(ady, 90))), pl[keep], pr[keep]


def align_pair(rect: Rectification, left_r: np.ndarray, right_r: np.ndarray, right_raw: np.ndarray | None,
               threshold_px: float = THRESHOLD_PX) -> tuple[np.ndarray, EpipolarAlignment]:
    """Measure a rectified pair's vertical disparity and, above ``threshold_px``, correct it: returns the right
    rectified image (the one given when not corrected) and the alignment (before and after)."""
    al, _, _ = measure(left_r, right_r)
    if not (al.n_matches >= MIN_MATCHES and al.model_rms_px > threshold_px and right_raw is not None):
        return right_r, al
    fixed = rectify_pair(rect, None, right_raw, right_row_model_px=al.model_px)[1]
    # after: measured again, on new matches of the corrected pair (all of them, unclipped)
    ql, qr = _matches(left_r, fixed)
    after = np.abs(ql[:, 1] - qr[:, 1]) if len(ql) else np.array([np.nan])
    return fixed, EpipolarAlignment(al.n_matches, al.median_dy_px, al.median_abs_dy_px, al.p90_abs_dy_px, al.model_px,
                                    al.model_rms_px, True, float(np.median(after)), float(np.percentile(after, 90)))
