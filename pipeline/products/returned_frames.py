"""Returned MSCam frames (SPEC §13): the downlinked ROI windows of each command, as the ground receives them.

A *frames folder* holds one station's returned frames::

    frames.yaml        # schema mastaim.returned_frames/1 (below)
    <target_id>.png    # grey PNG of the camera's full size (8 bit, or 16 bit for deeper cameras) in DN;
                       # pixels outside the downlinked windows are 0 and never read

``frames.yaml``: ``station``, ``camera`` (the aim camera's name), ``bit_depth`` and per frame
``target_id``, ``file``, ``yaw_deg`` / ``pitch_deg`` (the mast angles the frame was taken at, as
an image label states them: they must be the sheet's commanded angles) and ``windows`` (the
downlinked window numbers, 1-64 row-major).  ``mastaim simulate`` writes such a folder for a
synthetic station (``OUT/frames``); ``mastaim calibrate`` reads one per workspace
(default ``WS/frames``).
"""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import cv2
import numpy as np
import yaml
from pydantic import BaseModel, ConfigDict, Field, ValidationError, model_validator

from pipeline.errors import BadInput
from pipeline.files.atomic import atomic_write_bytes, atomic_write_text
from pipeline.files.strict_io import read_data, validation_error_to_bad_input
from pipeline.inputs.station import png_header

SCHEMA = "mastaim.returned_frames/1"
INDEX = "frames.yaml"
Finite = Annotated[float, Field(allow_inf_nan=False)]


class _Strict(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)


class FrameEntry(_Strict):
    """One returned frame: the command it answers (target, angles in degrees) and the windows that came down."""

    target_id: Annotated[str, Field(min_length=1)]
    file: Annotated[str, Field(min_length=1)]
    yaw_deg: Finite
    pitch_deg: Finite
    windows: list[Annotated[int, Field(ge=1, le=4096)]] = Field(min_length=1)
    note: str | None = None

    @model_validator(mode="after")
    def _plain_file(self):
        if Path(self.file).name != self.file:
            raise ValueError(f"file {self.file!r} must be a file name inside the frames folder")
        if len(set(self.windows)) != len(self.windows):
            raise ValueError(f"windows {self.windows} lists a window twice")
        return self


class FramesIndex(_Strict):
    schema_: Annotated[str, Field(alias="schema")] = SCHEMA
    station: str
    camera: str = "mscam"
    bit_depth: Annotated[int, Field(ge=1, le=16)]
    frames: list[FrameEntry] = []

    model_config = ConfigDict(extra="forbid", frozen=True, populate_by_name=True)

    @model_validator(mode="after")
    def _unique(self):
        if self.schema_ != SCHEMA:
            raise ValueError(f"schema {self.schema_!r}; expected {SCHEMA!r}")
        ids = [f.target_id for f in self.frames]
        dup = sorted({i for i in ids if ids.count(i) > 1})
        if dup:
            raise ValueError(f"target ids {dup} have more than one frame")
        return self

    def get(self, target_id: str) -> FrameEntry | None:
        return next((f for f in self.frames if f.target_id == target_id), None)


def load_frames(folder: str | Path) -> FramesIndex:
    """The index of a frames folder (BadInput naming the file and field when it is not one)."""
    folder = Path(folder)
    path = folder / INDEX
    if not path.is_file():
        raise BadInput(f"not a returned-frames folder (no {INDEX}); `mastaim simulate SHEET --station ST --out DIR` "
                       "writes DIR/frames for a synthetic station", file=str(folder))
    raw = read_data(path)[0]
    if not isinstance(raw, dict):
        raise BadInput("expected a mapping at the top level", file=str(path))
    try:
        return FramesIndex.model_validate(raw)
    except ValidationError as exc:
        raise validation_error_to_bad_input(exc, path) from None


def read_frame(folder: str | Path, entry: FrameEntry, shape: tuple[int, int], bit_depth: int) -> np.ndarray:
    """The frame's DN (H, W) as float32; BadInput when missing, unreadable or not ``shape`` / ``bit_depth``."""
    path = Path(folder) / entry.file
    field = f"frames[{entry.target_id}].file"
    if not path.is_file():
        raise BadInput("no such frame file", file=str(path), field=field)
    hdr = png_header(path)
    if hdr is None:
        raise BadInput("not a PNG image", file=str(path), field=field)
    img = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
    if img is None or img.ndim != 2:
        raise BadInput("unreadable, or not a single-channel grey image", file=str(path), field=field)
    if img.shape != tuple(shape):
        raise BadInput(f"image is {img.shape[1]}x{img.shape[0]} px; the camera's frames are {shape[1]}x{shape[0]}",
                       file=str(path), field=field)
    if int(img.max(initial=0)) > 2**bit_depth - 1:
        raise BadInput(f"values up to {int(img.max())} exceed the camera's {bit_depth}-bit range", file=str(path), field=field)
    return img.astype(np.float32)


def write_frames(folder: str | Path, station: str, camera: str, bit_depth: int,
                 frames: list[tuple[FrameEntry, np.ndarray]]) -> Path:
    """Write ``frames`` (entry, full-size DN image) and their index into ``folder``; returns the index path."""
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    dtype = np.uint8 if bit_depth <= 8 else np.uint16
    for e, img in frames:
        ok, buf = cv2.imencode(".png", np.asarray(img).astype(dtype))
        if not ok:
            raise RuntimeError(f"PNG encoding failed for {e.file}")
        atomic_write_bytes(folder / e.file, buf.tobytes())
    idx = FramesIndex(station=station, camera=camera, bit_depth=bit_depth, frames=[e for e, _ in frames])
    path = folder / INDEX
    atomic_write_text(path, yaml.safe_dump(idx.model_dump(mode="json", by_alias=True), sort_keys=False, width=120))
    return path
