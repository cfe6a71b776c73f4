"""The rover-config contract (SPEC §3): pydantic models and a validating loader.

A rover is a YAML file under ``configs/rovers/``.  Its kinematic tree follows
URDF semantics: ``T_parent_child = Trans(xyz_m) . Rot(rpy_deg) . Rot(axis, q + zero_offset_deg)``.
Lengths in metres, angles in degrees; every numeric key carries its unit.
"""

from __future__ import annotations

import hashlib
from pathlib import Path
from typing import Annotated

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, ValidationError, field_validator, model_validator

from .errors import BadInput
from .yaml_io import read_yaml, validation_error_to_bad_input

ROOT_FRAME = "rover"
CONFIG_DIR = Path(__file__).resolve().parent.parent / "configs" / "rovers"

Vec3 = tuple[float, float, float]
Finite = Annotated[float, Field(allow_inf_nan=False)]


class _Strict(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)


class JointSpec(_Strict):
    """A joint on a frame: revolute (``name`` + ``limits_deg``) or fixed at ``fixed_deg``."""

    name: str | None = None
    axis: tuple[Finite, Finite, Finite]
    fixed_deg: Finite | None = None
    limits_deg: tuple[Finite, Finite] | None = None
    zero_offset_deg: Finite = 0.0

    @field_validator("axis")
    @classmethod
    def _unit_axis(cls, v):
        n = float(np.linalg.norm(v))
        if n == 0.0:
            raise ValueError("axis is zero; expected a unit vector")
        if abs(n - 1.0) > 1e-6:
            raise ValueError(f"axis has norm {n:.6g}; expected a unit vector (norm 1)")
        return v

    @field_validator("limits_deg")
    @classmethod
    def _ordered_limits(cls, v):
        if v is not None and not v[0] < v[1]:
            raise ValueError(f"limits_deg [{v[0]}, {v[1]}] has lo >= hi; expected lo < hi")
        return v

    @model_validator(mode="after")
    def _kind(self):
        if self.fixed_deg is not None:
            if self.name is not None or self.limits_deg is not None:
                raise ValueError("a fixed joint (fixed_deg) takes no name or limits_deg")
        else:
            if self.name is None or self.limits_deg is None:
                raise ValueError("a revolute joint needs name and limits_deg (or give fixed_deg)")
        return self


class FrameSpec(_Strict):
    """One frame of the tree, placed relative to its parent."""

    parent: str
    xyz_m: tuple[Finite, Finite, Finite] = (0.0, 0.0, 0.0)
    rpy_deg: tuple[Finite, Finite, Finite] = (0.0, 0.0, 0.0)
    joint: JointSpec | None = None
    note: str | None = None


class RoiSpec(_Strict):
    """ROI downlink grid: square windows of ``window_px``; default block of rows x cols windows."""

    window_px: Annotated[int, Field(gt=0)] = 256
    block_windows: tuple[Annotated[int, Field(gt=0)], Annotated[int, Field(gt=0)]] = (2, 3)


class CameraSpec(_Strict):
    """Pinhole camera with OpenCV distortion (k1, k2, p1, p2, k3) in its optical frame."""

    frame: str
    width_px: Annotated[int, Field(gt=0)]
    height_px: Annotated[int, Field(gt=0)]
    fx_px: Annotated[float, Field(gt=0, allow_inf_nan=False)]
    fy_px: Annotated[float, Field(gt=0, allow_inf_nan=False)]
    cx_px: Finite
    cy_px: Finite
    distortion: tuple[Finite, Finite, Finite, Finite, Finite] = (0.0, 0.0, 0.0, 0.0, 0.0)
    bit_depth: Annotated[int, Field(ge=1, le=16)] = 8
    roi: RoiSpec | None = None
    min_range_m: Annotated[float, Field(ge=0, allow_inf_nan=False)] = 0.0
    bands_nm: tuple[Annotated[float, Field(gt=0)], ...] | None = None

    @model_validator(mode="after")
    def _roi_fits(self):
        if self.roi is not None:
            w = self.roi.window_px
            if self.width_px % w or self.height_px % w:
                raise ValueError(
                    f"image {self.width_px}x{self.height_px} px is not a whole number of {w}-px windows"
                )
            br, bc = self.roi.block_windows
            if br > self.height_px // w or bc > self.width_px // w:
                raise ValueError(f"ROI block {br}x{bc} windows does not fit the window grid")
        return self


class RoverConfig(_Strict):
    """A whole rover: its kinematic tree and its cameras."""

    name: str
    description: str | None = None
    frames: dict[str, FrameSpec]
    cameras: dict[str, CameraSpec]


REQUIRED_FRAMES = ("mast_yaw", "mast_pitch", "mscam_optical")
REQUIRED_CAMERAS = ("mscam",)
ALL_FIELDS = set()
for _m in (JointSpec, FrameSpec, RoiSpec, CameraSpec, RoverConfig):
    ALL_FIELDS |= set(_m.model_fields)


def check_tree(cfg: RoverConfig, file: str) -> None:
    """Structural checks pydantic cannot express: parents, cycles, joints, camera frames."""
    frames = cfg.frames
    if ROOT_FRAME in frames:
        raise BadInput(f"{ROOT_FRAME!r} is the root and cannot be defined", file=file, field=f"frames.{ROOT_FRAME}")
    for name, spec in frames.items():
        if spec.parent != ROOT_FRAME and spec.parent not in frames:
            raise BadInput(
                f"parent {spec.parent!r} is not a frame of this rover (known: {ROOT_FRAME}, {', '.join(frames)})",
                file=file,
                field=f"frames.{name}.parent",
            )
    for name in frames:
        seen = [name]
        cur = name
        while cur != ROOT_FRAME:
            cur = frames[cur].parent
            if cur in seen:
                cycle = " -> ".join(seen + [cur])
                raise BadInput(f"cycle in the frame tree: {cycle}", file=file, field=f"frames.{name}.parent")
            seen.append(cur)
    names: dict[str, str] = {}
    for fname, spec in frames.items():
        if spec.joint is not None and spec.joint.name is not None:
            if spec.joint.name in names:
                raise BadInput(
                    f"joint name {spec.joint.name!r} already used by frame {names[spec.joint.name]!r}",
                    file=file,
                    field=f"frames.{fname}.joint.name",
                )
            names[spec.joint.name] = fname
    for req in REQUIRED_FRAMES:
        if req not in frames:
            raise BadInput(f"required frame {req!r} is missing", file=file, field="frames")
    for jn, fname in (("yaw", "mast_yaw"), ("pitch", "mast_pitch")):
        j = frames[fname].joint
        if j is None or j.name != jn:
            raise BadInput(f"frame {fname!r} must carry the revolute joint named {jn!r}", file=file, field=f"frames.{fname}.joint")
    extra = set(names) - {"yaw", "pitch"}
    if extra:
        raise BadInput(
            f"only the joints 'yaw' and 'pitch' are commandable; also found {sorted(extra)}",
            file=file,
            field="frames",
        )
    # mscam_optical must hang below mast_pitch, which hangs below mast_yaw
    chain = []
    cur = "mscam_optical"
    while cur != ROOT_FRAME:
        chain.append(cur)
        cur = frames[cur].parent
    if "mast_pitch" not in chain or "mast_yaw" not in chain or chain.index("mast_pitch") > chain.index("mast_yaw"):
        raise BadInput("mscam_optical must descend from mast_pitch, which must descend from mast_yaw", file=file, field="frames.mscam_optical.parent")
    for req in REQUIRED_CAMERAS:
        if req not in cfg.cameras:
            raise BadInput(f"required camera {req!r} is missing", file=file, field="cameras")
    for cname, cam in cfg.cameras.items():
        if cam.frame not in frames:
            raise BadInput(f"frame {cam.frame!r} is not a frame of this rover", file=file, field=f"cameras.{cname}.frame")
    if cfg.cameras["mscam"].roi is None:
        raise BadInput("the MSCam needs an roi: {window_px, block_windows}", file=file, field="cameras.mscam.roi")


def resolve_rover_path(name_or_path: str | Path) -> Path:
    """A rover by file path, or by name under ``configs/rovers/`` (``zhurong-nominal``)."""
    p = Path(name_or_path)
    if p.suffix in (".yaml", ".yml") or p.exists():
        return p
    return CONFIG_DIR / f"{name_or_path}.yaml"


def load_rover_config(name_or_path: str | Path) -> tuple[RoverConfig, Path, str]:
    """Load and validate a rover config; returns (config, path, sha256 of the file bytes)."""
    path = resolve_rover_path(name_or_path)
    raw = read_yaml(path)
    if not isinstance(raw, dict):
        raise BadInput("expected a mapping at the top level", file=str(path))
    try:
        cfg = RoverConfig.model_validate(raw)
    except ValidationError as exc:
        raise validation_error_to_bad_input(exc, path, ALL_FIELDS) from None
    check_tree(cfg, str(path))
    digest = hashlib.sha256(path.read_bytes()).hexdigest()
    return cfg, path, digest
