"""Science targets (SPEC §8): how each was picked, its allowed range, preferred block and bands.

A targets file is YAML: ``{rover_pose: {...} (optional), targets: [ {id, one of
rover_m | site_ned_m | dom_px | navcam, range_m: [min, max], block?, bands_nm?,
sigma_m?, note?}, ... ]}``.
"""

from __future__ import annotations

import hashlib
from pathlib import Path
from typing import Annotated

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, ValidationError, model_validator

from .errors import BadInput
from .frames import T_site_rover_from_pose
from .yaml_io import read_yaml, validation_error_to_bad_input

Finite = Annotated[float, Field(allow_inf_nan=False)]
PICK_KEYS = ("rover_m", "site_ned_m", "dom_px", "navcam")


class _Strict(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)


class RoverPose(_Strict):
    """Telemetry pose: rover origin in site NED (m), heading/pitch/roll (deg), optional 1-sigma."""

    position_ned_m: tuple[Finite, Finite, Finite]
    heading_deg: Finite
    pitch_deg: Finite = 0.0
    roll_deg: Finite = 0.0
    position_sigma_m: Annotated[float, Field(ge=0)] | None = None
    heading_sigma_deg: Annotated[float, Field(ge=0)] | None = None
    attitude_sigma_deg: Annotated[float, Field(ge=0)] | None = None

    def T_site_rover(self) -> np.ndarray:
        return T_site_rover_from_pose(self.position_ned_m, self.heading_deg, self.pitch_deg, self.roll_deg)


class NavcamPick(_Strict):
    pair: str
    u: Finite
    v: Finite


class BlockSpec(_Strict):
    """Preferred ROI block: rows x cols windows, top-left window number (default centred)."""

    rows: Annotated[int, Field(ge=1)] = 2
    cols: Annotated[int, Field(ge=1)] = 3
    top_left_window: Annotated[int, Field(ge=1)] | None = None


class Target(_Strict):
    id: Annotated[str, Field(min_length=1)]
    rover_m: tuple[Finite, Finite, Finite] | None = None
    site_ned_m: tuple[Finite, Finite, Finite] | None = None
    dom_px: tuple[Finite, Finite] | None = None
    navcam: NavcamPick | None = None
    range_m: tuple[Annotated[float, Field(ge=0, allow_inf_nan=False)], Annotated[float, Field(gt=0)]] = (1.5, 15.0)
    block: BlockSpec | None = None
    bands_nm: tuple[Annotated[float, Field(gt=0)], ...] | None = None
    sigma_m: Annotated[float, Field(ge=0, allow_inf_nan=False)] | None = None
    note: str | None = None

    @model_validator(mode="after")
    def _one_pick(self):
        given = [k for k in PICK_KEYS if getattr(self, k) is not None]
        if len(given) != 1:
            raise ValueError(f"give exactly one of {', '.join(PICK_KEYS)} (got {given or 'none'})")
        if not self.range_m[0] < self.range_m[1]:
            raise ValueError(f"range_m [{self.range_m[0]}, {self.range_m[1]}] needs min < max")
        return self

    @property
    def picked_by(self) -> str:
        return next(k for k in PICK_KEYS if getattr(self, k) is not None)


class TargetsFile(_Strict):
    rover_pose: RoverPose | None = None
    targets: list[Target]

    @model_validator(mode="after")
    def _unique(self):
        ids = [t.id for t in self.targets]
        dup = sorted({i for i in ids if ids.count(i) > 1})
        if dup:
            raise ValueError(f"duplicate target ids {dup}")
        return self


_FIELDS = set()
for _m in (RoverPose, NavcamPick, BlockSpec, Target, TargetsFile):
    _FIELDS |= set(_m.model_fields)


def load_targets(path: str | Path) -> tuple[TargetsFile, str]:
    """Load and validate a targets file; returns (targets, sha256 of the file)."""
    raw = read_yaml(path)
    if not isinstance(raw, dict):
        raise BadInput("expected a mapping with a 'targets' list", file=str(path))
    try:
        tf = TargetsFile.model_validate(raw)
    except ValidationError as exc:
        raise validation_error_to_bad_input(exc, path, _FIELDS) from None
    return tf, hashlib.sha256(Path(path).read_bytes()).hexdigest()
