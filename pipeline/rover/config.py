"""The rover-config contract (SPEC §3): pydantic models and a validating loader.

A rover is a YAML file under ``configs/rovers/``.  Its kinematic tree follows
URDF semantics: ``T_parent_child = Trans(xyz_m) . Rot(rpy_deg) . Rot(axis, q + zero_offset_deg)``.
Lengths in metres, angles in degrees; every numeric key carries its unit.
"""

from __future__ import annotations

import re
from pathlib import Path
from typing import Annotated, Literal

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, field_validator, model_validator

from pipeline.errors import BadInput
from pipeline.files.strict_io import load_model
from pipeline.inputs.config_dir import CONFIG_DIR  # noqa: F401  (its users read it here too)
from pipeline.inputs.physical import (
    ID_PATTERN,
    AngleDeg,
    Bands,
    BitDepth,
    DistortionCoef,
    FocalPx,
    Id,
    ImagePx,
    JointSigmaDeg,
    JplPx,
    Linearity,
    Name,
    PerDegc,
    PrincipalPx,
    RangeM,
    TemperatureDegc,
    Text,
    Vec3Angle,
    Vec3Part,
    Vec3Unit,
    Windows,
)

Finite = Annotated[float, Field(allow_inf_nan=False)]

ROOT_FRAME = "rover"

Vec3 = tuple[float, float, float]


class _Strict(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)


class JointSpec(_Strict):
    """A joint on a frame: revolute (``name`` + ``limits_deg``) or fixed at ``fixed_deg``."""

    name: Name | None = None
    axis: Vec3Unit
    fixed_deg: AngleDeg | None = None
    limits_deg: tuple[AngleDeg, AngleDeg] | None = None
    zero_offset_deg: AngleDeg = 0.0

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

    parent: Name
    xyz_m: Vec3Part = (0.0, 0.0, 0.0)
    rpy_deg: Vec3Angle = (0.0, 0.0, 0.0)
    joint: JointSpec | None = None
    note: Text | None = None


class RoiSpec(_Strict):
    """ROI downlink grid: square windows of ``window_px``; default block of rows x cols windows."""

    window_px: ImagePx = 256
    block_windows: tuple[Windows, Windows] = (2, 3)


Vec3F = tuple[JplPx, JplPx, JplPx]


class ThermalSpec(_Strict):
    """Linear temperature compensation of a JPL camera model (SPEC §3, MSL Navcam string B).

    At CCD temperature T (degC, from the image label) the model's vectors are
    ``X(T) = X + (T - reference_degc) * dX_per_degc`` for X in c_m, h_px, v_px
    (the same frame as the model).
    """

    reference_degc: TemperatureDegc
    dc_m_per_degc: tuple[PerDegc, PerDegc, PerDegc] = (0.0, 0.0, 0.0)
    dh_px_per_degc: tuple[PerDegc, PerDegc, PerDegc] = (0.0, 0.0, 0.0)
    dv_px_per_degc: tuple[PerDegc, PerDegc, PerDegc] = (0.0, 0.0, 0.0)
    range_degc: tuple[TemperatureDegc, TemperatureDegc] | None = None
    note: Text | None = None


PINHOLE_KEYS = ("fx_px", "fy_px", "cx_px", "cy_px")
JPL_KEYS = ("c_m", "a", "h_px", "v_px", "o", "r")


class CameraSpec(_Strict):
    """A camera in its frame of the tree: ``model: pinhole`` (OpenCV k1, k2, p1, p2, k3; the default),
    ``cahvor`` (``c_m, a, h_px, v_px, o, r`` as in the PDS labels) or ``cahvore`` (plus ``e``, ``linearity``)."""

    model: Literal["pinhole", "cahvor", "cahvore"] = "pinhole"
    frame: Name
    width_px: ImagePx
    height_px: ImagePx
    fx_px: FocalPx | None = None
    fy_px: FocalPx | None = None
    cx_px: PrincipalPx | None = None
    cy_px: PrincipalPx | None = None
    distortion: tuple[DistortionCoef, DistortionCoef, DistortionCoef, DistortionCoef, DistortionCoef] = (0.0,) * 5
    c_m: Vec3Part | None = None
    a: Vec3Unit | None = None
    h_px: Vec3F | None = None
    v_px: Vec3F | None = None
    o: Vec3Unit | None = None
    r: tuple[DistortionCoef, DistortionCoef, DistortionCoef] | None = None
    e: tuple[DistortionCoef, DistortionCoef, DistortionCoef] | None = None
    linearity: Linearity | None = None
    thermal: ThermalSpec | None = None
    bit_depth: BitDepth = 8
    roi: RoiSpec | None = None
    min_range_m: RangeM = 0.0
    bands_nm: Bands | None = None  # as a command sheet states them: at most 64, each once
    note: Text | None = None

    @model_validator(mode="after")
    def _model_keys(self):
        given = {k for k in self.model_fields_set if getattr(self, k) is not None}
        if self.model == "pinhole":
            missing = [k for k in PINHOLE_KEYS if getattr(self, k) is None]
            wrong = sorted(given & {*JPL_KEYS, "e", "linearity", "thermal"})
            if missing:
                raise ValueError(f"a pinhole camera needs {missing}")
            if wrong:
                raise ValueError(f"{wrong} are not keys of a pinhole camera (set model: cahvor / cahvore)")
            for k, size in (("cx_px", self.width_px), ("cy_px", self.height_px)):
                v = getattr(self, k)
                if not -0.5 <= v <= size - 0.5:
                    raise ValueError(f"{k} {v} is outside the {size}-px image; expected -0.5 <= {k} <= {size - 0.5}")
        else:
            need = list(JPL_KEYS) + (["e", "linearity"] if self.model == "cahvore" else [])
            missing = [k for k in need if getattr(self, k) is None]
            wrong = sorted(given & {*PINHOLE_KEYS, "distortion"})
            if self.model == "cahvor":
                wrong += sorted(given & {"e", "linearity"})
            if missing:
                raise ValueError(f"a {self.model} camera needs {missing}")
            if wrong:
                raise ValueError(f"{wrong} are not keys of a {self.model} camera")
            for k in ("a", "o"):
                n = float(np.linalg.norm(getattr(self, k)))
                if abs(n - 1.0) > 1e-3:
                    raise ValueError(f"{k} has norm {n:.6g}; expected a unit vector")
            a, h, v = (np.array(getattr(self, k)) for k in ("a", "h_px", "v_px"))
            if np.linalg.norm(np.cross(a, h)) <= 0 or np.linalg.norm(np.cross(a, v)) <= 0:
                raise ValueError("h_px and v_px must not be parallel to a (hs, vs > 0)")
        return self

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


class MastSpec(_Strict):
    """Which revolute joints are the mast's pan (``yaw_deg``) and tilt (``pitch_deg``), and the aiming camera."""

    pan_joint: Name = "yaw"
    tilt_joint: Name = "pitch"
    aim_camera: Name | None = None
    note: Text | None = None


class BodySpec(_Strict):
    """The rover body as a box in the rover frame (m): a target inside it is refused (check ``rover_body``).

    ``min_m``/``max_m`` are the (X, Y, Z) corners: X up, Y right, Z forward.  The
    box is the solid chassis (deck, wheels, deployed solar panels), not the
    mast; a rover config without ``body`` has no such check.
    """

    min_m: Vec3Part
    max_m: Vec3Part
    note: Text | None = None

    @model_validator(mode="after")
    def _ordered(self):
        for k, (lo, hi) in enumerate(zip(self.min_m, self.max_m)):
            if not lo < hi:
                raise ValueError(f"body box axis {'XYZ'[k]}: min_m {lo} >= max_m {hi}; expected min < max")
        return self

    def contains(self, p_rover) -> bool:
        """Whether the rover-frame point ``p_rover`` (m) is inside the box (boundary included)."""
        p = np.asarray(p_rover, float)
        return bool(np.all(p >= np.array(self.min_m)) and np.all(p <= np.array(self.max_m)))


class CalibratedParam(_Strict):
    """One fitted survey parameter: the config entry (``frames.<frame>.<key>[index]``), its value and 1σ.

    ``value`` is the value the config's frame holds (checked at load); ``prior`` and ``prior_sigma``
    what the fit started from.  Unit: deg for ``rpy_deg`` and ``zero_offset_deg``, m for ``xyz_m``.
    """

    frame: Name
    key: Literal["xyz_m", "rpy_deg", "zero_offset_deg"]
    index: Annotated[int, Field(ge=0, le=2)] = 0
    group: Text = ""
    value: Finite
    sigma: Annotated[float, Field(ge=0, allow_inf_nan=False)]
    prior: Finite
    prior_sigma: Annotated[float, Field(gt=0, allow_inf_nan=False)]

    @property
    def name(self) -> str:
        if self.key == "zero_offset_deg":
            return f"frames.{self.frame}.joint.zero_offset_deg"
        return f"frames.{self.frame}.{self.key}[{self.index}]"


class HeldParam(_Strict):
    """A candidate parameter the observations could not see: held at its prior value (SPEC §13)."""

    frame: Name
    key: Literal["xyz_m", "rpy_deg", "zero_offset_deg"]
    index: Annotated[int, Field(ge=0, le=2)] = 0
    group: Text = ""
    prior_sigma: Annotated[float, Field(gt=0, allow_inf_nan=False)]
    reason: Text


class CalibrationSpec(_Strict):
    """What ``mastaim calibrate`` fitted (SPEC §13): parameters with their covariance, and the provenance.

    ``covariance`` (n x n, in the parameters' units: deg², m², deg·m) is what the per-command 3σ
    propagates; ``control_sigma_deg`` is the mast's control error (1σ per axis) to add to it in place of
    the flat joint error of an uncalibrated config (None: the settings' ``errors.control_sigma_deg``).
    """

    method: Text
    date_utc: Text
    based_on: Text  # the config the fit started from (name, file, sha256)
    workspaces: list[Text]
    frames: list[Text] = []  # the returned-frames folders, one per workspace
    n_observations: Annotated[int, Field(ge=1)]
    parameters: list[CalibratedParam]
    held: list[HeldParam] = []
    covariance: list[list[Finite]]
    singular_values: list[Finite] = []
    control_sigma_deg: JointSigmaDeg | None = None  # a command sheet states it as its joint_sigma_deg
    residuals_px: dict[Text, Finite] = {}
    observations: list[dict] = []
    note: Text | None = None

    @model_validator(mode="after")
    def _covariance(self):
        n = len(self.parameters)
        C = np.array(self.covariance, dtype=float) if self.covariance else np.zeros((0, 0))
        if C.shape != (n, n):
            raise ValueError(f"covariance is {C.shape[0]}x{C.shape[1] if C.ndim == 2 else '?'}; expected {n}x{n} "
                             "(one row and column per fitted parameter)")
        if n:
            scale = max(float(np.abs(C).max()), 1e-300)
            if not np.allclose(C, C.T, rtol=1e-6, atol=1e-9 * scale):
                raise ValueError("covariance is not symmetric")
            ev = np.linalg.eigvalsh(0.5 * (C + C.T))
            if ev.min() < -1e-9 * scale:
                raise ValueError(f"covariance is not positive semi-definite (eigenvalue {ev.min():.3g})")
        names = [p.name for p in self.parameters] + [
            CalibratedParam(frame=h.frame, key=h.key, index=h.index, value=0, sigma=0, prior=0, prior_sigma=1).name
            for h in self.held]
        dup = sorted({x for x in names if names.count(x) > 1})
        if dup:
            raise ValueError(f"parameters listed twice: {dup}")
        return self

    @property
    def covariance_array(self) -> np.ndarray:
        return np.array(self.covariance, dtype=float).reshape(len(self.parameters), len(self.parameters))


class RoverConfig(_Strict):
    """A whole rover: its kinematic tree, its cameras and (optionally) its body box."""

    name: Id
    description: Text | None = None
    frames: dict[Name, FrameSpec]
    cameras: dict[Name, CameraSpec]
    mast: MastSpec = MastSpec()
    body: BodySpec | None = None
    provenance: dict | None = None
    calibration: CalibrationSpec | None = None

    @property
    def aim_camera(self) -> str | None:
        """The camera the mast is aimed with: ``mast.aim_camera``, else ``mscam`` when there is one."""
        if self.mast.aim_camera is not None:
            return self.mast.aim_camera
        return "mscam" if "mscam" in self.cameras else None


ALL_FIELDS = set()
for _m in (JointSpec, FrameSpec, RoiSpec, CameraSpec, RoverConfig, ThermalSpec, MastSpec, BodySpec, CalibrationSpec,
           CalibratedParam, HeldParam):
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
    pan, tilt = cfg.mast.pan_joint, cfg.mast.tilt_joint
    if pan == tilt:
        raise BadInput(f"pan and tilt are the same joint {pan!r}", file=file, field="mast.tilt_joint")
    for role, jn in (("pan_joint", pan), ("tilt_joint", tilt)):
        if jn not in names:
            raise BadInput(f"no frame carries the revolute joint {jn!r} (the mast's {role.split('_')[0]}; joints: {sorted(names)})",
                           file=file, field=f"mast.{role}")
    extra = set(names) - {pan, tilt}
    if extra:
        raise BadInput(
            f"only the joints {pan!r} and {tilt!r} are commandable; also found {sorted(extra)}",
            file=file,
            field="frames",
        )

    def ancestors(f: str) -> list[str]:
        out = []
        while f != ROOT_FRAME:
            out.append(f)
            f = frames[f].parent
        return out

    pan_frame, tilt_frame = names[pan], names[tilt]
    if pan_frame not in ancestors(tilt_frame):
        raise BadInput(f"the tilt joint's frame {tilt_frame!r} must descend from the pan joint's frame {pan_frame!r}",
                       file=file, field=f"frames.{tilt_frame}.parent")
    for cname, cam in cfg.cameras.items():
        if cam.frame not in frames:
            raise BadInput(f"frame {cam.frame!r} is not a frame of this rover", file=file, field=f"cameras.{cname}.frame")
    aim = cfg.aim_camera
    if aim is not None:
        if aim not in cfg.cameras:
            raise BadInput(f"aim camera {aim!r} is not a camera of this rover (has {sorted(cfg.cameras)})", file=file,
                           field="mast.aim_camera")
        cf = cfg.cameras[aim].frame
        if tilt_frame not in ancestors(cf):
            raise BadInput(f"{cf} must descend from {tilt_frame}, which must descend from {pan_frame}", file=file,
                           field=f"frames.{cf}.parent")
        if cfg.cameras[aim].roi is None:
            raise BadInput("the aim camera needs an roi: {window_px, block_windows}", file=file, field=f"cameras.{aim}.roi")
    if cfg.calibration is not None:
        check_calibration(cfg, file)


def check_calibration(cfg: RoverConfig, file: str) -> None:
    """Every fitted or held parameter names an entry of this config; fitted values are the config's own."""
    cal = cfg.calibration
    for section, items in (("parameters", cal.parameters), ("held", cal.held)):
        for k, p in enumerate(items):
            at = f"calibration.{section}[{k}]"
            spec = cfg.frames.get(p.frame)
            if spec is None:
                raise BadInput(f"frame {p.frame!r} is not a frame of this rover", file=file, field=f"{at}.frame")
            if p.key == "zero_offset_deg" and (spec.joint is None or spec.joint.name is None):
                raise BadInput(f"frame {p.frame!r} carries no revolute joint, so it has no zero_offset_deg", file=file,
                               field=f"{at}.key")
            if section == "parameters":
                have = spec.joint.zero_offset_deg if p.key == "zero_offset_deg" else getattr(spec, p.key)[p.index]
                if abs(have - p.value) > 1e-9 * max(1.0, abs(have)):
                    raise BadInput(f"value {p.value!r} is not the config's {p.name} = {have!r}: the covariance belongs "
                                   "to the fitted geometry (edit neither without the other)", file=file, field=f"{at}.value")


def resolve_rover_path(name_or_path: str | Path, field: str = "--rover") -> Path:
    """A rover by file path, or by name under ``configs/rovers/`` (``zhurong-nominal``)."""
    p = Path(name_or_path)
    if p.suffix in (".yaml", ".yml") or p.exists():
        return p
    if not re.match(ID_PATTERN, str(name_or_path)):
        raise BadInput(f"{str(name_or_path)[:80]!r} is neither a YAML file nor a rover config name (letters, digits, "
                       "_ - .) under configs/rovers/", field=field)
    return CONFIG_DIR / f"{name_or_path}.yaml"


def load_rover_config(name_or_path: str | Path) -> tuple[RoverConfig, Path, str]:
    """Load and validate a rover config; returns (config, path, sha256 of the file bytes)."""
    path = resolve_rover_path(name_or_path)
    cfg, digest = load_model(path, RoverConfig)
    check_tree(cfg, str(path))
    return cfg, path, digest


def validate_rover_dict(raw: dict, file: str | Path | None = None) -> RoverConfig:
    """A rover config from plain data (e.g. a perturbed copy), through the same strict validation and tree checks."""
    from pipeline.files.strict_io import validate_model

    cfg = validate_model(raw, RoverConfig, file, model_fields=ALL_FIELDS)
    check_tree(cfg, str(file) if file is not None else "<rover config>")
    return cfg
