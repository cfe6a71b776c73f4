"""Raw-image JSON metadata of the Mars 2020 public raw-image feed (``*-metadata.json``), read strictly.

What is read: the camera model (``camera_model_type`` CAHV/CAHVOR/CAHVORE and
``camera_model_component_list``: ``C;A;H;V[;O;R[;E;T;P]]``, vectors as
``(x,y,z)``), the image size (``dimension`` ``(width,height)``, px), the mast
angles (``mast_az``, ``mast_el``, degrees), ``subframe_rect`` and
``scale_factor``, the instrument and clock.  The model is for the delivered
image (already moved by the subframe and divided by the scale factor: the
right Navcam's 2x-downsampled subframe at column 2545 has its principal point
at x = 17 px and |A x H| = 1476 px, half the full frame's 2958), in the rover
nav frame at the image's site/drive.  The model goes into the same
:class:`pipeline.formats.pds3.CameraModelRecord` as a PDS3 label's.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from pipeline.errors import BadInput
from pipeline.files.strict_io import read_data
from pipeline.formats.pds3 import MODEL_COMPONENTS, CameraModelRecord

IDS = {"CAHV": "CAHV", "CAHVOR": "CAHVOR", "CAHVORE": "CAHVORETP"}


@dataclass(frozen=True)
class RawImageMetadata:
    """One raw image's metadata: its camera model, size (px), mast angles (deg) and identity."""

    path: str
    image_id: str
    instrument: str
    sol: int
    sclk: float
    size_px: tuple[int, int]  # (width, height) of the delivered image
    subframe_rect: tuple[float, float, float, float]  # first column, first row (1-based), width, height on the detector
    scale_factor: int
    mast_az_deg: float | None
    mast_el_deg: float | None
    model: CameraModelRecord


def _pair(text, path, key) -> tuple[float, ...]:
    try:
        return tuple(float(x) for x in str(text).strip().strip("()").split(","))
    except ValueError:
        raise BadInput(f"value {text!r} is not a list of numbers", file=str(path), field=key) from None


def read_raw_metadata(path: str | Path) -> RawImageMetadata:
    """Parse one ``*-metadata.json``; BadInput (exit 2) naming the file and field on any problem."""
    path = Path(path)
    d = read_data(path)[0] if path.suffix.lower() == ".json" else None
    if d is None:
        raise BadInput("expected a *-metadata.json file", file=str(path))
    if not isinstance(d, dict):
        raise BadInput("expected a JSON object", file=str(path))

    def need(key):
        if key not in d:
            raise BadInput("field missing", file=str(path), field=key)
        return d[key]

    kind = str(need("camera_model_type")).upper()
    if kind not in MODEL_COMPONENTS:
        raise BadInput(f"unknown camera model type {kind!r}; expected one of {sorted(MODEL_COMPONENTS)}", file=str(path),
                       field="camera_model_type")
    parts = [p for p in str(need("camera_model_component_list")).split(";") if p.strip()]
    ids = IDS[kind]
    if len(parts) != len(ids):
        raise BadInput(f"{kind} needs {len(ids)} components ({';'.join(ids)}), got {len(parts)}", file=str(path),
                       field="camera_model_component_list")
    comps = {}
    for cid, part in zip(ids, parts):
        v = _pair(part, path, "camera_model_component_list")
        if len(v) != (1 if cid in "TP" else 3) or not np.all(np.isfinite(v)):
            raise BadInput(f"component {cid} = {part!r}: expected {1 if cid in 'TP' else 3} finite numbers",
                           file=str(path), field="camera_model_component_list")
        comps[cid] = v
    if kind == "CAHVORE" and comps["T"][0] not in (1.0, 2.0, 3.0):
        raise BadInput(f"CAHVORE type T = {comps['T'][0]}: expected 1, 2 or 3", file=str(path),
                       field="camera_model_component_list")
    size = _pair(need("dimension"), path, "dimension")
    if len(size) != 2 or min(size) < 1 or any(x != int(x) for x in size):
        raise BadInput(f"dimension {d['dimension']!r}: expected (width,height) in whole pixels", file=str(path),
                       field="dimension")
    sub = tuple(float(x) for x in d.get("subframe_rect", (1, 1, size[0], size[1])))
    model = CameraModelRecord(kind, comps, "ROVER_NAV_FRAME", (int(d.get("site", 0)), int(d.get("drive", 0))))
    az, el = d.get("mast_az"), d.get("mast_el")
    return RawImageMetadata(str(path), str(d.get("imageid", path.stem)), str(d.get("instrument", "")),
                            int(d.get("sol", -1)), float(d.get("sclk", float("nan"))), (int(size[0]), int(size[1])),
                            sub, int(d.get("scale_factor", 1)), None if az is None else float(az),
                            None if el is None else float(el), model)
