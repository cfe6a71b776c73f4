"""The typed record of one displacement attempt, passed or not (``displacement.json``).

Every attempt keeps what was tried and what was found: the pairs with their
predicted shared ground and matches, the estimate (when one was reached) with
its covariance, and every gate with its value, threshold and verdict.
``cov6`` is over [rotation (rad), translation (m)] of a left perturbation of
``T_site_rover`` in site axes (N, E, D): ``R = exp(skew(d_rot)) R_est``.
"""

from __future__ import annotations

from typing import Literal

import numpy as np
from pydantic import BaseModel, ConfigDict

from pipeline.errors import TargetRefused
from pipeline.frames import T_site_rover_from_pose

SCHEMA = "mastaim.displacement/1"


class _R(BaseModel):
    model_config = ConfigDict(extra="forbid")


class Gate(_R):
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


class PairUse(_R):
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


class Pose(_R):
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


class DisplacementResult(_R):
    """The new station's pose in site from features shared with the previous station (SPEC §7)."""

    schema_id: str = SCHEMA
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
    rms_px: float | None = None
    observation_sigmas_px: tuple[float, float, float] | None = None  # u, v, disparity, from the residuals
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
