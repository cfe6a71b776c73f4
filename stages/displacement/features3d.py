"""SIFT keypoints of a station's left navcam images with their 3-D points from its own stereo.

For every keypoint, the pair's disparity (stereo stage) gives the point in the
left optical frame (``pipeline.stereo.points.points_at_pixels``) and, through
the mast angles, in the ``rover`` frame; its disparity is refined to sub-pixel
by matching a patch of the rectified left image in the right one (SGBM leans
toward whole pixels); the rectified pixel and disparity are kept for the
bundle adjustment.  Frames: ``p_rect = R1 (p_left - origin_left_m)``.
"""

from __future__ import annotations

import multiprocessing
import sys
import types
from concurrent.futures import ProcessPoolExecutor
from concurrent.futures.process import BrokenProcessPool
from contextlib import contextmanager
from dataclasses import dataclass, field
from functools import cached_property
from pathlib import Path

import cv2
import numpy as np

from pipeline.formats.features import Features, extract, refine_shift
from pipeline.geometry.frames import transform_points
from pipeline.inputs.settings import DisplacementSettings
from pipeline.inputs.station import Station
from pipeline.products.artifacts import disparity_px, load_disparity16, load_rectification
from pipeline.products.terrain import TerrainProducts
from pipeline.rover.model import RoverModel
from pipeline.run.memory import keep_freed_memory
from pipeline.run.workspace import Workspace
from pipeline.stereo.points import T_base_rect, points_at_pixels, rect_points
from pipeline.stereo.rectify import matching_image, rectification, rectify_pair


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

    _covs: dict = field(default_factory=dict, repr=False, compare=False)

    def cov_rover(self, sigma_lateral_px: float, f_px: float) -> np.ndarray:
        """(N, 3, 3) stereo covariance of the points (rover frame): sigma_m along the ray, range sigma/f across;
        computed once per (sigma, f) and kept (the guided matching indexes it once per match)."""
        key = (float(sigma_lateral_px), float(f_px))
        if key not in self._covs:
            r = self.rays_rover
            lat = (self.range_m * sigma_lateral_px / f_px) ** 2
            self._covs[key] = lat[:, None, None] * np.eye(3) + (self.sigma_m**2 - lat)[:, None, None] * (
                r[:, :, None] * r[:, None, :])
        return self._covs[key]


class StationFeatures:
    def __init__(self, station: Station, ws: Workspace, model: RoverModel,
                 max_features: int = DisplacementSettings.model_fields["max_features"].default,
                 feature_downscale: int = 1, sigma_disp_px: float = 0.3, refine_disparity: bool = True,
                 min_ncc: float = 0.8):
        self.station, self.ws, self.model = station, ws, model
        self.rect = load_rectification(ws)
        self.max_features = max_features
        self.feature_downscale = feature_downscale  # SIFT on the image downsampled by this (faster; coarser keypoints)
        self.sigma_disp_px = sigma_disp_px  # disparity sigma of a keypoint's stereo point
        self.refine_disparity, self.min_ncc = refine_disparity, min_ncc
        self._cache: dict[str, PairFeatures] = {}
        self._rectified: dict[str, tuple[np.ndarray, np.ndarray]] = {}

    @property
    def options(self) -> tuple:
        """The constructor's options after the model: what a worker needs to compute the same features."""
        return (self.max_features, self.feature_downscale, self.sigma_disp_px, self.refine_disparity, self.min_ncc)

    @cached_property
    def cam(self):
        return self.model.camera(self.station.navcam.camera_left).scaled(self.rect.scale)

    def T_rover_cam(self, pair_id: str) -> np.ndarray:
        """Left optical frame of a pair in ``rover`` at its recorded mast angles."""
        p = self.station.pair(pair_id)
        return self.model.T_rover(self.cam.frame, p.yaw_deg, p.pitch_deg)

    def pair_points(self, pair_id: str, step: int = 12, max_range_m: float = 14.0) -> tuple[np.ndarray, np.ndarray]:
        """Stereo points of a pair on a ``step``-px lattice: (rover-frame points (N, 3) m, range from the camera (N,) m)."""
        r = self.rect
        d16 = load_disparity16(self.ws, pair_id)
        if d16 is None:
            return np.zeros((0, 3)), np.zeros(0)
        sub = d16[step // 2::step, step // 2::step]
        v, u = np.nonzero(sub > 0)
        d = disparity_px(sub[v, u]).astype(float)
        u, v = u * step + step // 2, v * step + step // 2
        p_rect = rect_points(r, u, v, np.maximum(d, 1e-6))
        rng = np.linalg.norm(p_rect, axis=1)
        keep = (d > 0) & (rng <= max_range_m)
        return transform_points(self.T_rover_rect(pair_id), p_rect[keep]), rng[keep]

    @cached_property
    def _rectifier(self):
        """The stereo stage's rectification with its remap tables (rebuilt from the rover model)."""
        nav = self.station.navcam
        return rectification(self.model, nav.camera_left, nav.camera_right, self.rect.scale)

    def rectified(self, pair_id: str) -> tuple[np.ndarray, np.ndarray]:
        """A pair's rectified left and right images (uint8, at the stereo stage's scale), as the stereo saw them;
        kept for the pairs the cross-station refinement asks again."""
        if pair_id not in self._rectified:
            self._rectified[pair_id] = self._rectify(pair_id)
        return self._rectified[pair_id]

    def _rectify(self, pair_id: str) -> tuple[np.ndarray, np.ndarray]:
        read = self.station.read_image
        return rectify_pair(self._rectifier, read(pair_id, "left", raw=True), read(pair_id, "right", raw=True))

    @cached_property
    def terrain(self) -> TerrainProducts:
        """The station's DEM products (site frame as this station's telemetry placed them)."""
        return TerrainProducts.load(self.ws.root)

    def T_rover_rect(self, pair_id: str) -> np.ndarray:
        """A pair's rectified left camera in ``rover`` (p_left = R1^T p_rect + origin_left_m)."""
        p = self.station.pair(pair_id)
        return T_base_rect(self.model, self.rect, self.cam.frame, p.yaw_deg, p.pitch_deg)

    def refined_disparity(self, pair_id: str, ru: np.ndarray, disp: np.ndarray) -> np.ndarray:
        """Disparities (N,) px at rectified left pixels ``ru`` (N, 2), refined to sub-pixel from ``disp`` (N,) by
        matching a patch of the rectified left image in the right.

        SGBM's sub-pixel disparities lean toward whole pixels (by up to 0.2 px); a
        Lucas-Kanade shift of a 15 x 15 patch from SGBM's value is unbiased to a few
        hundredths.  Keypoints whose patch does not correlate (NCC < min_ncc) are dropped.
        """
        left, right = self._rectify(pair_id) if pair_id not in self._rectified else self._rectified[pair_id]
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
        img = matching_image(r, self.station.read_image(pair_id, "left", raw=True))
        k = self.feature_downscale
        if k > 1:
            small = cv2.resize(img, (img.shape[1] // k, img.shape[0] // k), interpolation=cv2.INTER_AREA)
            f = extract(small, max_features=self.max_features)
            f.keypoints[:, :2] = (f.keypoints[:, :2] + 0.5) * k - 0.5  # pixel-centre convention
            f.keypoints[:, 2] *= k
        else:
            f = extract(img, max_features=self.max_features)
        _, uvd, _ = points_at_pixels(r, self.cam, load_disparity16(self.ws, pair_id), f.xy)
        ru, disp = uvd[:, :2], uvd[:, 2]
        if self.refine_disparity:
            disp = self.refined_disparity(pair_id, ru, disp)
        keep = np.isfinite(disp) & (disp > 0) & np.all(np.isfinite(ru), axis=1)
        ruk = ru[keep]
        p_rect = rect_points(r, ruk[:, 0], ruk[:, 1], disp[keep])
        Z = p_rect[:, 2]
        T = self.T_rover_cam(pair_id)
        p_rover = transform_points(self.T_rover_rect(pair_id), p_rect)
        sig = Z * Z * self.sigma_disp_px / (r.f_px * r.baseline_m)
        pf = PairFeatures(pair_id, Features(f.keypoints[keep], f.descriptors[keep]), p_rover,
                          np.column_stack([ruk, disp[keep]]), sig, np.linalg.norm(p_rect, axis=1), T, r.R1)
        self._cache[pair_id] = pf
        return pf


_IN_WORKER: dict = {}  # a worker process's StationFeatures, per (station, workspace, model, options)


def _pair_in_worker(station_root: str, ws_root: str, model: tuple, options: tuple, pair_id: str) -> PairFeatures:
    key = (station_root, ws_root, model[2], options)
    if key not in _IN_WORKER:
        _IN_WORKER[key] = StationFeatures(Station.open(Path(station_root)), Workspace(Path(ws_root)), RoverModel(*model),
                                          *options)
    return _IN_WORKER[key].pair(pair_id)


@contextmanager
def _main_hidden():
    """While a spawned worker starts, ``__main__`` is an empty module: the worker then imports only what its
    jobs name, never the caller's script again (a script without a main guard would run its whole body in
    the worker: a second day in the same workspace)."""
    main = sys.modules.get("__main__")
    sys.modules["__main__"] = types.ModuleType("__main__")
    try:
        yield
    finally:
        if main is not None:
            sys.modules["__main__"] = main


def warm(jobs: list[tuple[StationFeatures, str]], workers: int) -> int:
    """Compute the features of (station, pair id) ``jobs`` not cached yet on this process and one spawned
    worker (``workers`` >= 2; SIFT holds the GIL: threads would not help); the same features as computed
    in place.  The worker takes jobs from the end, this process from the front; a job the worker has not
    started is taken back.  A worker that cannot start or dies (a daemonic caller, no processes left, a
    broken pool) leaves its jobs to this process.  Returns the jobs the worker computed (0: none)."""
    todo = list(dict.fromkeys((sf, p) for sf, p in jobs if p not in sf._cache))
    if workers < 2 or len(todo) < 3 or multiprocessing.current_process().daemon:
        return 0
    done = 0
    try:
        with ProcessPoolExecutor(1, mp_context=multiprocessing.get_context("spawn"),
                                 initializer=keep_freed_memory) as ex:
            with _main_hidden():  # the worker process starts at the first submit
                futs = {job: ex.submit(_pair_in_worker, str(job[0].station.root), str(job[0].ws.root),
                                       (job[0].model.config, job[0].model.path, job[0].model.sha256),
                                       job[0].options, job[1])
                        for job in reversed(todo)}
            for sf, p in todo:
                f = futs[(sf, p)]
                if f.cancel():
                    sf.pair(p)
                    continue
                try:
                    sf._cache[p] = f.result()
                    done += 1
                except BrokenProcessPool:  # the worker died: its jobs are done here
                    sf.pair(p)
    except (OSError, BrokenProcessPool):  # the pool could not start or shut down cleanly
        pass
    for sf, p in todo:  # whatever the worker left undone (each a cache hit when done)
        sf.pair(p)
    return done
