"""A station's SIFT keypoints with their 3-D points: the per-station feature product (the day's ``features`` stage).

Computed once per station, from its left navcam images and its own stereo, and kept in its workspace
(``WS/stages/features/``): the displacement to the next station (and any registration between two
stations) reads both stations' products instead of extracting again.  Per navcam pair, every SIFT keypoint
of the pair's left image as the matchers see it -- not rectified, at the stereo stage's scale
(:func:`pipeline.stereo.rectify.matching_image`) -- with

- ``keypoints`` (N, 4): x, y (px, pixel-centre origin), scale (px), orientation (rad);
- ``descriptors`` (N, 128) uint8, COLMAP's SIFT as it stores them
  (:func:`pipeline.formats.features.unit_descriptors` gives the matchers' unit vectors);
- ``rect_uvd`` (N, 3): the keypoint in the rectified left image, u, v (px) and its disparity d (px, refined to
  sub-pixel by a patch matched in the rectified right image; NaN where the pair's disparity gives none);
- ``p_rover`` (N, 3) m: its 3-D point in the ``rover`` frame at the pair's recorded mast angles, ``sigma_m``
  (N,) the point's depth sigma and ``range_m`` (N,) its distance from the left camera; NaN where d is.

:func:`compute_pairs` runs the pairs on this process and one spawned worker when a second CPU is free
(SIFT holds the GIL: threads would not help); the worker's features are the same bytes.
"""

from __future__ import annotations

import multiprocessing
import sys
import types
from concurrent.futures import ProcessPoolExecutor
from concurrent.futures.process import BrokenProcessPool
from contextlib import contextmanager
from functools import cached_property
from pathlib import Path

import cv2
import numpy as np

from pipeline.files.hashing import file_sha256
from pipeline.formats.features import extract_u8, refine_shift
from pipeline.geometry.frames import transform_points
from pipeline.inputs.settings import DisplacementSettings
from pipeline.inputs.station import Station
from pipeline.products.keypoints import FeatureParams, PairKeypoints
from pipeline.rover.model import RoverModel
from pipeline.rover.parts import capture_part
from pipeline.run.memory import keep_freed_memory
from pipeline.run.runner import Digest
from pipeline.run.workspace import Workspace
from pipeline.stereo.points import T_base_rect, points_at_pixels, rect_points
from pipeline.stereo.rectify import matching_image, rectification, rectify_pair


def params_of(s: DisplacementSettings) -> FeatureParams:
    """The day's extraction parameters (``displacement:`` of the settings)."""
    return FeatureParams(s.max_features, s.feature_downscale, s.sigma_disp_px)


def product_inputs(station: Station, model: RoverModel) -> dict:
    """The features stage's inputs besides its upstream stereo stage (which holds the images): the navcam chain
    as the captures place it (a joint limit changes no point) and the pairs' recorded mast angles."""
    return {"rover:navcam_capture": capture_part(model, station.navcam.camera_left),
            "navcam.yaml": station.root / "navcam.yaml"}


def stored_product(ws: Workspace, station: Station, model: RoverModel, params: FeatureParams) -> dict[str, int]:
    """The pairs ({pair: keypoints}) of ``ws``'s committed feature product if it is what :class:`FeatureMaker`
    would compute now -- made with ``params``, from the committed stereo stage, this navcam chain and these mast
    angles (its manifest's inputs) -- else {} (a workspace without the product, or made for other inputs)."""
    from pipeline.products.artifacts import features_exist, load_features

    if not features_exist(ws):
        return {}
    desc = (ws.manifest("features") or {}).get("description") or {}
    want = {k: str(v) if isinstance(v, Digest) else file_sha256(v) if Path(v).is_file() else "missing"
            for k, v in product_inputs(station, model).items()}
    stereo_key = (ws.manifest("stereo") or {}).get("key")
    if desc.get("inputs") != want or (desc.get("upstream") or {}).get("stereo") != stereo_key or stereo_key is None:
        return {}
    idx = load_features(ws)
    return idx.keypoints if idx.params == params else {}

class FeatureMaker:
    """Computes the features of a station's pairs from its images and its committed stereo stage (``ws``)."""

    def __init__(self, station: Station, ws: Workspace, model: RoverModel, params: FeatureParams):
        from pipeline.products.artifacts import load_rectification

        self.station, self.ws, self.model, self.params = station, ws, model, params
        self.rect = load_rectification(ws)

    @cached_property
    def cam(self):
        return self.model.camera(self.station.navcam.camera_left).scaled(self.rect.scale)

    @cached_property
    def rectifier(self):
        """The stereo stage's rectification with its remap tables (rebuilt from the rover model)."""
        nav = self.station.navcam
        return rectification(self.model, nav.camera_left, nav.camera_right, self.rect.scale)

    def rectify(self, pair_id: str) -> tuple[np.ndarray, np.ndarray]:
        """A pair's rectified left and right images (uint8, at the stereo stage's scale), as the stereo saw them:
        with the right image's epipolar correction when the stereo stage applied one to the pair."""
        read = self.station.read_image
        return rectify_pair(self.rectifier, read(pair_id, "left", raw=True), read(pair_id, "right", raw=True),
                            right_row_model_px=self.right_row_model_px(pair_id))

    def right_row_model_px(self, pair_id: str):
        """The stereo stage's row correction of a pair's right image (a, b, c px) as its manifest records it, or
        None where it applied none."""
        figures = (self.ws.manifest("stereo") or {}).get("figures") or {}
        ids = [p.id for p in self.station.navcam.pairs]
        rec = (figures.get("epipolar_alignment") or [None] * len(ids))[ids.index(pair_id)]
        return tuple(rec["model_px"]) if rec and rec.get("corrected") else None

    def T_rover_rect(self, pair_id: str) -> np.ndarray:
        """A pair's rectified left camera in ``rover`` (p_left = R1^T p_rect + origin_left_m)."""
        p = self.station.pair(pair_id)
        return T_base_rect(self.model, self.rect, self.cam.frame, p.yaw_deg, p.pitch_deg)

    def refined_disparity(self, images: tuple[np.ndarray, np.ndarray], ru: np.ndarray, disp: np.ndarray) -> np.ndarray:
        """Disparities (N,) px at rectified left pixels ``ru`` (N, 2), refined to sub-pixel from ``disp`` (N,) by
        matching a 15 x 15 patch of the rectified left image in the right (SGBM leans toward whole pixels by up to
        0.2 px; Lucas-Kanade from SGBM's value is unbiased to a few hundredths); NaN where the patch does not
        correlate (NCC < min_ncc)."""
        left, right = images
        out = np.full(len(disp), np.nan)
        k = np.flatnonzero(np.isfinite(disp))
        if len(k) == 0:
            return out
        s, ncc = refine_shift(left, right, ru[k], np.column_stack([-disp[k], np.zeros(len(k))]), half=7)
        good = np.isfinite(s[:, 0]) & (ncc >= self.params.min_ncc) & (np.abs(s[:, 1]) < 1.0)
        out[k[good]] = -s[good, 0]
        return out

    def pair(self, pair_id: str, images: tuple[np.ndarray, np.ndarray] | None = None) -> PairKeypoints:
        """One pair's features; ``images``: its rectified pair when the caller has it already."""
        from pipeline.products.artifacts import load_disparity16

        r, prm = self.rect, self.params
        img = matching_image(r, self.station.read_image(pair_id, "left", raw=True))
        k = prm.downscale
        if k > 1:
            small = cv2.resize(img, (img.shape[1] // k, img.shape[0] // k), interpolation=cv2.INTER_AREA)
            kp, desc = extract_u8(small, max_features=prm.max_features)
            kp[:, :2] = (kp[:, :2] + 0.5) * k - 0.5  # pixel-centre convention
            kp[:, 2] *= k
        else:
            kp, desc = extract_u8(img, max_features=prm.max_features)
        _, uvd, _ = points_at_pixels(r, self.cam, load_disparity16(self.ws, pair_id), kp[:, :2])
        ru, disp = uvd[:, :2], uvd[:, 2]
        if prm.refine_disparity:
            disp = self.refined_disparity(images if images is not None else self.rectify(pair_id), ru, disp)
        keep = np.isfinite(disp) & (disp > 0) & np.all(np.isfinite(ru), axis=1)
        n = len(kp)
        ruk = ru[keep]
        p_rect = rect_points(r, ruk[:, 0], ruk[:, 1], disp[keep])
        Z = p_rect[:, 2]
        rect_uvd = np.column_stack([ru, np.where(keep, disp, np.nan)])
        p_rover, sig, rng = np.full((n, 3), np.nan), np.full(n, np.nan), np.full(n, np.nan)
        p_rover[keep] = transform_points(self.T_rover_rect(pair_id), p_rect)
        sig[keep] = Z * Z * prm.sigma_disp_px / (r.f_px * r.baseline_m)
        rng[keep] = np.linalg.norm(p_rect, axis=1)
        return PairKeypoints(pair_id, kp, desc, rect_uvd, p_rover, sig, rng)


# ------------------------------------------------------------------------------------- two processes
_IN_WORKER: dict = {}  # a worker process's FeatureMaker, per (station, workspace, model, params)


def _pair_in_worker(station_root: str, ws_root: str, model: tuple, params: FeatureParams, pair_id: str) -> PairKeypoints:
    key = (station_root, ws_root, model[2], params)
    if key not in _IN_WORKER:
        _IN_WORKER[key] = FeatureMaker(Station.open(Path(station_root)), Workspace(Path(ws_root)), RoverModel(*model),
                                       params)
    return _IN_WORKER[key].pair(pair_id)


@contextmanager
def main_hidden():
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


def compute_pairs(jobs: list[tuple[FeatureMaker, str]], workers: int, min_jobs: int = 2) -> tuple[dict, int]:
    """The features of (maker, pair id) ``jobs``: ({job: PairKeypoints}, the number the worker computed), on
    this process and, with ``workers`` >= 2 and at least ``min_jobs`` jobs, one spawned worker: the worker
    takes jobs from the end, this process from the front; a job the worker has not started is taken back.
    A worker that cannot start or dies (a daemonic caller, no processes left, a broken pool) leaves its jobs
    to this process."""
    todo = list(dict.fromkeys(jobs))
    done: dict = {}
    n_worker = 0
    if workers >= 2 and len(todo) >= min_jobs and not multiprocessing.current_process().daemon:
        try:
            with ProcessPoolExecutor(1, mp_context=multiprocessing.get_context("spawn"),
                                     initializer=keep_freed_memory) as ex:
                with main_hidden():  # the worker process starts at the first submit
                    futs = {job: ex.submit(_pair_in_worker, str(job[0].station.root), str(job[0].ws.root),
                                           (job[0].model.config, job[0].model.path, job[0].model.sha256),
                                           job[0].params, job[1])
                            for job in reversed(todo)}
                for job in todo:
                    f = futs[job]
                    if f.cancel():
                        done[job] = job[0].pair(job[1])
                        continue
                    try:
                        done[job] = f.result()
                        n_worker += 1
                    except BrokenProcessPool:  # the worker died: its jobs are done here
                        done[job] = job[0].pair(job[1])
        except (OSError, BrokenProcessPool):  # the pool could not start or shut down cleanly
            pass
    for job in todo:  # whatever the worker left undone
        if job not in done:
            done[job] = job[0].pair(job[1])
    return done, n_worker

