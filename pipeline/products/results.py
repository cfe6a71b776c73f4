"""Typed results that pass between stages: picked targets, commands, refusals, the day's outcome.

Field names and units are those of the command sheet (SPEC §9): angles in
degrees, lengths in metres, pixels (u, v) on the MSCam image.  A ``Command`` or
``Refusal`` serialises (``model_dump(mode="json")``) to exactly its entry in the
sheet; the sheet's JSON Schema stays the authority on bounds.
"""

from __future__ import annotations

from pathlib import Path
from typing import Literal

import numpy as np
from pydantic import BaseModel, ConfigDict, Field

from pipeline.errors import TargetRefused
from pipeline.geometry.frames import T_site_rover_from_pose
from pipeline.products.sheet_model import Sheet, SheetCommand, SheetRefusal

Vec2 = tuple[float, float]
Vec3 = tuple[float, float, float]


class _M(BaseModel):
    model_config = ConfigDict(extra="forbid")


# ----------------------------------------------------------------------------- picks
class PickedTarget(_M):
    """A target resolved on a station's terrain: a point in that station's ``site`` frame (m) and its 1-sigma (m)."""

    id: str
    site_ned_m: Vec3
    sigma_m: float = Field(ge=0)
    picked_by: str
    range_m: Vec2
    block: dict | None = None
    bands_nm: list[float] | None = None
    note: str | None = None
    detail: dict = Field(default_factory=dict)

    def as_target(self):
        from pipeline.inputs.targets import BlockSpec, Target

        return Target(id=self.id, site_ned_m=self.site_ned_m, range_m=self.range_m,
                      block=BlockSpec(**self.block) if self.block else None,
                      bands_nm=tuple(self.bands_nm) if self.bands_nm else None, sigma_m=self.sigma_m, note=self.note)

    @property
    def p_site(self) -> np.ndarray:
        return np.array(self.site_ned_m, float)


class SuggestedPose(_M):
    """The drive advice of the cross-station flow as a pose: where the rover should stand to image the target.

    ``position_ned_m`` (rover origin, m) and ``heading_deg`` are in the stated site frame; ``rover_m`` is
    the same origin in the current rover frame (m), whatever the site frame.  ``range_m`` is the MSCam
    to target distance from there; slope (deg) and roughness (m) of the ground under the rover.
    """

    model_config = ConfigDict(extra="forbid", allow_inf_nan=False)
    position_ned_m: Vec3
    heading_deg: float
    rover_m: Vec3
    drive_m: float = Field(ge=0)
    range_m: float = Field(gt=0)
    slope_deg: float = Field(ge=0)
    roughness_m: float = Field(ge=0)

    @classmethod
    def of_advice(cls, s: dict, T_site_rover: np.ndarray) -> "SuggestedPose":
        """From the advice's result dict (site NED position and heading in the frame of ``T_site_rover``)."""
        p = np.asarray(s["position_ned_m"], float)
        r = T_site_rover[:3, :3].T @ (p - T_site_rover[:3, 3])
        return cls(position_ned_m=tuple(float(x) for x in p), heading_deg=float(s["heading_deg"]),
                   rover_m=tuple(float(x) for x in r), drive_m=float(s["drive_m"]), range_m=float(s["range_m"]),
                   slope_deg=float(s["slope_deg"]), roughness_m=float(s["roughness_m"]))

    def in_frame(self, T_site_rover: np.ndarray, T_site_rover_was: np.ndarray) -> "SuggestedPose":
        """The same pose in the site frame of ``T_site_rover`` (it was stated through ``T_site_rover_was``)."""
        p = T_site_rover[:3, :3] @ np.array(self.rover_m) + T_site_rover[:3, 3]
        h = np.deg2rad(self.heading_deg)
        f = T_site_rover[:3, :3] @ T_site_rover_was[:3, :3].T @ np.array([np.cos(h), np.sin(h), 0.0])
        return self.model_copy(update={"position_ned_m": tuple(float(x) for x in p),
                                       "heading_deg": float(np.degrees(np.arctan2(f[1], f[0])))})


class Refusal(_M):
    """A target that gets no command: the check that refused it, why, and advice where there is some
    (for an out-of-range target, ``suggested_pose``: the advised drive spot, machine-readable)."""

    target_id: str
    check: str
    reason: str
    advice: str | None = None
    suggested_pose: SuggestedPose | None = None

    @classmethod
    def of(cls, exc: TargetRefused, advice: str | None = None, prefix: str = "",
           suggested_pose: SuggestedPose | None = None) -> "Refusal":
        return cls(target_id=exc.target_id, check=f"{prefix}{exc.check}", reason=exc.reason, advice=advice,
                   suggested_pose=suggested_pose)

    def in_frame(self, T_site_rover: np.ndarray, T_site_rover_was: np.ndarray) -> "Refusal":
        """The same refusal with its suggested pose (if any) in the site frame of ``T_site_rover``."""
        if self.suggested_pose is None:
            return self
        return self.model_copy(update={"suggested_pose": self.suggested_pose.in_frame(T_site_rover, T_site_rover_was)})


class PickResult(_M):
    """Output of the pick stage: every target of the day, picked or refused."""

    station: str
    picked: list[PickedTarget] = []
    refused: list[Refusal] = []

    def get(self, target_id: str) -> PickedTarget | None:
        return next((p for p in self.picked if p.id == target_id), None)


# ----------------------------------------------------------------------------- commands
class TargetInfo(_M):
    picked_by: str
    rover_m: Vec3
    site_ned_m: Vec3 | None
    sigma_m: float
    note: str | None = None


class MastAngles(_M):
    yaw_deg: float
    pitch_deg: float


class BlockInfo(_M):
    rows: int
    cols: int
    top_left_window: int
    edges_px: tuple[float, float, float, float]


class MscamInfo(_M):
    aim_px: Vec2
    predicted_target_px: Vec2
    roi_windows: list[int]
    block: BlockInfo
    bands_nm: list[float] | None = None


class SolverInfo(_M):
    method: str
    iterations: int
    residual_px: float
    alternatives_deg: list[Vec2] = []


class AimingErrorInfo(_M):
    three_sigma_deg: float
    three_sigma_px: Vec2
    margin_px: Vec2
    margin_deg: float
    flagged: bool
    joint_sigma_deg: float  # flat joint error (uncalibrated config) or control error (calibrated config)
    target_sigma_m: float
    error_model: Literal["flat_joint_sigma", "calibrated_covariance"] = "flat_joint_sigma"
    survey_sigma_px: Vec2 | None = None  # 1-sigma (u, v) of the fitted survey covariance (calibrated config)


class Checks(_M):
    in_front: Literal["passed"] = "passed"
    joint_limits: Literal["passed"] = "passed"
    min_range: Literal["passed"] = "passed"
    science_range: Literal["passed"] = "passed"
    converged: Literal["passed"] = "passed"
    visibility: Literal["passed", "not_checked"]
    visibility_note: str | None = None
    #: the 3-sigma fits inside the block; "flagged": it does not (only the rover's default block; a
    #: requested block that it does not fit is refused by the check block_3sigma)
    block_3sigma: Literal["passed", "flagged"] = "passed"


class HandoffInfo(_M):
    """How a handed-over target came (the sheet's ``handoff``): via the day's displacement or a traverse."""

    via: Literal["displacement", "traverse"]
    from_station: str
    chain: str | None = None
    reidentification: str | None = None


class Command(_M):
    """One mast command (SPEC §9)."""

    target_id: str
    flow: Literal["same_station", "cross_station"]
    target: TargetInfo
    range_m: float
    allowed_range_m: Vec2
    mast: MastAngles
    mscam: MscamInfo
    solver: SolverInfo
    aiming_error: AimingErrorInfo
    checks: Checks
    advice: str | None = None
    frame: str | None = None  # the site frame ``target.site_ned_m`` is stated in (the sheet's)
    handoff: HandoffInfo | None = None  # handed over from an earlier station: how

    def in_frame(self, T_site_rover: np.ndarray) -> "Command":
        """The same command with ``target.site_ned_m`` re-expressed through ``T_site_rover`` (from ``rover_m``)."""
        p = T_site_rover[:3, :3] @ np.array(self.target.rover_m) + T_site_rover[:3, 3]
        return self.model_copy(update={"target": self.target.model_copy(
            update={"site_ned_m": tuple(float(x) for x in p)})})


class AimResult(_M):
    """Output of the aim stage: commands and refusals of the day, in input order."""

    station: str
    commands: list[Command] = []
    refused: list[Refusal] = []
    handed_over: list[str] = []
    relocalised: dict[str, dict] = {}  # per handed-over target: its height re-measured on this station's DEM


class DailyResult(_M):
    """What a daily run returns to the app: the written sheet and where things are."""

    model_config = ConfigDict(extra="forbid", arbitrary_types_allowed=True)
    station: str
    workspace: Path
    sheet_path: Path
    sheet: Sheet
    run_log: dict

    @property
    def commands(self) -> list[SheetCommand]:
        return self.sheet.commands

    @property
    def refused(self) -> list[SheetRefusal]:
        return self.sheet.refused


# ----------------------------------------------------------------------------- displacement
#: The record of one cross-station displacement attempt, passed or not (``displacement.json``).
#: Every attempt keeps what was tried and what was found: the pairs with their predicted shared
#: ground and matches, the estimate (when one was reached) with its covariance, and every gate
#: with its value, threshold and verdict.  ``cov6`` is over [rotation (rad), translation (m)] of a
#: left perturbation of ``T_site_rover`` in site axes (N, E, D): ``R = exp(skew(d_rot)) R_est``.
DISPLACEMENT_SCHEMA = "mastaim.displacement/1"


class Gate(_M):
    """One quality gate: ``value`` compared with ``threshold`` (``sense`` min: value >= threshold)."""

    name: str
    value: float
    threshold: float
    sense: Literal["min", "max"]
    passed: bool
    unit: str = ""

    @classmethod
    def check(cls, name: str, value: float, threshold: float, sense: str, unit: str = "") -> "Gate":
        value, threshold = float(value), float(threshold)
        ok = bool(np.isfinite(value) and (value >= threshold if sense == "min" else value <= threshold))
        return cls(name=name, value=value, threshold=threshold, sense=sense, passed=ok, unit=unit)

    def text(self) -> str:
        return f"{self.name} {self.value:.4g}{self.unit} ({self.sense} {self.threshold:.4g}{self.unit})"


class PairUse(_M):
    """A (previous station pair, new station pair) considered for matching."""

    pair_from: str
    pair_to: str
    shared_m2: float  # predicted shared ground (m^2) under the odometry prior, matchable without a window
    guided_m2: float  # ... matchable inside the windows of the coarse estimate
    status: Literal["matched", "guided", "below_min_shared", "over_time_budget"]
    coarse_matches: int = 0  # descriptor matches without a window
    coarse_inliers: int = 0  # of those, agreeing with the coarse estimate
    guided_matches: int = 0  # matches inside the windows of the coarse estimate
    inliers: int = 0  # points in the final bundle adjustment


class Pose(_M):
    position_ned_m: tuple[float, float, float]
    heading_deg: float
    pitch_deg: float
    roll_deg: float

    def T(self) -> np.ndarray:
        return T_site_rover_from_pose(self.position_ned_m, self.heading_deg, self.pitch_deg, self.roll_deg)

    @classmethod
    def of(cls, position, hpr) -> "Pose":
        return cls(position_ned_m=tuple(float(v) for v in position), heading_deg=float(hpr[0]), pitch_deg=float(hpr[1]),
                   roll_deg=float(hpr[2]))


class DisplacementResult(_M):
    """The new station's pose in site from features shared with the previous station (SPEC §7)."""

    schema_id: str = DISPLACEMENT_SCHEMA
    from_station: str
    to_station: str
    passed: bool
    failed_gates: list[str]
    reason: str | None  # why it was refused (every failed gate), None when passed
    prior: Pose
    prior_sigma: tuple[float, float, float]  # position (m), heading (deg), attitude (deg)
    traverse_m: float  # horizontal, previous station to the prior (or the estimate when there is one)
    estimate: Pose | None = None
    cov6: list[list[float]] | None = None
    coarse: Pose | None = None  # the robust first estimate (before guided matching)
    matches: int = 0  # guided matches
    inliers: int = 0
    refined: int = 0  # new-station keypoints moved onto the previous station's spot (cross-station refinement)
    refine_dropped: int = 0  # links whose patches did not correlate across the stations (left out)
    refine_moved_px: float | None = None  # median move of the refined keypoints, rectified px
    rms_px: float | None = None
    observation_sigmas_px: tuple[float, float, float] | None = None  # u, v (a keypoint of the median scale), disparity, from the residuals
    calibration: dict[str, list[float]] = {}  # the nuisance calibration as the adjustment estimated it
    pairs: list[PairUse] = []
    gates: list[Gate] = []
    seconds: dict[str, float] = {}

    # ------------------------------------------------------------ numbers
    @property
    def T_site_rover(self) -> np.ndarray:
        if self.estimate is None:
            raise ValueError("this displacement attempt reached no estimate")
        return self.estimate.T()

    @property
    def position_ned_m(self) -> np.ndarray:
        return np.array(self.estimate.position_ned_m)

    @property
    def hpr_deg(self) -> np.ndarray:
        e = self.estimate
        return np.array([e.heading_deg, e.pitch_deg, e.roll_deg])

    @property
    def cov(self) -> np.ndarray:
        return np.array(self.cov6)

    @property
    def sigma_heading_deg(self) -> float:
        return float(np.rad2deg(np.sqrt(self.cov[2, 2])))

    @property
    def sigma_position_m(self) -> np.ndarray:
        return np.sqrt(np.diag(self.cov)[3:])

    def gate(self, name: str) -> Gate | None:
        return next((g for g in self.gates if g.name == name), None)

    # ------------------------------------------------------------ verdict
    def refusal(self) -> TargetRefused:
        first = self.failed_gates[0] if self.failed_gates else "displacement"
        return TargetRefused("displacement", first, self.reason or "the displacement failed")

    def raise_if_failed(self) -> "DisplacementResult":
        if not self.passed:
            raise self.refusal()
        return self

    def summary(self) -> str:
        """One line for a status display or a report."""
        used = [p for p in self.pairs if p.inliers]
        head = f"displacement {self.from_station} -> {self.to_station}"
        if self.estimate is None:
            return f"{head}: refused before an estimate ({', '.join(self.failed_gates)}): {self.reason}"
        d = self.as_dict()
        txt = (f"{head}: {'passed' if self.passed else 'REFUSED'}, {self.inliers} inliers on {len(used)} pairs of pairs, "
               f"correction {np.linalg.norm(d['correction_m']):.3f} m / {d['heading_correction_deg']:+.3f} deg to the "
               f"odometry, 1-sigma {np.linalg.norm(self.sigma_position_m):.4f} m / {self.sigma_heading_deg:.4f} deg")
        return txt if self.passed else f"{txt}; {self.reason}"

    def as_dict(self) -> dict:
        """The JSON record, with the flat keys the sheet, the CLI and the report read."""
        d = self.model_dump(mode="json")
        if self.estimate is not None:
            sd = np.sqrt(np.diag(self.cov))
            d.update(position_ned_m=list(self.estimate.position_ned_m), heading_deg=self.estimate.heading_deg,
                     pitch_deg=self.estimate.pitch_deg, roll_deg=self.estimate.roll_deg,
                     sigma_position_m=sd[3:].tolist(), sigma_rotation_deg=np.rad2deg(sd[:3]).tolist(),
                     correction_m=(self.position_ned_m - np.array(self.prior.position_ned_m)).tolist(),
                     heading_correction_deg=float((self.estimate.heading_deg - self.prior.heading_deg + 180) % 360 - 180))
        return d

    @classmethod
    def from_dict(cls, d: dict) -> "DisplacementResult":
        return cls.model_validate({k: v for k, v in d.items() if k in cls.model_fields})
