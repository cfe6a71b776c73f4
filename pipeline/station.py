"""The station archive (SPEC §8, input contract): reading and validating it.

```
<station>/
  station.yaml   id, sol, site frame, rover pose with 1-sigma, rover config name, timestamps
  navcam/        NNN_left.png, NNN_right.png (8 or 16 bit grey)
  navcam.yaml    per pair: id, mast yaw_deg/pitch_deg at capture, exposure
  targets.yaml   optional: targets picked at this station
  truth/         synthetic stations only; never read by the planning path
```
Every problem raises :class:`BadInput` naming the file and the field.
"""

from __future__ import annotations

import hashlib
from dataclasses import dataclass
from functools import cached_property
from pathlib import Path
from typing import Annotated

import cv2
import numpy as np
from pydantic import BaseModel, ConfigDict, Field, ValidationError, field_validator

from .errors import BadInput
from .targets import RoverPose, TargetsFile, load_targets
from .yaml_io import read_yaml, validation_error_to_bad_input

Finite = Annotated[float, Field(allow_inf_nan=False)]


class _Strict(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)


class StationInfo(_Strict):
    id: str
    sol: Annotated[int, Field(ge=0)]
    site_frame: str
    rover_config: str
    rover_pose: RoverPose
    start_utc: str | None = None
    end_utc: str | None = None
    note: str | None = None


class NavcamPair(_Strict):
    id: str
    yaw_deg: Finite
    pitch_deg: Finite
    exposure_ms: Annotated[float, Field(gt=0, allow_inf_nan=False)] = 10.0

    @field_validator("id")
    @classmethod
    def _nnn(cls, v: str):
        if not v.isdigit() or len(v) != 3:
            raise ValueError(f"pair id {v!r} is not three digits (NNN)")
        return v


class NavcamIndex(_Strict):
    camera_left: str = "navcam_left"
    camera_right: str = "navcam_right"
    pairs: list[NavcamPair]


_FIELDS = set()
for _m in (StationInfo, NavcamPair, NavcamIndex, RoverPose):
    _FIELDS |= set(_m.model_fields)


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


def _sha(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def _validate(model, raw, path: Path):
    if not isinstance(raw, dict):
        raise BadInput("expected a mapping", file=str(path))
    try:
        return model.model_validate(raw)
    except ValidationError as exc:
        raise validation_error_to_bad_input(exc, path, _FIELDS) from None


@dataclass
class Station:
    """A station archive on disk; images are read and checked on demand."""

    root: Path
    info: StationInfo
    navcam: NavcamIndex

    @classmethod
    def open(cls, root: str | Path) -> "Station":
        root = Path(root)
        if not root.is_dir():
            raise BadInput("station folder not found", file=str(root))
        info = _validate(StationInfo, read_yaml(root / "station.yaml"), root / "station.yaml")
        nav = _validate(NavcamIndex, read_yaml(root / "navcam.yaml"), root / "navcam.yaml")
        ids = [p.id for p in nav.pairs]
        dup = sorted({i for i in ids if ids.count(i) > 1})
        if dup:
            raise BadInput(f"duplicate pair ids {dup}", file=str(root / "navcam.yaml"), field="pairs")
        if not nav.pairs:
            raise BadInput("no navcam pairs", file=str(root / "navcam.yaml"), field="pairs")
        st = cls(root, info, nav)
        for p in nav.pairs:
            for side in ("left", "right"):
                f = st.image_path(p.id, side)
                if not f.is_file():
                    raise BadInput(f"pair {p.id} is listed but its {side} image is missing",
                                   file=str(f), field=f"pairs[{p.id}].{side}")
        return st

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
        return load_targets(f)[0] if f.exists() else None

    def T_site_rover(self) -> np.ndarray:
        return self.info.rover_pose.T_site_rover()

    def input_hashes(self) -> list[dict]:
        """sha256 of every planning input file of the archive (never truth/)."""
        files = [self.root / "station.yaml", self.root / "navcam.yaml"]
        if (self.root / "targets.yaml").exists():
            files.append(self.root / "targets.yaml")
        for p in self.navcam.pairs:
            files += [self.image_path(p.id, "left"), self.image_path(p.id, "right")]
        return [{"role": f"station:{f.relative_to(self.root)}", "path": str(f), "sha256": _sha(f)} for f in files]
