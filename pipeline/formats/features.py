"""SIFT features and matching: the one adapter module in front of pycolmap.

pycolmap's Python API changes between releases (4.x: ``FeatureExtractor.create``
returning ``FeatureKeypoints``/``FeatureDescriptors``; 0.x-3.x: ``pycolmap.Sift``
returning arrays).  Everything else in mastaim calls only :func:`extract` (or :func:`extract_u8`, the
descriptors as COLMAP stores them, and :func:`unit_descriptors`) and
:func:`match` (no window) and :func:`match_guided` (a window per
keypoint), which speak numpy: keypoints (N, 4) = x, y (px, pixel-centre
origin as in SPEC §2), scale (px), orientation (rad); descriptors (N, 128)
float32, L2-normalised RootSIFT.
"""

from __future__ import annotations

import os
import warnings
from dataclasses import dataclass

os.environ.setdefault("GLOG_minloglevel", "2")  # pycolmap's glog: warnings and errors only

import cv2  # noqa: E402
import numpy as np  # noqa: E402


@dataclass
class Features:
    keypoints: np.ndarray  # (N, 4): x_px, y_px, scale_px, orientation_rad
    descriptors: np.ndarray  # (N, 128) float32, unit L2

    @property
    def xy(self) -> np.ndarray:
        return self.keypoints[:, :2]

    def __len__(self) -> int:
        return self.keypoints.shape[0]


_EXTRACTORS: dict = {}
FLANN_SEED = 20261213  # OpenCV RNG seed for the FLANN kd-trees of ``match(approximate=True)``


def _options(max_features: int, first_octave: int, peak_threshold: float | None):
    import pycolmap  # here, not at import: the geometry helpers below serve stages that never extract

    opt = pycolmap.FeatureExtractionOptions()
    opt.sift.max_num_features = int(max_features)
    opt.sift.first_octave = int(first_octave)
    if peak_threshold is not None:
        opt.sift.peak_threshold = float(peak_threshold)
    opt.num_threads = -1
    if hasattr(opt, "use_gpu"):
        opt.use_gpu = False
    return opt


def _extractor(max_features: int, first_octave: int, peak_threshold: float | None):
    import pycolmap

    key = (max_features, first_octave, peak_threshold)
    if key not in _EXTRACTORS:
        opt = _options(max_features, first_octave, peak_threshold)
        if hasattr(pycolmap, "FeatureExtractor") and hasattr(pycolmap.FeatureExtractor, "create"):
            _EXTRACTORS[key] = ("v4", pycolmap.FeatureExtractor.create(opt, pycolmap.Device.cpu))
        else:  # pragma: no cover - older pycolmap
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                _EXTRACTORS[key] = ("sift", pycolmap.Sift(opt, pycolmap.Device.cpu))
    return _EXTRACTORS[key]


def extract_u8(image: np.ndarray, max_features: int = 8000, first_octave: int = 0,
               peak_threshold: float | None = None, mask: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """SIFT on a grey image (uint8, or float in [0, 1]): keypoints (N, 4) as :class:`Features` holds them and
    COLMAP's descriptors as it stores them, uint8 (N, 128) (:func:`unit_descriptors` gives the matchers' form);
    optional boolean mask of usable pixels."""
    img = image
    if img.dtype != np.uint8:
        img = np.clip(np.rint(np.asarray(img, np.float32) * 255.0), 0, 255).astype(np.uint8)
    img = np.ascontiguousarray(img)
    kind, ex = _extractor(max_features, first_octave, peak_threshold)
    if kind == "v4":
        kps, desc = ex.extract_from_uint8_array(img)
        kp = np.array([[k.x, k.y, k.compute_scale(), k.compute_orientation()] for k in kps], dtype=np.float64).reshape(-1, 4)
        d = np.asarray(desc.data)
    else:  # pragma: no cover
        kp, d = ex.extract(img)
        kp = np.asarray(kp, np.float64)
        d = np.asarray(d)
    if d.dtype != np.uint8:  # pragma: no cover - a pycolmap giving float descriptors (unit length): as COLMAP stores them
        d = np.clip(np.rint(np.asarray(d, np.float32) * 512.0), 0, 255)
    d = np.ascontiguousarray(d, np.uint8).reshape(-1, 128)
    # COLMAP keypoints use the pixel-corner origin (0.5, 0.5 = centre of the first pixel)
    kp[:, :2] -= 0.5
    if mask is not None and kp.shape[0]:
        ij = np.clip(np.rint(kp[:, :2]).astype(int), 0, [mask.shape[1] - 1, mask.shape[0] - 1])
        keep = mask[ij[:, 1], ij[:, 0]]
        kp, d = kp[keep], d[keep]
    return kp, d


def unit_descriptors(d_u8: np.ndarray) -> np.ndarray:
    """(N, 128) float32 unit-L2 descriptors (the matchers' form) of COLMAP's uint8 SIFT descriptors."""
    d = np.asarray(d_u8, dtype=np.float32)
    return d / np.maximum(np.linalg.norm(d, axis=1, keepdims=True), 1e-12)


def extract(image: np.ndarray, max_features: int = 8000, first_octave: int = 0,
            peak_threshold: float | None = None, mask: np.ndarray | None = None) -> Features:
    """SIFT on a grey image (uint8, or float in [0, 1]); optional boolean mask of usable pixels."""
    kp, d = extract_u8(image, max_features, first_octave, peak_threshold, mask)
    return Features(kp, unit_descriptors(d))


def match(f1: Features, f2: Features, ratio: float = 0.8, mutual: bool = True, approximate: bool = False,
          with_distance: bool = False):
    """Descriptor matches (M, 2) of indices into f1, f2 without any window: ratio test, optional mutual check.

    ``approximate`` uses FLANN kd-trees (about 5x faster on 8000 x 8000 keypoints, a few
    per cent of the true nearest neighbours missed); their random trees are drawn from this
    thread's OpenCV RNG, seeded here (``FLANN_SEED``) so that the same features give the same
    matches whatever ran before in the process; ``with_distance`` also returns the
    descriptor distance of each match.
    """
    empty = (np.zeros((0, 2), int), np.zeros(0)) if with_distance else np.zeros((0, 2), int)
    if len(f1) < 2 or len(f2) < 2:
        return empty
    if approximate:
        out, dist = _match_flann(f1, f2, ratio, mutual)
        return (out, dist) if with_distance else out
    m = cv2.BFMatcher(cv2.NORM_L2)
    knn = m.knnMatch(f1.descriptors, f2.descriptors, k=2)
    rows = [(a.queryIdx, a.trainIdx, a.distance) for a, *rest in (k for k in knn if len(k) == 2)
            if a.distance < ratio * rest[0].distance]
    out = np.array([r[:2] for r in rows], dtype=int).reshape(-1, 2)
    dist = np.array([r[2] for r in rows], dtype=float)
    if mutual and out.size:
        back = m.knnMatch(f2.descriptors, f1.descriptors, k=1)
        best_back = np.full(len(f2), -1)
        for b in back:
            if b:
                best_back[b[0].queryIdx] = b[0].trainIdx
        keep = best_back[out[:, 1]] == out[:, 0]
        out, dist = out[keep], dist[keep]
    return (out, dist) if with_distance else out


_FLANN_INDEX = {"algorithm": 1, "trees": 4}  # randomised kd-trees
_FLANN_SEARCH = {"checks": 64}


def _match_flann(f1: Features, f2: Features, ratio: float, mutual: bool) -> tuple[np.ndarray, np.ndarray]:
    """:func:`match` with FLANN kd-trees through ``cv2.flann_Index`` (arrays in and out, no DMatch objects): the
    matches of ``cv2.FlannBasedMatcher`` with the same index and search parameters, to the bit (the trees are
    built in the same order from the same seeded RNG; a distance is the square root of FLANN's squared L2 in
    float32, as the matcher's).  The mutual check searches back only from the f2 keypoints that matched (a
    kd-tree search is per query: the same answers as searching back from all of them)."""
    cv2.setRNGSeed(FLANN_SEED)  # the kd-trees' random splits: reproducible, not the process's history
    fwd = cv2.flann_Index(np.ascontiguousarray(f2.descriptors, np.float32), _FLANN_INDEX)
    nn, d2 = fwd.knnSearch(np.ascontiguousarray(f1.descriptors, np.float32), 2, params=_FLANN_SEARCH)
    dist = np.sqrt(d2.astype(np.float32)).astype(np.float64)
    ok = (nn[:, 0] >= 0) & (nn[:, 1] >= 0) & (dist[:, 0] < ratio * dist[:, 1])
    q = np.flatnonzero(ok)
    out, dist = np.column_stack([q, nn[q, 0]]).astype(int).reshape(-1, 2), dist[q, 0]
    if mutual and len(out):  # (nothing matched: no backward index, as before: the thread's RNG left as it was)
        back = cv2.flann_Index(np.ascontiguousarray(f1.descriptors, np.float32), _FLANN_INDEX)
        ub, inv = np.unique(out[:, 1], return_inverse=True)
        bn, _ = back.knnSearch(np.ascontiguousarray(f2.descriptors[ub], np.float32), 1, params=_FLANN_SEARCH)
        keep = bn[np.ravel(inv), 0] == out[:, 0]
        out, dist = out[keep], dist[keep]
    return out, dist


def match_guided(f1: Features, f2: Features, predicted_xy: np.ndarray, radius_px: np.ndarray, ratio: float = 0.9,
                 max_distance: float = 0.8, ratio_window: float = 1.0) -> tuple[np.ndarray, np.ndarray]:
    """Matches (M, 2) and descriptor distances (M,) where each f1 keypoint looks only inside a window of f2.

    ``predicted_xy`` (N1, 2) is where each f1 keypoint should appear in f2's image (NaN:
    nowhere), ``radius_px`` (N1,) the window radius.  Inside a window the nearest
    descriptor wins if it beats the second nearest by ``ratio`` (the second looked for within
    ``ratio_window`` x the radius: a keypoint alone in its window beside a look-alike just outside
    is ambiguous); each f2 keypoint keeps only its best f1 keypoint.
    """
    from scipy.spatial import cKDTree

    if len(f1) == 0 or len(f2) == 0:
        return np.zeros((0, 2), int), np.zeros(0)
    tree = cKDTree(f2.xy)
    ok = np.flatnonzero(np.all(np.isfinite(predicted_xy), axis=1))
    cand = tree.query_ball_point(predicted_xy[ok], ratio_window * radius_px[ok])
    best: dict[int, tuple[float, int]] = {}
    for ia, c in zip(ok, cand):
        if not c:
            continue
        d = np.linalg.norm(f2.descriptors[c] - f1.descriptors[ia], axis=1)
        o = np.argsort(d)
        if d[o[0]] > max_distance or (len(c) > 1 and d[o[0]] >= ratio * d[o[1]]):
            continue
        if np.linalg.norm(f2.xy[c[o[0]]] - predicted_xy[ia]) > radius_px[ia]:  # the best must be in the window
            continue
        ib = c[o[0]]
        if ib not in best or d[o[0]] < best[ib][0]:
            best[ib] = (float(d[o[0]]), int(ia))
    if not best:
        return np.zeros((0, 2), int), np.zeros(0)
    ib = np.fromiter(best.keys(), int)
    return np.column_stack([[best[b][1] for b in ib], ib]).astype(int), np.array([best[b][0] for b in ib])


def verify_fundamental(xy1: np.ndarray, xy2: np.ndarray, threshold_px: float = 1.5, confidence: float = 0.999):
    """RANSAC fundamental-matrix check of putative matches; returns (F or None, inlier mask)."""
    if xy1.shape[0] < 8:
        return None, np.zeros(xy1.shape[0], bool)
    F, mask = cv2.findFundamentalMat(xy1.astype(np.float64), xy2.astype(np.float64), cv2.USAC_MAGSAC, threshold_px,
                                     confidence, 10000)
    if F is None:
        return None, np.zeros(xy1.shape[0], bool)
    return F[:3], mask.ravel().astype(bool)


def refine_shift(ref: np.ndarray, img: np.ndarray, xy: np.ndarray, shift0: np.ndarray, half: int = 7, iters: int = 8,
                 max_step_px: float = 1.5, affine: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Sub-pixel shifts (N, 2) px: where each ``ref`` patch around ``xy`` (N, 2) sits in ``img``, and their NCC (N,).

    A (2 half + 1)^2 patch of ``ref`` is matched in ``img`` at ``xy + shift`` by Gauss-Newton on the
    zero-mean patch difference (Lucas-Kanade, translation only), from ``shift0`` (N, 2), bicubic
    interpolation (bilinear biases sub-pixel shifts by a few hundredths).  Used to refine stereo disparities (shift = (-disparity, vertical parallax)),
    which block matchers such as SGBM quantise towards whole pixels.

    ``affine`` (N, 2, 2), optional: maps an offset in ``img`` to the offset in ``ref`` that shows the same
    spot (a view change: the template is ``ref`` resampled through it, so that it looks as ``img`` sees it);
    the shift stays that of the patch centres, ``xy`` in ``ref`` and ``xy + shift`` in ``img``.
    """
    ref = np.asarray(ref, np.float32)
    img = np.asarray(img, np.float32)
    gy, gx = np.gradient(img)
    j, i = np.mgrid[-half:half + 1, -half:half + 1]
    di, dj = i.ravel().astype(np.float32), j.ravel().astype(np.float32)
    n = len(xy)
    x0 = (xy[:, 0:1] + di[None]).astype(np.float32)
    y0 = (xy[:, 1:2] + dj[None]).astype(np.float32)
    if affine is None:
        P = cv2.remap(ref, x0, y0, cv2.INTER_CUBIC)
    else:
        a = np.asarray(affine, np.float64)
        xr = xy[:, 0:1] + a[:, 0, 0:1] * di[None] + a[:, 0, 1:2] * dj[None]
        yr = xy[:, 1:2] + a[:, 1, 0:1] * di[None] + a[:, 1, 1:2] * dj[None]
        P = cv2.remap(ref, xr.astype(np.float32), yr.astype(np.float32), cv2.INTER_CUBIC)
    P = P - P.mean(axis=1, keepdims=True)
    s = np.array(shift0, np.float64).copy()
    start = s.copy()
    for _ in range(iters):
        xs, ys = (x0 + s[:, 0:1]).astype(np.float32), (y0 + s[:, 1:2]).astype(np.float32)
        Q = cv2.remap(img, xs, ys, cv2.INTER_CUBIC)
        Gx, Gy = cv2.remap(gx, xs, ys, cv2.INTER_CUBIC), cv2.remap(gy, xs, ys, cv2.INTER_CUBIC)
        Gx, Gy = Gx - Gx.mean(axis=1, keepdims=True), Gy - Gy.mean(axis=1, keepdims=True)
        e = (Q - Q.mean(axis=1, keepdims=True)) - P
        a, b, c = (Gx * Gx).sum(1), (Gx * Gy).sum(1), (Gy * Gy).sum(1)
        rx, ry = (Gx * e).sum(1), (Gy * e).sum(1)
        det = a * c - b * b
        ok = det > 1e-6 * (a + c) ** 2 + 1e-12
        step = np.zeros((n, 2))
        step[ok, 0] = -(c[ok] * rx[ok] - b[ok] * ry[ok]) / det[ok]
        step[ok, 1] = -(a[ok] * ry[ok] - b[ok] * rx[ok]) / det[ok]
        s += np.clip(step, -0.5, 0.5)
        if np.max(np.abs(step)) < 1e-3:
            break
    xs, ys = (x0 + s[:, 0:1]).astype(np.float32), (y0 + s[:, 1:2]).astype(np.float32)
    Q = cv2.remap(img, xs, ys, cv2.INTER_CUBIC)
    Q = Q - Q.mean(axis=1, keepdims=True)
    ncc = (P * Q).sum(1) / np.sqrt((P * P).sum(1) * (Q * Q).sum(1) + 1e-12)
    s[np.abs(s - start).max(axis=1) > max_step_px] = np.nan  # wandered off: no refinement
    return s, ncc
