"""Science targets (SPEC §8): how each was picked, its allowed range, preferred block and bands.

A targets file is YAML: ``{rover_pose: {...} (optional), targets: [ {id, one of
rover_m | site_ned_m | dom_px | navcam, range_m: [min, max], block?, bands_nm?,
sigma_m?, note?}, ... ]}``.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from pydantic import BaseModel, ConfigDict, field_validator, model_validator

from pipeline.errors import BadInput
from pipeline.files.strict_io import load_model
from pipeline.geometry.frames import T_site_rover_from_pose
from pipeline.inputs.physical import (
    AngleDeg,
    Bands,
    Id,
    PixelPx,
    RangeM,
    SigmaDeg,
    SigmaM,
    SiteM,
    TargetRoverM,
    Text,
    TiltDeg,
    WindowNumber,
    Windows,
)

PICK_KEYS = ("rover_m", "site_ned_m", "dom_px", "navcam")

#: The MSCam's science range (m): the allowed MSCam-target distance of a target that states none, in a targets
#: file, on the command line (``mastaim aim``, ``mastaim pick``) and on the picking page alike.  1.5 m is the
#: camera's near focus, 15 m the reach of the day's terrain (``terrain.grid.max_range_m``): beyond it the DEM
#: holds no height to place a target and the MSCam footprint outgrows a rock.  The one home of this default.
SCIENCE_RANGE_M: tuple[float, float] = (1.5, 15.0)


class _Strict(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)


class RoverPose(_Strict):
    """Telemetry pose: rover origin in site NED (m), heading/pitch/roll (deg), optional 1-sigma."""

    position_ned_m: tuple[SiteM, SiteM, SiteM]
    heading_deg: AngleDeg
    pitch_deg: TiltDeg = 0.0
    roll_deg: TiltDeg = 0.0
    position_sigma_m: SigmaM | None = None
    heading_sigma_deg: SigmaDeg | None = None
    attitude_sigma_deg: SigmaDeg | None = None

    def T_site_rover(self) -> np.ndarray:
        return T_site_rover_from_pose(self.position_ned_m, self.heading_deg, self.pitch_deg, self.roll_deg)


class NavcamPick(_Strict):
    """A pixel (u, v) = (col, row) of the left image of a navcam pair."""

    pair: Id
    u: PixelPx
    v: PixelPx


class BlockSpec(_Strict):
    """Preferred ROI block: rows x cols windows, top-left window number (default centred)."""

    rows: Windows = 2
    cols: Windows = 3
    top_left_window: WindowNumber | None = None


class Target(_Strict):
    id: Id
    rover_m: tuple[TargetRoverM, TargetRoverM, TargetRoverM] | None = None
    site_ned_m: tuple[SiteM, SiteM, SiteM] | None = None
    dom_px: tuple[PixelPx, PixelPx] | None = None
    navcam: NavcamPick | None = None
    range_m: tuple[RangeM, RangeM] = SCIENCE_RANGE_M
    block: BlockSpec | None = None
    bands_nm: Bands | None = None
    sigma_m: SigmaM | None = None
    note: Text | None = None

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

    @field_validator("targets")
    @classmethod
    def _unique(cls, v):
        ids = [t.id for t in v]
        dup = sorted({i for i in ids if ids.count(i) > 1})
        if dup:
            raise ValueError(f"duplicate target ids {dup}")
        return v


def load_targets(path: str | Path, allow_empty: bool = False) -> tuple[TargetsFile, str]:
    """Load and validate a targets file; returns (targets, sha256 of the file).

    An empty ``targets`` list is bad input (exit 2) unless ``allow_empty`` (a file a tool keeps, e.g. the
    picking page's day targets after the last pick was removed)."""
    tf, digest = load_model(path, TargetsFile, what="a mapping with a 'targets' list")
    if not tf.targets and not allow_empty:
        raise BadInput("the targets list is empty; a targets file gives at least one target", file=str(path),
                       field="targets")
    return tf, digest
