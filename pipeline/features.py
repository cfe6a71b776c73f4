"""SIFT features and matching: the one adapter module in front of pycolmap.

pycolmap's Python API changes between releases (4.x: ``FeatureExtractor.create``
returning ``FeatureKeypoints``/``FeatureDescriptors``; 0.x-3.x: ``pycolmap.Sift``
returning arrays).  Everything else in mastaim calls only :func:`extract` and
:func:`match`, which speak numpy: keypoints (N, 4) = x, y (px, pixel-centre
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
import pycolmap  # noqa: E402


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


def _options(max_features: int, first_octave: int, peak_threshold: float | None):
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


def extract(image: np.ndarray, max_features: int = 8000, first_octave: int = 0,
            peak_threshold: float | None = None, mask: np.ndarray | None = None) -> Features:
    """SIFT on a grey image (uint8, or float in [0, 1]); optional boolean mask of usable pixels."""
    img = image
    if img.dtype != np.uint8:
        img = np.clip(np.rint(np.asarray(img, np.float32) * 255.0), 0, 255).astype(np.uint8)
    img = np.ascontiguousarray(img)
    kind, ex = _extractor(max_features, first_octave, peak_threshold)
    if kind == "v4":
        kps, desc = ex.extract_from_uint8_array(img)
        kp = np.array([[k.x, k.y, k.compute_scale(), k.compute_orientation()] for k in kps], dtype=np.float64).reshape(-1, 4)
        d = np.asarray(desc.data, dtype=np.float32)
    else:  # pragma: no cover
        kp, d = ex.extract(img)
        kp = np.asarray(kp, np.float64)
        d = np.asarray(d, np.float32)
    # COLMAP keypoints use the pixel-corner origin (0.5, 0.5 = centre of the first pixel)
    kp[:, :2] -= 0.5
    d = d / np.maximum(np.linalg.norm(d, axis=1, keepdims=True), 1e-12)
    if mask is not None and kp.shape[0]:
        ij = np.clip(np.rint(kp[:, :2]).astype(int), 0, [mask.shape[1] - 1, mask.shape[0] - 1])
        keep = mask[ij[:, 1], ij[:, 0]]
        kp, d = kp[keep], d[keep]
    return Features(kp, d)


def match(f1: Features, f2: Features, ratio: float = 0.8, mutual: bool = True) -> np.ndarray:
    """Descriptor matches (M, 2) of indices into f1, f2: ratio test, optional mutual check.

    (Matching restricted by a pose prior lives with the displacement: it needs 3-D points.)
    """
    if len(f1) < 2 or len(f2) < 2:
        return np.zeros((0, 2), int)
    bf = cv2.BFMatcher(cv2.NORM_L2)
    knn = bf.knnMatch(f1.descriptors, f2.descriptors, k=2)
    pairs = [(m[0].queryIdx, m[0].trainIdx) for m in knn if len(m) == 2 and m[0].distance < ratio * m[1].distance]
    out = np.array(pairs, dtype=int).reshape(-1, 2)
    if mutual and out.size:
        back = bf.match(f2.descriptors, f1.descriptors)
        best_back = np.full(len(f2), -1)
        for m in back:
            best_back[m.queryIdx] = m.trainIdx
        out = out[best_back[out[:, 1]] == out[:, 0]]
    return out


def verify_fundamental(xy1: np.ndarray, xy2: np.ndarray, threshold_px: float = 1.5, confidence: float = 0.999):
    """RANSAC fundamental-matrix check of putative matches; returns (F or None, inlier mask)."""
    if xy1.shape[0] < 8:
        return None, np.zeros(xy1.shape[0], bool)
    F, mask = cv2.findFundamentalMat(xy1.astype(np.float64), xy2.astype(np.float64), cv2.USAC_MAGSAC, threshold_px,
                                     confidence, 10000)
    if F is None:
        return None, np.zeros(xy1.shape[0], bool)
    return F[:3], mask.ravel().astype(bool)
