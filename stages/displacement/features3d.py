"""SIFT keypoints of a station's left navcam images with their 3-D points from its own stereo.

For every keypoint, the pair's disparity (stereo stage) gives the point in the
left optical frame (``pipeline.stereo.points.points_at_pixels``) and, through
the mast angles, in the ``rover`` frame; its disparity is refined to sub-pixel
by matching a patch of the rectified left image in the right one (SGBM leans
toward whole pixels); the rectified pixel and disparity are kept for the
bundle adjustment.  Frames: ``p_rect = R1 (p_left - origin_left_m)``.

They are the station's feature product (``pipeline.products.features``, the
day's ``features`` stage), read from its workspace where it holds one made
with the same extraction parameters, else computed here as that stage does.
"""

from __future__ import annotations

import copy
from dataclasses import dataclass, field
from functools import cached_property

import numpy as np

from pipeline.formats.features import Features, unit_descriptors
from pipeline.geometry.frames import transform_points
from pipeline.inputs.settings import DisplacementSettings
from pipeline.inputs.station import Station
from pipeline.products.artifacts import load_disparity16, load_pair_features
from pipeline.products.features import FeatureMaker, compute_pairs, stored_product
from pipeline.products.keypoints import FeatureParams, PairKeypoints
from pipeline.products.terrain import TerrainProducts
from pipeline.rover.model import RoverModel
from pipeline.run.workspace import Workspace
from pipeline.stereo.points import disparity_px, rect_points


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
    """A station's features for the displacement: from its stored product (``stored``, when it was made with
    these parameters) or computed (``FeatureMaker``); ``loaded`` / ``extracted`` name the pairs each way."""

    def __init__(self, station: Station, ws: Workspace, model: RoverModel,
                 max_features: int = DisplacementSettings.model_fields["max_features"].default,
                 feature_downscale: int = 1, sigma_disp_px: float = 0.3, refine_disparity: bool = True,
                 min_ncc: float = 0.8, use_stored: bool = True, dem_pose: np.ndarray | None = None):
        self.station, self.ws, self.model = station, ws, model
        # the pose the workspace's DEM was built with (its telemetry's); ``station`` may be posed elsewhere (a
        # corrected pose: a traverse's graph, the previous day's displacement)
        self.T_site_rover_dem = station.T_site_rover() if dem_pose is None else np.asarray(dem_pose, float)
        self.params = FeatureParams(int(max_features), int(feature_downscale), float(sigma_disp_px),
                                    bool(refine_disparity), float(min_ncc))
        self.maker = FeatureMaker(station, ws, model, self.params)
        self.rect = self.maker.rect
        self.max_features, self.feature_downscale = max_features, feature_downscale
        self.sigma_disp_px = sigma_disp_px  # disparity sigma of a keypoint's stereo point
        self.refine_disparity, self.min_ncc = refine_disparity, min_ncc
        self.use_stored = use_stored
        self._cache: dict[str, PairFeatures] = {}
        self._shared: dict[str, object] = {}  # the stored product's pairs, the DEM (shared with :meth:`at`'s views)
        self._rectified: dict[str, tuple[np.ndarray, np.ndarray]] = {}
        self.loaded: list[str] = []  # pairs read from the stored product
        self.extracted: list[str] = []  # pairs computed here

    @property
    def options(self) -> FeatureParams:
        """The extraction parameters: what a worker needs to compute the same features."""
        return self.params

    def at(self, station: Station) -> StationFeatures:
        """These features with the station posed elsewhere (``station``: the same archive at another pose, e.g. a
        traverse graph's): the features, rectified images and DEM loaded so far, and from now on, are shared (a
        traverse registers one station against several)."""
        other = copy.copy(self)
        other.station = station
        return other

    @property
    def stored(self) -> dict[str, int]:
        """The pairs of the workspace's feature product ({pair: keypoints}) if it is what would be computed here
        (these parameters, this stereo, navcam chain and mast angles: ``stored_product``), else {}."""
        if not self.use_stored:
            return {}
        if "stored" not in self._shared:
            self._shared["stored"] = stored_product(self.ws, self.station, self.model, self.params)
        return self._shared["stored"]

    @property
    def source(self) -> str:
        """How this station's features were had: "product", "extracted", "product+extracted" or "none"."""
        return "+".join(n for n, v in (("product", self.loaded), ("extracted", self.extracted)) if v) or "none"

    @cached_property
    def cam(self):
        return self.maker.cam

    def T_rover_cam(self, pair_id: str) -> np.ndarray:
        """Left optical frame of a pair in ``rover`` at its recorded mast angles."""
        p = self.station.pair(pair_id)
        return self.model.T_rover(self.cam.frame, p.yaw_deg, p.pitch_deg)

    def pair_points(self, pair_id: str, step: int = 12, max_range_m: float = 14.0) -> tuple[np.ndarray, np.ndarray]:
        """Stereo points of a pair on a ``step``-px lattice: (rover-frame points (N, 3) m, range from the camera (N,) m)."""
        key = ("pair_points", pair_id, int(step), float(max_range_m))
        if key not in self._shared:  # kept: a traverse asks again for every station it compares with
            self._shared[key] = self._pair_points(pair_id, step, max_range_m)
        return self._shared[key]

    def _pair_points(self, pair_id: str, step: int, max_range_m: float) -> tuple[np.ndarray, np.ndarray]:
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

    def rectified(self, pair_id: str) -> tuple[np.ndarray, np.ndarray]:
        """A pair's rectified left and right images (uint8, at the stereo stage's scale), as the stereo saw them;
        kept for the pairs the cross-station refinement asks again."""
        if pair_id not in self._rectified:
            self._rectified[pair_id] = self.maker.rectify(pair_id)
        return self._rectified[pair_id]

    @property
    def terrain(self) -> TerrainProducts:
        """The station's DEM products (site frame as this station's telemetry placed them: ``T_site_rover_dem``)."""
        if "terrain" not in self._shared:
            self._shared["terrain"] = TerrainProducts.load(self.ws.root)
        return self._shared["terrain"]

    def T_rover_rect(self, pair_id: str) -> np.ndarray:
        """A pair's rectified left camera in ``rover`` (p_left = R1^T p_rect + origin_left_m)."""
        return self.maker.T_rover_rect(pair_id)

    def refined_disparity(self, pair_id: str, ru: np.ndarray, disp: np.ndarray) -> np.ndarray:
        """Disparities (N,) px at rectified left pixels ``ru`` (N, 2), refined to sub-pixel from ``disp`` (N,)
        (``FeatureMaker.refined_disparity``); NaN where the patch does not correlate."""
        images = self._rectified[pair_id] if pair_id in self._rectified else self.maker.rectify(pair_id)
        return self.maker.refined_disparity(images, ru, disp)

    def of_product(self, pk: PairKeypoints) -> PairFeatures:
        """The displacement's view of a pair's features: its keypoints with a 3-D point, unit descriptors."""
        keep = pk.valid
        return PairFeatures(pk.pair, Features(pk.keypoints[keep], unit_descriptors(pk.descriptors[keep])),
                            pk.p_rover[keep], pk.rect_uvd[keep], pk.sigma_m[keep], pk.range_m[keep],
                            self.T_rover_cam(pk.pair), self.rect.R1)

    def pair(self, pair_id: str) -> PairFeatures:
        if pair_id in self._cache:
            return self._cache[pair_id]
        if pair_id in self.stored:
            pk = load_pair_features(self.ws, pair_id)
            self.loaded.append(pair_id)
        else:
            pk = self.maker.pair(pair_id, self._rectified.get(pair_id))
            self.extracted.append(pair_id)
        pf = self._cache[pair_id] = self.of_product(pk)
        return pf


def warm(jobs: list[tuple[StationFeatures, str]], workers: int) -> int:
    """Compute the features of (station, pair id) ``jobs`` neither cached nor stored yet on this process and one
    spawned worker (``workers`` >= 2, at least 3 such jobs; ``pipeline.products.features.compute_pairs``): the
    same features as computed in place.  Returns the jobs the worker computed (0: none)."""
    todo = list(dict.fromkeys((sf, p) for sf, p in jobs if p not in sf._cache and p not in sf.stored))
    if workers < 2 or len(todo) < 3:
        return 0
    done, on_worker = compute_pairs([(sf.maker, p) for sf, p in todo], workers, min_jobs=3)
    for sf, p in todo:
        sf._cache[p] = sf.of_product(done[(sf.maker, p)])
        sf.extracted.append(p)
    return on_worker
