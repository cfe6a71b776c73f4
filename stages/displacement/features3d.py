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

from pipeline.features import Features, extract
from pipeline.products import load_disparity16, load_rectification
from pipeline.rover_model import RoverModel
from pipeline.station import Station
from pipeline.stereo_geometry import points_at_pixels
from pipeline.workspace import Workspace


@dataclass
class PairFeatures:
    pair: str
    feats: Features  # only keypoints that have a valid disparity
    p_rover: np.ndarray  # (N, 3) m
    rect_uvd: np.ndarray  # (N, 3): rectified u, v (px) and disparity (px)
    sigma_m: np.ndarray  # (N,) depth sigma
    T_rover_cam: np.ndarray  # left optical frame at the pair's mast angles
    R1: np.ndarray


class StationFeatures:
    def __init__(self, station: Station, ws: Workspace, model: RoverModel, max_features: int = 8000):
        self.station, self.ws, self.model = station, ws, model
        self.rect = load_rectification(ws)
        self.max_features = max_features
        self._cache: dict[str, PairFeatures] = {}

    @cached_property
    def cam(self):
        return self.model.camera(self.station.navcam.camera_left).scaled(self.rect.scale)

    def pair(self, pair_id: str) -> PairFeatures:
        if pair_id in self._cache:
            return self._cache[pair_id]
        r = self.rect
        img = self.station.read_image(pair_id, "left", raw=True)
        if img.dtype != np.uint8:
            img = (img >> 8).astype(np.uint8)
        if r.scale > 1:
            img = cv2.resize(img, r.size, interpolation=cv2.INTER_AREA)
        f = extract(img, max_features=self.max_features)
        p_left, uvd, sig = points_at_pixels(r, self.cam, load_disparity16(self.ws, pair_id), f.xy)
        keep = np.all(np.isfinite(p_left), axis=1)
        p = self.station.pair(pair_id)
        T = self.model.T_rover(self.cam.frame, p.yaw_deg, p.pitch_deg)
        p_rover = p_left[keep] @ T[:3, :3].T + T[:3, 3]
        pf = PairFeatures(pair_id, Features(f.keypoints[keep], f.descriptors[keep]), p_rover, uvd[keep], sig[keep], T, r.R1)
        self._cache[pair_id] = pf
        return pf
