"""Typed access to the artifacts of a workspace's stages (OpenSfM's ``dataset.py`` idea).

``save_x(out, value)`` writes artifact x into a stage's staging folder ``out``;
``load_x(ws)`` reads it back from the committed stage of workspace ``ws``;
``x_exists(ws)``.  Nothing else in the program names these files.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from pipeline.errors import BadInput
from pipeline.files.strict_io import read_data
from pipeline.products.keypoints import FRAME, FeatureIndex, FeatureParams, PairKeypoints
from pipeline.products.results import AimResult, DisplacementResult, PickResult
from pipeline.products.sheet_model import Sheet
from pipeline.run.workspace import Workspace
from pipeline.stereo.points import disparity16

ARTIFACT_MAX_BYTES = 64 * 1024 * 1024  # a stage's JSON product (picks, aim, displacement, features index)
PICKS = ("pick", "picks.json")
AIM = ("aim", "aim.json")
DISPLACEMENT = ("displacement", "displacement.json")
SHEET = ("sheet", "sheet.json")
SHEET_TEXT = ("sheet", "sheet.txt")
REPORT = ("report", "report.md")


def _ws(ws) -> Workspace:
    return ws if isinstance(ws, Workspace) else Workspace(ws)


def _path(ws, art: tuple[str, str]) -> Path:
    return _ws(ws).path(*art)


def _exists(ws, art) -> bool:
    w = _ws(ws)
    return w.manifest(art[0]) is not None and w.path(*art).is_file()


def _load_json(ws, art) -> dict:
    if not _exists(ws, art):
        raise BadInput(f"the workspace has no committed {art[0]} stage ({art[1]})", file=str(_ws(ws).root))
    return read_data(_path(ws, art), max_bytes=ARTIFACT_MAX_BYTES)[0]  # the strict loader: an archive is an input


def _save_json(out: Path, name: str, data) -> Path:
    p = Path(out) / name
    p.write_text(json.dumps(data, indent=2, sort_keys=False) + "\n", encoding="utf-8")
    return p


# stereo: per pair the disparity (uint16 sixteenths of a pixel plus one, 0 = invalid) and the rectified
# left image, both raw .npy (fast to write and read), plus the rectification (no remap tables)
def save_disparity(out: Path, pair_id: str, disp: np.ndarray) -> Path:
    d16 = disparity16(disp)
    p = Path(out) / f"disp_{pair_id}.npy"
    np.save(p, d16)
    return p


def load_disparity16(ws, pair_id: str) -> np.ndarray | None:
    """The stored uint16 disparity of a pair (see save_disparity), or None if there is none."""
    p = _ws(ws).path("stereo", f"disp_{pair_id}.npy")
    return np.load(p) if p.exists() else None


def save_rect_left(out: Path, pair_id: str, img: np.ndarray) -> Path:
    p = Path(out) / f"rect_{pair_id}_left.npy"
    np.save(p, img)
    return p


def load_rect_left(ws, pair_id: str) -> np.ndarray:
    return np.load(_ws(ws).path("stereo", f"rect_{pair_id}_left.npy"))


def save_rectification(out: Path, rect) -> Path:
    meta = {"f_px": rect.f_px, "cx_px": rect.cx_px, "cy_px": rect.cy_px, "baseline_m": rect.baseline_m,
            "R1": np.asarray(rect.R1).tolist(), "R2": np.asarray(rect.R2).tolist(), "size": list(rect.size),
            "scale": rect.scale, "origin_left_m": np.asarray(rect.origin_left_m).tolist(),
            "epipolar_rms_px": None if rect.residual is None else rect.residual.rms_px}
    p = Path(out) / "rectification.json"
    p.write_text(json.dumps(meta, indent=2))
    return p


def load_rectification(ws):
    """The rectification the stereo stage recorded (without remap tables)."""
    from pipeline.stereo.rectify import Rectification

    m = _load_json(ws, ("stereo", "rectification.json"))
    return Rectification(np.array(m["R1"]), np.array(m["R2"]), m["f_px"], m["cx_px"], m["cy_px"], m["baseline_m"],
                         None, None, tuple(m["size"]), m["scale"], np.array(m["origin_left_m"]))


# features: per pair an .npz of its keypoints, descriptors and points (pipeline.products.features), and the index
FEATURES = ("features", "features.json")
_FEATURE_ARRAYS = {"keypoints": (np.float64, 4), "descriptors": (np.uint8, 128), "rect_uvd": (np.float64, 3),
                   "p_rover": (np.float64, 3), "sigma_m": (np.float64, None), "range_m": (np.float64, None)}


def save_features(out: Path, params: FeatureParams, image_size: tuple[int, int], pairs: list[PairKeypoints]) -> Path:
    """Each pair's features (``features_<pair>.npz``, uncompressed) and the index ``features.json``."""
    for pk in pairs:
        np.savez(Path(out) / f"features_{pk.pair}.npz", **{k: getattr(pk, k) for k in _FEATURE_ARRAYS})
    index = FeatureIndex(params, (int(image_size[0]), int(image_size[1])), FRAME,
                         {pk.pair: len(pk) for pk in pairs}, {pk.pair: int(pk.valid.sum()) for pk in pairs})
    return _save_json(out, FEATURES[1], index.as_dict())


def features_exist(ws) -> bool:
    return _exists(ws, FEATURES)


def load_features(ws) -> FeatureIndex:
    """The index of a workspace's feature product (its parameters, image size, frame, counts per pair)."""
    m = _load_json(ws, FEATURES)
    f = str(_path(ws, FEATURES))
    try:
        return FeatureIndex(FeatureParams(**m["params"]), tuple(m["image_size"]), m["frame"],
                            {p: int(v["keypoints"]) for p, v in m["pairs"].items()},
                            {p: int(v["with_point"]) for p, v in m["pairs"].items()})
    except (KeyError, TypeError, ValueError, AttributeError) as exc:
        raise BadInput(f"not a feature index ({type(exc).__name__}: {exc})", file=f) from None


def load_pair_features(ws, pair_id: str) -> PairKeypoints:
    """One pair's stored features (see save_features)."""
    p = _ws(ws).path("features", f"features_{pair_id}.npz")
    if not features_exist(ws) or not p.is_file():
        raise BadInput(f"the workspace's feature product has no pair {pair_id!r}", file=str(p))
    with np.load(p, allow_pickle=False) as z:
        arrs = {}
        for k, (dtype, cols) in _FEATURE_ARRAYS.items():
            a = z[k] if k in z.files else None
            n = len(z["keypoints"]) if "keypoints" in z.files else -1
            if a is None or a.dtype != dtype or a.shape != ((n, cols) if cols else (n,)):
                raise BadInput(f"array {k!r} is {None if a is None else (a.dtype, a.shape)}, expected {dtype.__name__} "
                               f"of shape ({n}{', ' + str(cols) if cols else ''})", file=str(p), field=k)
            arrs[k] = a
    return PairKeypoints(pair_id, **arrs)


# pick
def save_picks(out: Path, res: PickResult) -> Path:
    return _save_json(out, PICKS[1], res.model_dump(mode="json"))


def load_picks(ws) -> PickResult:
    return PickResult.model_validate(_load_json(ws, PICKS))


def picks_exist(ws) -> bool:
    return _exists(ws, PICKS)


# aim
def save_aim(out: Path, res: AimResult) -> Path:
    return _save_json(out, AIM[1], res.model_dump(mode="json"))


def load_aim(ws) -> AimResult:
    return AimResult.model_validate(_load_json(ws, AIM))


def aim_exists(ws) -> bool:
    return _exists(ws, AIM)


# displacement (the record of the attempt, passed or not)
def save_displacement(out: Path, res: DisplacementResult) -> Path:
    return _save_json(out, DISPLACEMENT[1], res.as_dict())


def load_displacement(ws) -> DisplacementResult:
    return DisplacementResult.from_dict(_load_json(ws, DISPLACEMENT))


def displacement_exists(ws) -> bool:
    return _exists(ws, DISPLACEMENT)


# sheet
def sheet_path(ws) -> Path:
    return _path(ws, SHEET)


def sheet_exists(ws) -> bool:
    return _exists(ws, SHEET)


def load_sheet(ws) -> Sheet:
    from pipeline.products.sheet import load_sheet as _load

    if not sheet_exists(ws):
        raise BadInput("the workspace has no command sheet (run mastaim run first)", file=str(_ws(ws).root))
    return _load(sheet_path(ws))


# report
def report_path(ws) -> Path:
    return _path(ws, REPORT)


# terrain: the dem stage's GeoTIFFs, by name (``dem``, ``dom``, ``sigma_z``, ``count``, ``filled``, ...)
TERRAIN_TIFS = ("dem", "dom", "sigma_z", "count", "filled")


def terrain_tif_path(ws, name: str) -> Path:
    return _ws(ws).path("dem", f"{name}.tif")


def stage_manifest_path(ws, stage: str) -> Path:
    """Where a committed stage's manifest lies (its mtime says when the stage last changed)."""
    return _ws(ws).stage_dir(stage) / "manifest.json"
