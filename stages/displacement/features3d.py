"""SIFT keypoints of a station's left navcam images with their 3-D points from its own stereo.

For every keypoint, the pair's disparity (stereo stage) gives the point in the
left optical frame and, through the mast angles, in the ``rover`` frame; the
rectified pixel and disparity are kept for the bundle adjustment.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import cv2
import numpy as np

from pipeline.features import Features, extract, refine_shift
from pipeline.rover_model import RoverModel
from pipeline.station import Station
from pipeline.workspace import Workspace
from stages.terrain.stereo import load_disparity16


@dataclass
class PairFeatures:
    pair: str
    feats: Features  # only keypoints that have a valid disparity
    p_rover: np.ndarray  # (N, 3) m
    rect_uvd: np.ndarray  # (N, 3): rectified u, v (px) and disparity (px)
    sigma_m: np.ndarray  # (N,) depth sigma
    range_m: np.ndarray  # (N,) distance from the left camera
    T_rover_cam: np.ndarray  # left optical frame at the pair's mast angles
    R1: np.ndarray

    @property
    def rays_rover(self) -> np.ndarray:
        """(N, 3) unit directions from the left camera to the points, rover frame."""
        d = self.p_rover - self.T_rover_cam[:3, 3]
        return d / np.linalg.norm(d, axis=1, keepdims=True)

    def cov_rover(self, sigma_lateral_px: float, f_px: float) -> np.ndarray:
        """(N, 3, 3) stereo covariance of the points (rover frame): sigma_m along the ray, range sigma/f across."""
        r = self.rays_rover
        lat = (self.range_m * sigma_lateral_px / f_px) ** 2
        return lat[:, None, None] * np.eye(3) + (self.sigma_m**2 - lat)[:, None, None] * (r[:, :, None] * r[:, None, :])


class StationFeatures:
    def __init__(self, station: Station, ws: Workspace, model: RoverModel, max_features: int = 8000,
                 feature_downscale: int = 1, sigma_disp_px: float = 0.3, refine_disparity: bool = True,
                 min_ncc: float = 0.8):
        from stages.terrain.stages import _load_rect

        self.station, self.ws, self.model = station, ws, model
        self.rect = _load_rect(ws.stage_dir("stereo"))
        self.max_features = max_features
        self.feature_downscale = feature_downscale  # SIFT on the image downsampled by this (faster; coarser keypoints)
        self.sigma_disp_px = sigma_disp_px  # disparity sigma of a keypoint's stereo point
        self.refine_disparity, self.min_ncc = refine_disparity, min_ncc
        self._cache: dict[str, PairFeatures] = {}

    @cached_property
    def cam(self):
        from stages.terrain.stereo import scaled

        return scaled(self.model.camera(self.station.navcam.camera_left), self.rect.scale)

    def T_rover_cam(self, pair_id: str) -> np.ndarray:
        """Left optical frame of a pair in ``rover`` at its recorded mast angles."""
        p = self.station.pair(pair_id)
        return self.model.T_rover(self.cam.frame, p.yaw_deg, p.pitch_deg)

    def pair_points(self, pair_id: str, step: int = 12, max_range_m: float = 14.0) -> tuple[np.ndarray, np.ndarray]:
        """Stereo points of a pair on a ``step``-px lattice: (rover-frame points (N, 3) m, range from the camera (N,) m)."""
        r = self.rect
        d16 = load_disparity16(self.ws.stage_dir("stereo"), pair_id)
        if d16 is None:
            return np.zeros((0, 3)), np.zeros(0)
        sub = d16[step // 2::step, step // 2::step]
        v, u = np.nonzero(sub > 0)
        d = (sub[v, u].astype(float) - 1) / 16.0
        u, v = u * step + step // 2, v * step + step // 2
        Z = r.f_px * r.baseline_m / np.maximum(d, 1e-6)
        p_rect = np.column_stack([(u - r.cx_px) / r.f_px * Z, (v - r.cy_px) / r.f_px * Z, Z])
        rng = np.linalg.norm(p_rect, axis=1)
        keep = (d > 0) & (rng <= max_range_m)
        p_left = p_rect[keep] @ r.R1
        T = self.T_rover_cam(pair_id)
        return p_left @ T[:3, :3].T + T[:3, 3], rng[keep]

    @cached_property
    def _rectifier(self):
        from stages.terrain.stereo import rectification

        nav = self.station.navcam
        return rectification(self.model, nav.camera_left, nav.camera_right, self.rect.scale)

    def _refined(self, pair_id: str, ru: np.ndarray, disp: np.ndarray) -> np.ndarray:
        """Keypoint disparities refined to sub-pixel by matching a patch of the rectified left image in the right.

        SGBM's sub-pixel disparities lean toward whole pixels (by up to 0.2 px); a
        Lucas-Kanade shift of a 15 x 15 patch from SGBM's value is unbiased to a few
        hundredths.  Keypoints whose patch does not correlate (NCC < min_ncc) are dropped.
        """
        from stages.terrain.stereo import rectify_pair

        left, right = rectify_pair(self._rectifier, self.station.read_image(pair_id, "left", raw=True),
                                   self.station.read_image(pair_id, "right", raw=True))
        out = np.full(len(disp), np.nan)
        k = np.flatnonzero(np.isfinite(disp))
        if len(k) == 0:
            return out
        s, ncc = refine_shift(left, right, ru[k], np.column_stack([-disp[k], np.zeros(len(k))]), half=7)
        good = np.isfinite(s[:, 0]) & (ncc >= self.min_ncc) & (np.abs(s[:, 1]) < 1.0)
        out[k[good]] = -s[good, 0]
        return out

    def pair(self, pair_id: str) -> PairFeatures:
        if pair_id in self._cache:
            return self._cache[pair_id]
        r = self.rect
        img = self.station.read_image(pair_id, "left", raw=True)
        if img.dtype != np.uint8:
            img = (img >> 8).astype(np.uint8)
        if r.scale > 1:
            img = cv2.resize(img, r.size, interpolation=cv2.INTER_AREA)
        k = self.feature_downscale
        if k > 1:
            small = cv2.resize(img, (img.shape[1] // k, img.shape[0] // k), interpolation=cv2.INTER_AREA)
            f = extract(small, max_features=self.max_features)
            f.keypoints[:, :2] = (f.keypoints[:, :2] + 0.5) * k - 0.5  # pixel-centre convention
            f.keypoints[:, 2] *= k
        else:
            f = extract(img, max_features=self.max_features)
        d16 = load_disparity16(self.ws.stage_dir("stereo"), pair_id)
        P1 = np.array([[r.f_px, 0, r.cx_px], [0, r.f_px, r.cy_px], [0, 0, 1.0]])
        crit = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 40, 1e-12)
        ru = cv2.undistortPoints(f.xy.reshape(-1, 1, 2).astype(np.float64), self.cam.K, self.cam.dist, R=r.R1, P=P1,
                                 criteria=crit).reshape(-1, 2)
        iu, iv = np.rint(ru[:, 0]).astype(int), np.rint(ru[:, 1]).astype(int)
        inside = (iu >= 1) & (iv >= 1) & (iu < r.size[0] - 1) & (iv < r.size[1] - 1)
        disp = np.full(len(f), np.nan)
        idx = np.flatnonzero(inside)
        # median of the valid disparities in the 3x3 around the keypoint, if they agree
        win = np.stack([d16[iv[idx] + dy, iu[idx] + dx] for dy in (-1, 0, 1) for dx in (-1, 0, 1)], axis=1).astype(float)
        win = np.where(win > 0, (win - 1) / 16.0, np.nan)
        enough = np.isfinite(win).sum(1) >= 5
        win[~enough] = 0.0  # decided below by ``enough``; keeps nan-reductions quiet
        med = np.where(enough, np.nanmedian(win, axis=1), np.nan)
        spread = np.where(enough, np.nanmax(win, axis=1) - np.nanmin(win, axis=1), np.inf)
        ok = np.isfinite(med) & (spread < 1.0)
        disp[idx[ok]] = med[ok]
        if self.refine_disparity:
            disp = self._refined(pair_id, ru, disp)
        keep = np.isfinite(disp) & (disp > 0)
        Z = r.f_px * r.baseline_m / disp[keep]
        ruk = ru[keep]
        p_rect = np.column_stack([(ruk[:, 0] - r.cx_px) / r.f_px * Z, (ruk[:, 1] - r.cy_px) / r.f_px * Z, Z])
        p_left = p_rect @ r.R1
        p = self.station.pair(pair_id)
        T = self.model.T_rover(self.cam.frame, p.yaw_deg, p.pitch_deg)
        p_rover = p_left @ T[:3, :3].T + T[:3, 3]
        sig = Z * Z * self.sigma_disp_px / (r.f_px * r.baseline_m)
        pf = PairFeatures(pair_id, Features(f.keypoints[keep], f.descriptors[keep]), p_rover,
                          np.column_stack([ruk, disp[keep]]), sig, np.linalg.norm(p_left, axis=1), T, r.R1)
        self._cache[pair_id] = pf
        return pf
