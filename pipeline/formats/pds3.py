"""PDS3 image labels (SPEC §12): camera model, mast articulation, rover pose, times.

Mission conventions read: MSL (``GEOMETRIC_CAMERA_MODEL_PARMS``,
``RSM_ARTICULATION_STATE_PARMS``, ``ROVER_COORD_SYSTEM_PARMS``) and MER
(``GEOMETRIC_CAMERA_MODEL``, ``PMA_ARTICULATION_STATE``,
``ROVER_COORDINATE_SYSTEM``); the mast's device is in ``mast_device`` (RSM or
PMA) and its angles in ``rsm_rad`` either way.  Camera models CAHV, CAHVOR and
CAHVORE; a CAHVORE label without the T/P components (MSL) has no linearity of
its own (see :func:`pipeline.cameras.cahvor.cahvor_from_components`).

Labels are parsed with ``pvl`` (a real ODL parser, never regular expressions)
into a compact :class:`LabelRecord`.  ``pvl`` takes ~0.2 s per label, so
:func:`read_label` caches each record as JSON keyed by the sha256 of the
label's bytes, outside the tracked tree (``$MASTAIM_CACHE`` or
``$XDG_CACHE_HOME/mastaim``, default ``~/.cache/mastaim``): a label is parsed
once, and an edited label is a new key.

Units as in the label: camera-model C in metres, H and V in pixels; RSM angles
in radians (the ``*_rad`` fields); temperatures in degC.  Frames are the
label's own: the camera model is in ``model.reference_frame`` (MSL:
``ROVER_NAV_FRAME`` at ``model.reference_index``), the rover pose maps
ROVER_NAV_FRAME into SITE_FRAME.  Every problem raises :class:`BadInput`
(exit 2) naming the label and the keyword.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from pipeline.errors import BadInput
from pipeline.files.atomic import atomic_write_text

CACHE_VERSION = 2  # 2: mast_device, instrument_host (MER labels); v1 entries lack them
CAMERA_GROUP = "GEOMETRIC_CAMERA_MODEL_PARMS"
RSM_GROUP = "RSM_ARTICULATION_STATE_PARMS"
ROVER_GROUP = "ROVER_COORD_SYSTEM_PARMS"
RSM_FRAME_GROUP = "RSM_COORD_SYSTEM_PARMS"
#: group names per convention, MSL first (the one error messages name), then MER
CAMERA_GROUPS = (CAMERA_GROUP, "GEOMETRIC_CAMERA_MODEL")
MAST_GROUPS = {RSM_GROUP: "RSM", "PMA_ARTICULATION_STATE": "PMA"}
ROVER_GROUPS = (ROVER_GROUP, "ROVER_COORDINATE_SYSTEM")
HEAD_GROUPS = (RSM_FRAME_GROUP, "PMA_COORDINATE_SYSTEM")
MODEL_COMPONENTS = {"CAHV": "CAHV", "CAHVOR": "CAHVOR", "CAHVORE": "CAHVORE"}
RSM_ANGLES = ("AZIMUTH-MEASURED", "ELEVATION-MEASURED", "AZIMUTH-REQUESTED", "ELEVATION-REQUESTED",
              "AZIMUTH-INITIAL", "ELEVATION-INITIAL", "AZIMUTH-FINAL", "ELEVATION-FINAL")


@dataclass(frozen=True)
class CameraModelRecord:
    """A label's camera model: ``kind`` (CAHV/CAHVOR/CAHVORE) and its components in ``reference_frame``."""

    kind: str
    components: dict[str, tuple[float, ...]]  # "C","A","H","V","O","R","E" -> vector; "T"/"P" -> scalar (CAHVORE)
    reference_frame: str
    reference_index: tuple[int, ...]


@dataclass(frozen=True)
class FramePose:
    """``p_reference = R(quaternion_wxyz) @ p_frame + offset_m`` for one coordinate system of a label."""

    frame: str
    reference_frame: str
    offset_m: tuple[float, float, float]
    quaternion_wxyz: tuple[float, float, float, float]

    def T_reference_frame(self) -> np.ndarray:
        from scipy.spatial.transform import Rotation

        w, x, y, z = self.quaternion_wxyz
        T = np.eye(4)
        T[:3, :3] = Rotation.from_quat([x, y, z, w]).as_matrix()
        T[:3, 3] = self.offset_m
        return T


@dataclass(frozen=True)
class LabelRecord:
    """What mastaim reads from one PDS3 image label."""

    path: str
    sha256: str
    product_id: str
    instrument_id: str  # e.g. NAV_LEFT_A
    frame_id: str  # LEFT / RIGHT
    sol: int
    start_time_utc: str
    sclk_start: str
    lmst: str | None
    motion_counter: tuple[int, ...]
    motion_counter_names: tuple[str, ...]
    model: CameraModelRecord
    rsm_rad: dict[str, float]  # AZIMUTH-MEASURED, ... (radians, the label's values)
    rsm_mode: str | None
    rover_pose: FramePose  # ROVER_NAV_FRAME in SITE_FRAME
    rsm_head_pose: FramePose | None  # RSM_HEAD_FRAME in ROVER_NAV_FRAME
    temperatures_degc: dict[str, float]
    lines: int
    line_samples: int
    image_file: str | None
    mast_device: str = "RSM"  # the articulation group the mast angles came from: RSM (MSL) or PMA (MER)
    instrument_host: str = ""  # INSTRUMENT_HOST_ID: MSL, MER1 (Opportunity), MER2 (Spirit)

    @property
    def string(self) -> str:
        """Camera string from the instrument id (``NAV_LEFT_B`` -> ``B``)."""
        return self.instrument_id.rsplit("_", 1)[-1]

    @property
    def ccd_temperature_degc(self) -> float | None:
        """Temperature of this camera's CCD (``B_LEFT_NAV_CCD`` for NAV_LEFT_B), when the label has it."""
        parts = self.instrument_id.split("_")  # NAV, LEFT, B
        if len(parts) != 3:
            return None
        return self.temperatures_degc.get(f"{parts[2]}_{parts[1]}_{parts[0]}_CCD")

    def angle_deg(self, name: str) -> float:
        return float(np.rad2deg(self.rsm_rad[name]))


# ----------------------------------------------------------------- parsing
def _err(path, key, why) -> BadInput:
    return BadInput(why, file=str(path), field=key)


def _num(v, path, key) -> float:
    val = getattr(v, "value", v)  # pvl Quantity
    if isinstance(val, bool) or not isinstance(val, (int, float)):
        raise _err(path, key, f"value {val!r} is not a number")
    val = float(val)
    if not np.isfinite(val):
        raise _err(path, key, f"value {val!r} is not finite")
    return val


def _vec(v, n, path, key) -> tuple[float, ...]:
    if not isinstance(v, (list, tuple)) or len(v) != n:
        raise _err(path, key, f"expected {n} numbers, got {v!r}")
    return tuple(_num(x, path, key) for x in v)


def _group(lab, name, path):
    g = lab.get(name)
    if g is None:
        raise _err(path, name, f"label has no {name} group")
    return g


def _first_group(lab, names, path):
    """(name, group) of the first of ``names`` the label has; BadInput naming them all when none."""
    for n in names:
        if n in lab:
            return n, lab[n]
    alt = " (or " + ", ".join(names[1:]) + ")" if len(names) > 1 else ""
    raise _err(path, names[0], f"label has no {names[0]}{alt} group")


def _key(g, key, path, group):
    if key not in g:
        raise _err(path, f"{group}.{key}", "keyword missing")
    return g[key]


def _pose(g, group, path) -> FramePose:
    return FramePose(
        str(_key(g, "COORDINATE_SYSTEM_NAME", path, group)),
        str(_key(g, "REFERENCE_COORD_SYSTEM_NAME", path, group)),
        _vec(_key(g, "ORIGIN_OFFSET_VECTOR", path, group), 3, path, f"{group}.ORIGIN_OFFSET_VECTOR"),
        _vec(_key(g, "ORIGIN_ROTATION_QUATERNION", path, group), 4, path, f"{group}.ORIGIN_ROTATION_QUATERNION"),
    )


def _camera_model(g, path, grp: str = CAMERA_GROUP) -> CameraModelRecord:
    kind = str(_key(g, "MODEL_TYPE", path, grp))
    if kind not in MODEL_COMPONENTS:
        raise _err(path, f"{grp}.MODEL_TYPE", f"unknown camera model type {kind!r}; expected one of {sorted(MODEL_COMPONENTS)}")
    ids = _key(g, "MODEL_COMPONENT_ID", path, grp)
    ids = [str(i) for i in (ids if isinstance(ids, (list, tuple)) else [ids])]
    comps: dict[str, tuple[float, ...]] = {}
    for i, cid in enumerate(ids, start=1):
        key = f"MODEL_COMPONENT_{i}"
        raw = _key(g, key, path, grp)
        if isinstance(raw, (list, tuple)):
            comps[cid] = _vec(raw, len(raw), path, f"{grp}.{key}")
        else:
            comps[cid] = (_num(raw, path, f"{grp}.{key}"),)
    need = {"CAHV": "CAHV", "CAHVOR": "CAHVOR", "CAHVORE": "CAHVORE"}[kind]
    for c in need:
        if c not in comps:
            raise _err(path, f"{grp}.MODEL_COMPONENT_ID", f"{kind} model has no component {c!r} (has {ids})")
        if len(comps[c]) != 3:
            raise _err(path, f"{grp}.MODEL_COMPONENT_{ids.index(c) + 1}", f"component {c} has {len(comps[c])} values, expected 3")
    if kind == "CAHVORE" and "T" in comps:
        t = comps["T"][0]
        if t not in (1.0, 2.0, 3.0) or (t == 3.0 and "P" not in comps):
            raise _err(path, f"{grp}.MODEL_COMPONENT_{ids.index('T') + 1}",
                       f"CAHVORE type T = {t}: expected 1 (perspective), 2 (fisheye) or 3 (general, with P)")
    idx = g.get("REFERENCE_COORD_SYSTEM_INDEX", ())
    idx = tuple(int(x) for x in (idx if isinstance(idx, (list, tuple)) else [idx]))
    return CameraModelRecord(kind, comps, str(_key(g, "REFERENCE_COORD_SYSTEM_NAME", path, grp)), idx)


def parse_label(path: str | Path, text: str | None = None) -> LabelRecord:
    """Parse one PDS3 label with ``pvl`` (no cache); BadInput on any problem."""
    import pvl

    path = Path(path)
    if text is None:
        try:
            raw = path.read_bytes()
        except OSError as exc:
            raise _err(path, None, f"cannot read label: {exc.strerror}") from None
        text = raw.decode("latin-1")
    # a label ends with an END statement; without it the file was cut short
    tail = text.rstrip().rsplit("\n", 1)[-1].strip()
    if tail != "END":
        raise _err(path, "END", f"label is truncated: it ends with {tail[:40]!r}, expected the END statement")
    try:
        lab = pvl.loads(text)
    except Exception as exc:  # pvl raises LexerError/ParseError, or StopIteration on a cut-off group
        raise _err(path, None, f"not a valid PDS3 label ({type(exc).__name__}: {str(exc)[:80]})") from None
    sha = hashlib.sha256(text.encode("latin-1")).hexdigest()

    cgrp, cg = _first_group(lab, CAMERA_GROUPS, path)
    cam = _camera_model(cg, path, cgrp)
    mgrp, rsm = _first_group(lab, tuple(MAST_GROUPS), path)
    names = [str(n) for n in _key(rsm, "ARTICULATION_DEVICE_ANGLE_NAME", path, mgrp)]
    vals = _key(rsm, "ARTICULATION_DEVICE_ANGLE", path, mgrp)
    if len(vals) != len(names):
        raise _err(path, f"{mgrp}.ARTICULATION_DEVICE_ANGLE", f"{len(vals)} angles for {len(names)} names")
    rsm_rad = {}
    for n, v in zip(names, vals):
        units = getattr(v, "units", "rad")
        if units not in ("rad", None):
            raise _err(path, f"{mgrp}.ARTICULATION_DEVICE_ANGLE", f"angle {n} in {units!r}, expected rad")
        rsm_rad[n] = _num(v, path, f"{mgrp}.ARTICULATION_DEVICE_ANGLE")
    for n in ("AZIMUTH-MEASURED", "ELEVATION-MEASURED"):
        if n not in rsm_rad:
            raise _err(path, f"{mgrp}.ARTICULATION_DEVICE_ANGLE_NAME", f"no {n} angle (has {names})")
    rgrp, rg = _first_group(lab, ROVER_GROUPS, path)
    rover = _pose(rg, rgrp, path)
    hgrp = next((g for g in HEAD_GROUPS if g in lab), None)
    head = _pose(lab[hgrp], hgrp, path) if hgrp else None

    temps: dict[str, float] = {}
    ist = lab.get("INSTRUMENT_STATE_PARMS")
    if ist is not None and "INSTRUMENT_TEMPERATURE" in ist:
        for n, v in zip(ist.get("INSTRUMENT_TEMPERATURE_NAME", []), ist["INSTRUMENT_TEMPERATURE"]):
            temps[str(n)] = _num(v, path, "INSTRUMENT_STATE_PARMS.INSTRUMENT_TEMPERATURE")
    img = lab.get("IMAGE")
    if img is None:
        raise _err(path, "IMAGE", "label has no IMAGE object")
    ptr = lab.get("^IMAGE")
    image_file = str(ptr[0]) if isinstance(ptr, (list, tuple)) else (str(ptr) if isinstance(ptr, str) else None)
    mc = _key(lab, "ROVER_MOTION_COUNTER", path, "")
    mcn = lab.get("ROVER_MOTION_COUNTER_NAME", [])
    start = _key(lab, "START_TIME", path, "")
    return LabelRecord(
        path=str(path),
        sha256=sha,
        product_id=str(_key(lab, "PRODUCT_ID", path, "")),
        instrument_id=str(_key(lab, "INSTRUMENT_ID", path, "")),
        frame_id=str(lab.get("FRAME_ID", "")),
        sol=int(_num(_key(lab, "PLANET_DAY_NUMBER", path, ""), path, "PLANET_DAY_NUMBER")),
        start_time_utc=start.isoformat() if hasattr(start, "isoformat") else str(start),
        sclk_start=str(lab.get("SPACECRAFT_CLOCK_START_COUNT", "")),
        lmst=str(lab["MSL:LOCAL_MEAN_SOLAR_TIME"]) if "MSL:LOCAL_MEAN_SOLAR_TIME" in lab else None,
        motion_counter=tuple(int(x) for x in mc),
        motion_counter_names=tuple(str(x) for x in mcn),
        model=cam,
        rsm_rad=rsm_rad,
        rsm_mode=str(rsm["ARTICULATION_DEVICE_MODE"]) if "ARTICULATION_DEVICE_MODE" in rsm else None,
        rover_pose=rover,
        rsm_head_pose=head,
        temperatures_degc=temps,
        lines=int(_num(_key(img, "LINES", path, "IMAGE"), path, "IMAGE.LINES")),
        line_samples=int(_num(_key(img, "LINE_SAMPLES", path, "IMAGE"), path, "IMAGE.LINE_SAMPLES")),
        image_file=image_file,
        mast_device=MAST_GROUPS[mgrp],
        instrument_host=str(lab.get("INSTRUMENT_HOST_ID", "")),
    )


# ------------------------------------------------------------------- cache
def cache_dir() -> Path:
    """Where parsed labels are cached (outside the tracked tree)."""
    base = os.environ.get("MASTAIM_CACHE")
    if base:
        return Path(base) / "pds3"
    xdg = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
    return Path(xdg) / "mastaim" / "pds3"


def _record_from_json(d: dict) -> LabelRecord:
    m = d["model"]
    d = dict(d)
    d["model"] = CameraModelRecord(m["kind"], {k: tuple(v) for k, v in m["components"].items()}, m["reference_frame"],
                                   tuple(m["reference_index"]))
    d["rover_pose"] = FramePose(**{k: tuple(v) if isinstance(v, list) else v for k, v in d["rover_pose"].items()})
    if d["rsm_head_pose"] is not None:
        d["rsm_head_pose"] = FramePose(**{k: tuple(v) if isinstance(v, list) else v for k, v in d["rsm_head_pose"].items()})
    d["motion_counter"] = tuple(d["motion_counter"])
    d["motion_counter_names"] = tuple(d["motion_counter_names"])
    return LabelRecord(**d)


def read_label(path: str | Path, use_cache: bool = True) -> LabelRecord:
    """A label's record, from the cache when its bytes were parsed before."""
    path = Path(path)
    try:
        raw = path.read_bytes()
    except OSError as exc:
        raise _err(path, None, f"cannot read label: {exc.strerror}") from None
    sha = hashlib.sha256(raw).hexdigest()
    cf = cache_dir() / f"v{CACHE_VERSION}" / sha[:2] / f"{sha}.json"
    if use_cache and cf.is_file():
        try:
            d = json.loads(cf.read_text())
            d["path"] = str(path)
            return _record_from_json(d)
        except (ValueError, KeyError, TypeError):
            pass  # a damaged cache entry is re-parsed
    rec = parse_label(path, raw.decode("latin-1"))
    if use_cache:
        try:
            cf.parent.mkdir(parents=True, exist_ok=True)
            atomic_write_text(cf, json.dumps(dataclasses.asdict(rec)))
        except OSError:
            pass  # a read-only cache only costs time
    return rec


def find_labels(root: str | Path) -> list[Path]:
    """Every ``*.LBL`` under ``root`` (sorted)."""
    root = Path(root)
    if root.is_file():
        return [root]
    if not root.is_dir():
        raise BadInput("label folder not found", file=str(root))
    return sorted(p for p in root.rglob("*") if p.suffix.upper() == ".LBL")


def read_labels(root: str | Path, use_cache: bool = True) -> list[LabelRecord]:
    return [read_label(p, use_cache) for p in find_labels(root)]


# ------------------------------------------------------------------- image data
SAMPLE_TYPES = {"MSB_UNSIGNED_INTEGER": ">u", "UNSIGNED_INTEGER": ">u", "MSB_INTEGER": ">i", "INTEGER": ">i",
                "LSB_UNSIGNED_INTEGER": "<u", "PC_UNSIGNED_INTEGER": "<u", "LSB_INTEGER": "<i", "PC_INTEGER": "<i"}


def read_image_data(label_path: str | Path) -> np.ndarray:
    """The IMAGE object of a PDS3 product (detached ``^IMAGE = ("file", record)`` or attached ``^IMAGE = record``):
    one band of 8- or 16-bit integers, (LINES, LINE_SAMPLES), as stored (signed kept signed); BadInput otherwise."""
    import pvl

    path = Path(label_path)
    try:
        lab = pvl.loads(path.read_bytes().decode("latin-1"))
    except Exception as exc:
        raise _err(path, None, f"not a valid PDS3 label ({type(exc).__name__})") from None
    img = lab.get("IMAGE")
    if img is None:
        raise _err(path, "IMAGE", "label has no IMAGE object")
    ptr = lab.get("^IMAGE")
    rb = int(_num(_key(lab, "RECORD_BYTES", path, ""), path, "RECORD_BYTES"))
    if isinstance(ptr, (list, tuple)) and len(ptr) == 2:
        data_file, rec = path.parent / str(ptr[0]), int(ptr[1])
    elif isinstance(ptr, int):
        data_file, rec = path, int(ptr)
    else:
        raise _err(path, "^IMAGE", f"pointer {ptr!r}: expected (file, record) or a record number")
    bits = int(_num(_key(img, "SAMPLE_BITS", path, "IMAGE"), path, "IMAGE.SAMPLE_BITS"))
    stype = str(_key(img, "SAMPLE_TYPE", path, "IMAGE"))
    bands = int(img.get("BANDS", 1))
    if bits not in (8, 16) or stype not in SAMPLE_TYPES or bands != 1:
        raise _err(path, "IMAGE.SAMPLE_TYPE", f"{bands} band(s) of {bits}-bit {stype}: expected one band of 8- or "
                                              f"16-bit integers ({', '.join(sorted(SAMPLE_TYPES))})")
    if img.get("LINE_PREFIX_BYTES", 0) or img.get("LINE_SUFFIX_BYTES", 0):
        raise _err(path, "IMAGE.LINE_PREFIX_BYTES", "line prefix/suffix bytes are not supported")
    h = int(_num(_key(img, "LINES", path, "IMAGE"), path, "IMAGE.LINES"))
    w = int(_num(_key(img, "LINE_SAMPLES", path, "IMAGE"), path, "IMAGE.LINE_SAMPLES"))
    dt = np.dtype(f"{SAMPLE_TYPES[stype]}{bits // 8}")
    try:
        raw = data_file.read_bytes()
    except OSError as exc:
        raise _err(data_file, None, f"cannot read the image file: {exc.strerror}") from None
    start, n = (rec - 1) * rb, h * w * dt.itemsize
    if len(raw) < start + n:
        raise _err(data_file, "^IMAGE", f"file has {len(raw)} bytes; the {w}x{h} image needs {start + n}")
    return np.frombuffer(raw, dt, count=h * w, offset=start).reshape(h, w)
