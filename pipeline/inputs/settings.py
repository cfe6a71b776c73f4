"""Typed defaults for every tunable of the pipeline, in one place.

Override per run from the CLI or a YAML file (``Settings.load``); the effective
values are hashed into every command sheet.
"""

from __future__ import annotations

import hashlib
import json
from pathlib import Path

from pydantic import BaseModel, ConfigDict, Field, field_validator

from pipeline.files.strict_io import load_model
from pipeline.inputs.physical import Iterations, JointSigmaDeg, SigmaM, SolverTolPx, bounds_of


class _S(BaseModel):
    model_config = ConfigDict(extra="forbid")


class SolverSettings(_S):
    """Mast solver tolerances (pixels on the MSCam image)."""

    tol_px: SolverTolPx = 1e-3  # a command's residual is at most this (and a sheet holds at most 1 px)
    max_iter: Iterations = 20
    max_step_deg: float = Field(20.0, gt=0)
    paper_eps_px: float = Field(1e-2, gt=0)
    paper_max_iter: Iterations = 200


class ErrorModel(_S):
    """1-sigma inputs of the per-command aiming-error prediction (SPEC §5, §13).

    An uncalibrated rover config gets the paper's flat ``joint_sigma_deg`` per mast axis (it stands for
    everything the survey and the mast control leave).  A config written by ``mastaim calibrate``
    carries the covariance of its fitted survey parameters; its commands get that covariance
    propagated to the pixel, plus ``control_sigma_deg`` per axis (the config's own value, if it
    states one), plus the target's location sigma.
    """

    #: 1-sigma error of each mast axis (the paper's 0.2 deg), for an uncalibrated config
    joint_sigma_deg: JointSigmaDeg = 0.2
    #: 1-sigma mast control error per axis with a calibrated config: what is left of the commanded angle
    #: once the fitted zero offsets absorb the systematic part; Curiosity's mast measures 0.022-0.043 deg
    #: (random part of measured - requested, configs/mast_control/msl-rsm-navcam.yaml)
    control_sigma_deg: JointSigmaDeg = 0.03
    #: 1-sigma location error per axis of a target that carries no sigma_m of its own;
    #: 2 cm is the navcam stereo error at about 7 m (z^2 sd / (f B), sd = 0.25 px).
    #: The paper's error analysis uses 0.1 m (``mastaim error-map`` default).
    target_sigma_m: SigmaM = 0.02


class ErrorMapSettings(_S):
    """Monte Carlo grid of ``mastaim error-map``: plane X = plane_x_m of the rover frame."""

    plane_x_m: float = -0.3
    forward_m: tuple[float, float] = (1.5, 7.5)
    lateral_m: tuple[float, float] = (-2.0, 2.0)
    step_m: float = Field(0.25, gt=0)
    samples: int = Field(1024, ge=16)
    seed: int = 0


class StereoSettings(_S):
    """Rectification and OpenCV SGBM (disparities in px of the matched images)."""

    downscale: int = Field(1, ge=1, le=4)  # match at full resolution / 2 / 4
    min_disparity_px: int = 0  # 0: the far field to the horizon is matched (at small disparities), then cut by range
    num_disparities_px: int = Field(320, ge=16, multiple_of=16)  # up to ~2 m at full resolution
    block_size_px: int = Field(5, ge=1)
    p1_per_px2: int = 8  # P1 = p1 * block^2
    p2_per_px2: int = 48  # P2 = p2 * block^2
    uniqueness_ratio: int = 8
    speckle_window_px: int = 120
    speckle_range_px: int = 2
    lr_max_diff_px: int = 1  # left-right consistency: |d_LR - d_RL| <= this, else invalid
    mode: str = Field("3way", pattern="^(sgbm|3way|hh)$")  # OpenCV SGBM path mode: 5 paths, 3-way, full 8
    flip_pass: bool = True  # match the upside-down pair too and average: removes SGBM's top-down path bias
    pass_agreement_px: float = Field(1.0, gt=0)  # the two passes must agree this well
    subpixel_window_px: int = Field(9, ge=0, le=31)  # Lucas-Kanade sub-pixel refinement window (0: SGBM's own, pixel-locked)
    min_texture_dn: float = Field(2.5, ge=0)  # left-window grey std (8-bit DN) below which a match is dropped (sky)
    texture_window_px: int = Field(9, ge=3)
    min_match_ncc: float = Field(0.5, ge=-1, le=1)  # left vs matched right window NCC below this: noise on noise (-1: off)
    ncc_max_texture_dn: float = Field(10.0, ge=0)  # ... checked where the left window's grey std is below this
    border_px: int = Field(2, ge=0)  # matches whose window comes this close to an image edge are dropped
    edge_jump_px: float = Field(3.0, ge=0)  # disparity jump that marks an occlusion edge (0: keep edges)
    edge_window_px: int = Field(3, ge=1)  # matches this close to an occlusion edge are dropped
    workers: int = Field(0, ge=0)  # threads matching pairs side by side (0: the CPUs available, at most 2)

    @field_validator("subpixel_window_px")
    @classmethod
    def _centred_window(cls, v: int) -> int:
        # an even box has no centre pixel: the window would sit half a pixel aside and bias sloped ground
        if v != 0 and v % 2 == 0:
            raise ValueError(f"an odd window (or 0: off), not {v}")
        return v


class CloudSettings(_S):
    """Merging and cleaning of the stereo points (open3d)."""

    sigma_disparity_px: float = Field(0.25, gt=0)  # matching error for the expected sigma_z
    max_range_m: float = Field(20.0, gt=0)  # stereo points farther from the camera are dropped
    thin_samples_per_cell: float = Field(1.0, ge=0)  # pixels kept across a voxel, in rows and columns (0: all)
    voxel_m: float = Field(0.02, gt=0)  # voxel averaging before the outlier removal
    sor_neighbors: int = Field(0, ge=0)  # open3d statistical outlier removal (0: none; occlusion edges are cut in stereo)
    sor_std_ratio: float = Field(2.5, gt=0)
    sor_range_bands_m: tuple[float, ...] = (4.0, 7.0, 10.0, 14.0)  # SOR per range band (density falls with range)


class GridSettings(_S):
    """The DEM/DOM grid: nodes on multiples of cell_m in the site frame, range-adaptive fits (stages/terrain/grid.py)."""

    cell_m: float = Field(0.02, gt=0)
    half_extent_m: float = Field(16.0, gt=0)  # square around the rover, unless north/east ranges are given
    north_range_m: tuple[float, float] | None = None
    east_range_m: tuple[float, float] | None = None
    max_range_m: float = Field(15.0, gt=0)  # cells farther from the rover stay nodata
    scales_cells: tuple[float, ...] = (1.0, 2.0, 4.0)  # Gaussian widths (sigma, cells) of the local plane fits
    min_support: float = Field(1.0, gt=0)  # Gaussian-weighted points a fit needs around its node
    max_offset: float = Field(0.8, gt=0)  # the points' centroid within this many kernel sigmas of the node
    footprint_factor: float = Field(3.5, gt=0)  # kernel sigma allowed: this x the pixel's ground footprint
    # a fit wider than the finest whose RMS residual exceeds this x the points' own sigma straddles a step
    # (a rock's occluding edge): refused, for measuring and for filling
    max_misfit: float = Field(2.0, gt=0)
    fill_holes_cells: int = Field(5, ge=0)  # nodes this close to measured ones are filled (and flagged)
    fill_sigma_per_m: float = Field(0.5, ge=0)  # a filled node's sigma grows by this x its distance to data
    # a lone cell (no neighbour of its 3 x 3 departing so) more than despike_m and despike_sigma x its sigma_z from a
    # robust plane through its despike_window_m neighbourhood is a stray point, not ground (a rock covers many
    # cells): nodata.  despike_m 0: off
    despike_m: float = Field(0.3, ge=0)
    despike_sigma: float = Field(3.0, gt=0)
    despike_window_m: float = Field(1.0, gt=0)


class PickSettings(_S):
    """Picking on the DEM (stages/pick): measured support around the target, and its height sigma."""

    footprint_m: float = Field(0.04, gt=0)  # radius around the target whose DEM cells support its height
    # ... or this many times the DEM's resolution there (the fit kernel sigma of the nearest measured node),
    # if larger: in the far field, where navcam pixels land several cells apart, a gap of one pixel footprint
    # is the sampling, not a hole
    resolution_factor: float = Field(1.0, ge=0)
    # ... or this many navcam pixel footprints on the ground there (slant / f / sin(incidence)), if larger: a
    # match's 5-px SGBM block reaches 2 pixel rows either side of its centre, so the ground that close to a
    # measured node took part in its match (at 14 m on the sample's level ground 2 x ~5 cm): the sampling, not
    # a hole.  Tied to stereo.block_size_px = 5 (block // 2): change the two together
    pixel_footprint_factor: float = Field(2.0, ge=0)
    min_measured_fraction: float = Field(0.3, ge=0, le=1)  # of the footprint's cells that have a DEM height
    max_sigma_z_m: float = Field(0.10, gt=0, le=bounds_of(SigmaM)[1])  # height sigma above which the DEM cannot place the target
    snap_m: float = Field(0.06, ge=0)  # a spot without DEM height takes its height from measured nodes this close (or the support radius)
    given_sigma_m: float = Field(0.02, gt=0, le=bounds_of(SigmaM)[1])  # forced, and no DEM height: the coordinates as given, this sigma
    navcam_snap_px: float = Field(6.0, ge=0, le=50)  # a navcam pick without disparity takes the nearest one this close
    # ... of the nearer surface where the disparities that close jump by more than this (an occlusion edge: a click on
    # a rock's crest means the rock); the stereo stage's edge_jump_px
    navcam_edge_jump_px: float = Field(3.0, gt=0)
    # the height of a spot picked on the DEM from the stereo points within this radius of it (or one navcam pixel
    # footprint there, if larger), their median, where at least stereo_min_points are: the DEM's fit kernel rounds a
    # rock's top off (stages/pick/stereo_height.py); false: the DEM's height
    stereo_height: bool = True
    stereo_radius_m: float = Field(0.01, gt=0)
    stereo_min_points: int = Field(8, ge=1)
    # ... and where fewer than that lie within the radius and the spot is at a crest (its image on the near half of
    # the band the stereo stage drops around an occlusion edge, disparities jumping by navcam_edge_jump_px, or at most
    # this many rows below the band: one SGBM block, stereo.block_size_px; change the two together), the height of the
    # crest's ray over it (stages/pick/stereo_height.py); 0: no crest (the nearest stereo_min_points' median, or the
    # DEM's height where even those are too few)
    crest_reach_px: float = Field(5.0, ge=0)
    # ... where the spot lies behind the band's first near match (the rock's face below its top) by at most this depth:
    # not ground far behind a fold of the terrain or in a rock's occlusion shadow, nor ground in front of a ridge
    crest_depth_m: float = Field(0.06, gt=0)
    # ... and the crest's ray is at most this much above the spot's points: the centimetre the stereo loses at a rock's
    # crest (its first rows dropped, the next ones biased), not a ridge of the ground several rows away
    crest_raise_m: float = Field(0.012, ge=0)


class TerrainSettings(_S):
    stereo: StereoSettings = StereoSettings()
    cloud: CloudSettings = CloudSettings()
    grid: GridSettings = GridSettings()


class CalibrationSigmas(_S):
    """1-sigma errors of the rover's calibration that the navcam images cannot see.

    They enter the displacement's bundle adjustment as nuisance parameters with these
    priors, so its covariance holds what the survey (精测), the mast encoders and the
    stereo calibration leave: the survey accuracy of one frame (0.03 deg, 1 mm), the
    encoder and zero-offset accuracy (0.02 deg), the relative stereo calibration (0.002
    deg, 0.1 mm: 0.08 px of disparity, 0.04 % of it) -- the sizes the simulator draws
    its true rover with.  A disparity scale error scales both stations' points alike,
    so the traverse inherits it; the mast's mount in the rover frame turns the whole
    motion: no image sees either.
    """

    joint_deg: float = Field(0.02, ge=0)  # each pair's mast yaw and pitch (encoder, per capture)
    zero_offset_deg: float = Field(0.02, ge=0)  # the mast's yaw and pitch zero offsets (common to all pairs)
    mast_mount_deg: float = Field(0.042, ge=0)  # the yaw axis in the rover frame (mast base and yaw mount)
    head_mount_deg: float = Field(0.03, ge=0)  # the pitch joint on the yaw joint
    camera_mount_deg: float = Field(0.03, ge=0)  # the navcam head on the pitch joint
    mount_xyz_m: float = Field(0.0012, ge=0)  # translation of each of these three mounts
    disparity_bias_px: float = Field(0.1, ge=0)  # disparity offset of the navcam pair (relative rotation)
    pair_disparity_bias_px: float = Field(0.03, ge=0)  # each pair's own (stereo error correlated over a pair)
    disparity_scale: float = Field(0.0006, ge=0)  # relative disparity error (baseline: relative translation)


class DisplacementSettings(_S):
    """Cross-station displacement (SPEC §7): pair selection, coarse-to-fine matching, bundle adjustment, gates.

    Pixels are full-resolution navcam pixels; distances in m; sigmas 1-sigma.
    """

    # pair selection by predicted shared ground
    footprint_cell_m: float = Field(0.5, gt=0)  # cells of the shared-ground map
    footprint_max_range_m: float = Field(14.0, gt=0)  # a pair's footprint: its stereo points nearer than this
    max_tilt: float = Field(2.2, gt=1)  # a shared cell counts if the affine view change is this anisotropic at most
    max_scale_ratio: float = Field(3.0, gt=1)  # ... and changes the scale by at most this factor
    guided_max_tilt: float = Field(4.0, gt=1)  # the same for matching inside windows of the coarse estimate
    near_m: float = Field(4.0, gt=0)  # pairs of pairs rank by shared ground weighted by (near_m / farther range)^2
    min_shared_m2: float = Field(1.5, ge=0)  # a pair of pairs is matched if it shares at least this much ground
    time_budget_s: float = Field(180.0, gt=0)  # matching stops taking pairs (best shared ground first) after this
    max_features: int = Field(16000, ge=100)  # SIFT keypoints per left navcam image (2048 px: about 4 per 1000 px)
    feature_downscale: int = Field(1, ge=1, le=4)  # SIFT on the left image downsampled by this (2: 4x faster, coarser)
    # coarse: descriptor matching without a window, then 4-DoF RANSAC (IMU pitch/roll) on 3-D-3-D
    coarse_ratio: float = Field(0.8, gt=0, le=1)
    coarse_prior_k: float = Field(5.0, gt=0)  # hypotheses farther than this many prior sigmas are discarded
    ransac_iters: int = Field(3000, ge=10)
    min_coarse_inliers: int = Field(12, ge=3)
    # guided: windows from the coarse estimate's covariance
    guided_k: float = Field(3.0, gt=0)  # window radius in sigmas of the predicted pixel
    guided_min_radius_px: float = Field(6.0, gt=0)
    guided_max_radius_px: float = Field(120.0, gt=0)
    guided_ratio: float = Field(0.9, gt=0, le=1)
    guided_ratio_window: float = Field(2.0, ge=1)  # the ratio test looks this many window radii wide (the best must be inside the window)
    inlier_k: float = Field(3.5, gt=0)  # 3-D residual tolerance in sigmas of the two stereo points
    # bundle adjustment
    sigma_px: float = Field(0.5, gt=0)
    sigma_disp_px: float = Field(0.2, gt=0)  # a keypoint's disparity, refined to sub-pixel (LK) from SGBM's
    max_ba_points: int = Field(800, ge=10)  # a random subset of the inliers enters the adjustment
    scale_weighted: bool = True  # a keypoint's u, v sigma in the adjustment grows with its SIFT scale
    # the new station's keypoints moved onto the previous station's by matching its patch, resampled through the
    # ground's affine between the two views (stages.displacement.refine); a link whose patch correlates below
    # refine_min_ncc is dropped
    cross_refine: bool = True
    refine_min_ncc: float = Field(0.8, gt=0, le=1)
    reject_k: float = Field(4.0, gt=0)  # points with a residual beyond this many sigmas leave the adjustment
    calibration: CalibrationSigmas = CalibrationSigmas()
    # gates
    min_inliers: int = Field(40, ge=3)
    min_bearing_spread_deg: float = Field(10.0, ge=0)  # 10-90 % span of the inliers' bearing from the new station
    min_range_spread_m: float = Field(1.0, ge=0)  # 10-90 % span of the inliers' range from the new station
    max_sigma_heading_deg: float = Field(0.05, gt=0)
    max_sigma_position_frac: float = Field(0.003, gt=0)  # of the traverse (Zhurong: 3 % of ~10 m; Yutu 1-4 %)
    max_rms_px: float = Field(1.5, gt=0)
    prior_k: float = Field(3.0, gt=0)  # the estimate must agree with the odometry prior within this many sigmas
    seed: int = 0


class Settings(_S):
    solver: SolverSettings = SolverSettings()
    terrain: TerrainSettings = TerrainSettings()
    pick: PickSettings = PickSettings()
    errors: ErrorModel = ErrorModel()
    error_map: ErrorMapSettings = ErrorMapSettings()
    displacement: DisplacementSettings = DisplacementSettings()

    @classmethod
    def load(cls, path: str | Path | None) -> "Settings":
        if path is None:
            return cls()
        return load_model(path, cls, allow_empty=True).model

    def sha256(self) -> str:
        return hashlib.sha256(json.dumps(self.model_dump(mode="json"), sort_keys=True).encode()).hexdigest()


def settings_file_for(station: str | Path | None, given: str | Path | None) -> Path | None:
    """The settings file of a run on ``station`` (an archive folder): ``given`` (``--settings``) when set, else the
    archive's own ``settings.yaml`` when it has one (a station's settings travel with it), else None (defaults)."""
    if given is not None:
        return Path(given)
    if station is not None and (Path(station) / "settings.yaml").is_file():
        return Path(station) / "settings.yaml"
    return None
