"""The station archive (SPEC §8, input contract): reading and validating it.

```
<station>/
  station.yaml   id, sol, site frame, rover pose with 1-sigma, rover config name, timestamps,
                 optional location: the site-frame origin's planetocentric latitude/east longitude (IAU Mars 2015),
                 optional estimated: which mast angles / rover pose values are estimated (not measured), and how
  navcam/        NNN_left.png, NNN_right.png (8 or 16 bit grey)
  navcam.yaml    per pair: id, mast yaw_deg/pitch_deg at capture, exposure
  targets.yaml   optional: targets picked at this station
  truth/         synthetic stations only; never read by the planning path
```
Every problem raises :class:`BadInput` naming the file and the field.
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from functools import cached_property
from pathlib import Path
from typing import TYPE_CHECKING, Annotated, Literal

import cv2
import numpy as np
from pydantic import BaseModel, ConfigDict, Field, StringConstraints, field_validator, model_validator

from pipeline.errors import BadInput
from pipeline.files.hashing import file_sha256
from pipeline.files.strict_io import load_model
from pipeline.inputs.config_dir import CONFIG_DIR
from pipeline.inputs.physical import ID_PATTERN, AngleDeg, ExposureMs, Id, Label, Name, Sol, Stamp, Text
from pipeline.inputs.targets import RoverPose, Target, TargetsFile, load_targets

if TYPE_CHECKING:
    from pipeline.rover.model import RoverModel


class _Strict(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)


class AreographicLocation(_Strict):
    """Where the site-frame origin lies on Mars: planetocentric latitude (deg, north positive) and east
    longitude (deg, -180..360) in the IAU Mars 2015 frame (the GeoTIFFs' CRS is then placed on Mars)."""

    latitude_deg: Annotated[float, Field(ge=-90.0, le=90.0, allow_inf_nan=False, description="-90..90 deg")]
    longitude_deg: Annotated[float, Field(ge=-180.0, le=360.0, allow_inf_nan=False, description="-180..360 deg east")]


MastAngle = Literal["yaw_deg", "pitch_deg"]
PoseValue = Literal["position_ned_m", "heading_deg", "pitch_deg", "roll_deg"]


def _unique(v: list, what: str) -> list:
    dup = sorted({str(x) for x in v if v.count(x) > 1})
    if dup:
        raise ValueError(f"{what} {dup} listed twice")
    return v


class EstimatedPairAngles(_Strict):
    """The mast angles of one navcam pair (navcam.yaml's ``yaw_deg``/``pitch_deg``) that are estimated."""

    pair: Id
    angles: Annotated[list[MastAngle], Field(min_length=1)]

    @field_validator("angles")
    @classmethod
    def _once(cls, v):
        return _unique(v, "angles")


class Estimated(_Strict):
    """What of the station is estimated rather than measured (no label, no telemetry), and by what method.

    ``mast_angles``: per navcam pair, which of its capture angles; ``rover_pose``: which values of
    ``rover_pose`` (an assumed value, e.g. pitch 0 when it cannot be told, is listed too; ``method`` says so).
    A station.yaml without ``estimated`` has nothing estimated.
    """

    method: Annotated[str, StringConstraints(min_length=1, max_length=2000)]
    mast_angles: list[EstimatedPairAngles] = []
    rover_pose: list[PoseValue] = []

    @field_validator("rover_pose")
    @classmethod
    def _once(cls, v):
        return _unique(v, "rover_pose values")

    @model_validator(mode="after")
    def _something(self):
        if not self.mast_angles and not self.rover_pose:
            raise ValueError("estimated names nothing: list mast_angles and/or rover_pose values (or leave it out)")
        _unique([a.pair for a in self.mast_angles], "pairs")
        return self

    def pair_angles(self, pair_id: str) -> list[str]:
        """The estimated mast angles of navcam pair ``pair_id`` ([] when they were measured)."""
        return next((list(a.angles) for a in self.mast_angles if a.pair == pair_id), [])

    def describe(self) -> str:
        """One line: what is estimated and how (for products that carry the station's angles)."""
        what = [f"navcam pair {a.pair} {'/'.join(a.angles)}" for a in self.mast_angles]
        if self.rover_pose:
            what.append("rover pose " + "/".join(self.rover_pose))
        return f"estimated: {', '.join(what)} ({self.method})"


class StationInfo(_Strict):
    id: Id
    sol: Sol
    site_frame: Label
    rover_config: Annotated[str, StringConstraints(min_length=1, max_length=255)]
    rover_pose: RoverPose
    start_utc: Stamp | None = None
    end_utc: Stamp | None = None
    location: AreographicLocation | None = None
    note: Text | None = None
    estimated: Estimated | None = None  # None: every angle and pose value is measured


class NavcamPair(_Strict):
    id: Id
    yaw_deg: AngleDeg
    pitch_deg: AngleDeg
    exposure_ms: ExposureMs = 10.0

    @field_validator("id")
    @classmethod
    def _nnn(cls, v: str):
        if not v.isdigit() or len(v) != 3:
            raise ValueError(f"pair id {v!r} is not three digits (NNN)")
        return v


class NavcamIndex(_Strict):
    camera_left: Name = "navcam_left"
    camera_right: Name = "navcam_right"
    pairs: list[NavcamPair]


PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"


def png_header(path: Path) -> tuple[int, int, int, int] | None:
    """(width, height, bit_depth, colour_type) from a PNG's IHDR chunk, or None if it is not a PNG."""
    try:
        with open(path, "rb") as fh:
            head = fh.read(33)
    except OSError:
        return None
    if len(head) < 33 or head[:8] != PNG_SIGNATURE or head[12:16] != b"IHDR":
        return None
    w = int.from_bytes(head[16:20], "big")
    h = int.from_bytes(head[20:24], "big")
    return w, h, head[24], head[25]


@dataclass
class Station:
    """A station archive on disk; images are read and checked on demand."""

    root: Path
    info: StationInfo
    navcam: NavcamIndex

    @classmethod
    def open(cls, root: str | Path) -> "Station":
        root = Path(root)
        if not root.exists():
            raise BadInput("station folder not found", file=str(root))
        if not root.is_dir():
            raise BadInput("is a file; a station archive is a folder", file=str(root))
        info = load_model(root / "station.yaml", StationInfo).model
        nav = load_model(root / "navcam.yaml", NavcamIndex).model
        ids = [p.id for p in nav.pairs]
        dup = sorted({i for i in ids if ids.count(i) > 1})
        if dup:
            raise BadInput(f"duplicate pair ids {dup}", file=str(root / "navcam.yaml"), field="pairs")
        if not nav.pairs:
            raise BadInput("no navcam pairs", file=str(root / "navcam.yaml"), field="pairs")
        for i, a in enumerate(info.estimated.mast_angles if info.estimated else []):
            if a.pair not in ids:
                raise BadInput(f"pair {a.pair!r} is not a pair of navcam.yaml (it has {', '.join(ids)})",
                               file=str(root / "station.yaml"), field=f"estimated.mast_angles[{i}].pair")
        st = cls(root, info, nav)
        for p in nav.pairs:
            for side in ("left", "right"):
                f = st.image_path(p.id, side)
                if not f.exists():
                    raise BadInput(f"pair {p.id} is listed but its {side} image is missing",
                                   file=str(f), field=f"pairs[{p.id}].{side}")
                if not f.is_file():
                    raise BadInput(f"the {side} image of pair {p.id} is not a regular file", file=str(f),
                                   field=f"pairs[{p.id}].{side}")
        return st

    def rover_ref(self) -> str | Path:
        """The rover config this station names (``rover_config`` of station.yaml).

        A ``.yaml``/``.yml`` path is resolved against the station folder and must
        stay inside it (symlinks included); anything else is a config name under
        ``configs/rovers/``.  Never resolved against the current directory.
        """
        name = self.info.rover_config
        where = dict(file=str(self.root / "station.yaml"), field="rover_config")
        if Path(name).suffix in (".yaml", ".yml"):
            local = (self.root / name).resolve()
            if not local.is_relative_to(self.root.resolve()):
                raise BadInput(f"{name!r} points outside the station archive; give a config name under configs/rovers/ "
                               "or a file inside the archive", **where)
            if not local.is_file():
                raise BadInput(f"{name!r}: no such file in the station archive", **where)
            return local
        if not re.match(ID_PATTERN, name):
            raise BadInput(f"{name[:80]!r} is neither a config name under configs/rovers/ nor a .yaml file of the archive",
                           **where)
        if not (CONFIG_DIR / f"{name}.yaml").is_file():
            known = ", ".join(sorted(p.stem for p in CONFIG_DIR.glob("*.yaml")))
            raise BadInput(f"no rover config {name!r} under configs/rovers/ (has {known}); or give a .yaml file inside "
                           "the archive", **where)
        return name

    @property
    def id(self) -> str:
        return self.info.id

    def image_path(self, pair_id: str, side: str) -> Path:
        return self.root / "navcam" / f"{pair_id}_{side}.png"

    def pair(self, pair_id: str) -> NavcamPair:
        for p in self.navcam.pairs:
            if p.id == pair_id:
                return p
        raise BadInput(f"no pair {pair_id!r} (has {[p.id for p in self.navcam.pairs]})", file=str(self.root / "navcam.yaml"),
                       field="pairs")

    def has_pair(self, pair_id: str) -> bool:
        return any(p.id == pair_id for p in self.navcam.pairs)

    def check_image(self, pair_id: str, side: str, expect_shape: tuple[int, int]) -> None:
        """Check a navcam PNG from its header: a grey 8/16-bit PNG of the camera's size (H, W)."""
        f = self.image_path(pair_id, side)
        field = f"pairs[{pair_id}].{side}"
        hdr = png_header(f)
        if hdr is None:
            raise BadInput("not a readable PNG image", file=str(f), field=field)
        w, h, depth, ctype = hdr
        if ctype != 0 or depth not in (8, 16):
            raise BadInput(f"expected an 8- or 16-bit grey PNG, got colour type {ctype}, bit depth {depth}",
                           file=str(f), field=field)
        if (h, w) != tuple(expect_shape):
            raise BadInput(f"image is {w}x{h} px, the camera is {expect_shape[1]}x{expect_shape[0]} px", file=str(f),
                           field=field)

    def read_image(self, pair_id: str, side: str, expect_shape: tuple[int, int] | None = None,
                   raw: bool = False) -> np.ndarray:
        """Grey image as float32 in [0, 1] (``raw``: as stored, uint8/uint16); checks readability, channels, size."""
        f = self.image_path(pair_id, side)
        img = cv2.imread(str(f), cv2.IMREAD_UNCHANGED)
        if img is None:
            raise BadInput("not a readable PNG image", file=str(f), field=f"pairs[{pair_id}].{side}")
        if img.ndim != 2:
            raise BadInput(f"expected a single-channel grey image, got shape {img.shape}", file=str(f),
                           field=f"pairs[{pair_id}].{side}")
        if img.dtype not in (np.uint8, np.uint16):
            raise BadInput(f"expected 8- or 16-bit pixels, got {img.dtype}", file=str(f), field=f"pairs[{pair_id}].{side}")
        if expect_shape is not None and img.shape != tuple(expect_shape):
            raise BadInput(f"image is {img.shape[1]}x{img.shape[0]} px, the camera is {expect_shape[1]}x{expect_shape[0]} px",
                           file=str(f), field=f"pairs[{pair_id}].{side}")
        if raw:
            return img
        scale = 255.0 if img.dtype == np.uint8 else 65535.0
        return img.astype(np.float32) / scale

    @cached_property
    def targets(self) -> TargetsFile | None:
        f = self.root / "targets.yaml"
        return load_targets(f)[0] if f.exists() or f.is_symlink() else None

    def T_site_rover(self) -> np.ndarray:
        return self.info.rover_pose.T_site_rover()

    def input_hashes(self) -> list[dict]:
        """sha256 of every planning input file of the archive (never truth/)."""
        files = [self.root / "station.yaml", self.root / "navcam.yaml"]
        if (self.root / "targets.yaml").exists():
            files.append(self.root / "targets.yaml")
        for p in self.navcam.pairs:
            files += [self.image_path(p.id, "left"), self.image_path(p.id, "right")]
        return [{"role": f"station:{f.relative_to(self.root)}", "path": str(f), "sha256": file_sha256(f)} for f in files]


#: Navcam angles at capture may sit this far outside the joint limits (deg): encoder readings at a hard stop.
LIMIT_SLACK_DEG = 1.0
#: Shortest stereo baseline (m) the terrain stages accept (Zhurong's NaTeCams: 0.27 m).
MIN_BASELINE_M = 0.01


def check_navcam(station: Station, model: "RoverModel") -> None:
    """navcam.yaml against the rover: its cameras exist, its angles are inside the joint limits, images fit."""
    nav_file = str(station.root / "navcam.yaml")
    for side, cam_name in (("camera_left", station.navcam.camera_left), ("camera_right", station.navcam.camera_right)):
        if cam_name not in model.config.cameras:
            raise BadInput(f"camera {cam_name!r} is not a camera of rover {model.name!r} "
                           f"(it has {', '.join(model.config.cameras)})", file=nav_file, field=side)
    if station.navcam.camera_left == station.navcam.camera_right:
        raise BadInput(f"camera_left and camera_right are both {station.navcam.camera_left!r}; a stereo pair needs two "
                       "cameras", file=nav_file, field="camera_right")
    left, right = model.camera(station.navcam.camera_left), model.camera(station.navcam.camera_right)
    baseline = float(np.linalg.norm(model.T(left.frame, right.frame)[:3, 3]))
    if not baseline > MIN_BASELINE_M:
        raise BadInput(f"the navcams {station.navcam.camera_left!r} and {station.navcam.camera_right!r} are "
                       f"{baseline:.3g} m apart; a stereo pair needs a baseline > {MIN_BASELINE_M} m",
                       file=str(model.path) if model.path else None, field=f"frames.{right.frame}.xyz_m")
    limits = {"yaw_deg": model.limits_deg("yaw"), "pitch_deg": model.limits_deg("pitch")}
    for i, p in enumerate(station.navcam.pairs):
        for key, (lo, hi) in limits.items():
            v = getattr(p, key)
            if not lo - LIMIT_SLACK_DEG <= v <= hi + LIMIT_SLACK_DEG:
                raise BadInput(f"{v} is outside the joint limits [{lo}, {hi}] deg of rover {model.name!r}",
                               file=nav_file, field=f"pairs[{i}] (id {p.id!r}).{key}")
    cam_l, cam_r = model.camera(station.navcam.camera_left), model.camera(station.navcam.camera_right)
    for p in station.navcam.pairs:
        for side, cam in (("left", cam_l), ("right", cam_r)):
            station.check_image(p.id, side, (cam.height_px, cam.width_px))


def check_targets(targets: list[Target], file: str | Path | None, model: "RoverModel",
                  station: Station | None = None) -> None:
    """Targets against the rover and the station: ROI blocks fit the aim camera's window grid, navcam picks
    name a pair of the station and a pixel of its left image (without a station they are refused later, by
    the pick check).  Errors name the file, the target and the field (the option for command-line targets)."""
    src = str(file) if file is not None else None
    for i, t in enumerate(targets):
        where = f"targets[{i}] (id {t.id!r})"

        def fld(key: str) -> str:  # the key path in a file, the option for a target given on the command line
            return f"{where}.{key}" if file is not None else "--" + key.split(".")[0].replace("_", "-")
        if t.block is not None:
            try:
                model.mscam.grid.block(t.block.rows, t.block.cols, t.block.top_left_window)
            except BadInput as exc:
                raise BadInput(str(exc).split(": ", 1)[-1], file=src, field=fld("block")) from None
        if t.navcam is not None and station is not None:
            if not station.has_pair(t.navcam.pair):
                raise BadInput(f"station {station.id!r} has no navcam pair {t.navcam.pair!r} (it has "
                               f"{', '.join(p.id for p in station.navcam.pairs)})", file=src, field=fld("navcam.pair"))
            cam = model.camera(station.navcam.camera_left)
            for k, size in (("u", cam.width_px), ("v", cam.height_px)):
                v = getattr(t.navcam, k)
                if not -0.5 <= v <= size - 0.5:
                    raise BadInput(f"{v} is outside the {cam.width_px}x{cam.height_px}-px left navcam image",
                                   file=src, field=fld(f"navcam.{k}"))
