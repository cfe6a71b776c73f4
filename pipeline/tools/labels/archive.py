"""``mastaim import-labels``: an index of real frames from PDS3 labels, and station archives of stereo pairs.

For every label under DIR: ``<out>/frames.yaml`` lists the frame (product,
instrument, sol, times, motion counter), its camera model (kind and
components in the label's reference frame), the mast angles (measured and
requested, degrees), the rover pose in the site frame (MSL SITE_FRAME is
north-east-down, ROVER_NAV_FRAME forward-right-down, so the pose is our
``position_ned_m`` + heading/pitch/roll), the CCD temperature and the image
file when there is one.  Frames are grouped into stations by the rover motion
counter (SITE, DRIVE).

Each frame of a camera the rover config has (the MSL Navcams) is checked
against the config's fitted chain at its measured angles
(:func:`pipeline.tools.labels.fit.check_labels`): its ``chain_check`` in
``frames.yaml`` gives the distance (px rms in 256-px summed pixels, mm, deg);
a frame further than ``FAR_FROM_CHAIN_PX`` belongs to no mast pose (taken in a
slew) and is flagged (``ImportResult.flagged``, ``frames.yaml: flagged``) and
kept out of every station archive (a pair with such a frame is listed in
``excluded_pairs`` with the reason).

Where a stereo pair exists (a LEFT and a RIGHT label of one string, exposed
together, both with an image), ``<out>/stations/<id>/`` is a station archive
(SPEC §8) the terrain stages accept: ``station.yaml``, ``navcam.yaml`` (pair
mast angles = the measured azimuth/elevation), 8-bit PNGs, and ``rover.yaml``:
the rover config (``--rover``, default msl-curiosity) with the pair's two
cameras from their labels, fixed below the tilt joint's frame.  With
``camera_model="pinhole"`` (the default) the cameras are OpenCV pinholes fitted
to the label CAHVORs (fit residual in each camera's ``note``), which every
stage reads today; ``"cahvor"`` keeps the labels' models.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field
from pathlib import Path

import cv2
import numpy as np
import yaml

from pipeline.cameras.cahvor import cahvor_from_components, to_opencv
from pipeline.errors import BadInput
from pipeline.files.atomic import atomic_write_bytes, atomic_write_text
from pipeline.files.strict_io import read_data
from pipeline.formats.pds3 import LabelRecord, read_labels
from pipeline.geometry.frames import hpr_deg_from_T_site_rover, rpy_deg_from_matrix
from pipeline.rover.model import RoverModel


@dataclass(frozen=True)
class FrameEntry:
    product_id: str
    label: str
    image: str | None
    instrument_id: str
    eye: str
    sol: int
    start_time_utc: str
    sclk_start: str
    lmst: str | None
    motion_counter: list[int]
    station: str
    size_px: list[int]
    camera_model: dict
    mast_deg: dict
    rover_position_ned_m: list[float]
    rover_heading_pitch_roll_deg: list[float]
    ccd_temperature_degc: float | None


def _image_for(rec: LabelRecord) -> Path | None:
    """The frame's image beside its label: the ^IMAGE file if present, else a JPG of the same product."""
    lab = Path(rec.path)
    cands = []
    if rec.image_file:
        cands.append(lab.parent / rec.image_file)
    stem = lab.stem
    cands += [lab.parent / f"{stem[:-1]}_.jpg", lab.parent / f"{stem}.jpg", lab.parent / f"{stem}.JPG"]
    for c in cands:
        if c.is_file() and c.suffix.lower() in (".jpg", ".png"):
            return c
    return None


def station_id(rec: LabelRecord) -> str:
    names = list(rec.motion_counter_names)
    mc = dict(zip(names, rec.motion_counter)) if names else {}
    site = mc.get("SITE", rec.motion_counter[0])
    drive = mc.get("DRIVE", rec.motion_counter[1] if len(rec.motion_counter) > 1 else 0)
    return f"site{site:04d}_drive{drive:05d}"


def rover_pose(rec: LabelRecord) -> tuple[np.ndarray, np.ndarray]:
    """(position_ned_m, [heading, pitch, roll] deg) of ROVER_NAV_FRAME (= FRD) in SITE_FRAME (NED)."""
    from pipeline.geometry.frames import R_FRD_ROVER, make_T

    T_site_nav = rec.rover_pose.T_reference_frame()
    T_site_rover = T_site_nav @ make_T(R_FRD_ROVER)  # rover axes from FRD
    return hpr_deg_from_T_site_rover(T_site_rover)


def frame_entry(rec: LabelRecord) -> FrameEntry:
    pos, hpr = rover_pose(rec)
    img = _image_for(rec)
    return FrameEntry(
        product_id=rec.product_id, label=rec.path, image=str(img) if img else None, instrument_id=rec.instrument_id,
        eye=rec.frame_id, sol=rec.sol, start_time_utc=rec.start_time_utc, sclk_start=rec.sclk_start, lmst=rec.lmst,
        motion_counter=list(rec.motion_counter), station=station_id(rec), size_px=[rec.line_samples, rec.lines],
        camera_model={"kind": rec.model.kind, "reference_frame": rec.model.reference_frame,
                      **{k: list(v) for k, v in rec.model.components.items()}},
        mast_deg={k.lower().replace("-", "_") + "_deg": float(np.rad2deg(v)) for k, v in rec.rsm_rad.items()},
        rover_position_ned_m=[float(x) for x in pos], rover_heading_pitch_roll_deg=[float(x) for x in hpr],
        ccd_temperature_degc=rec.ccd_temperature_degc)


@dataclass(frozen=True)
class ImportResult:
    n_frames: int
    n_stations: int
    stereo_stations: list[str]
    index: Path
    flagged: list = field(default_factory=list)  # LabelCheck of frames far from the chain (excluded)
    excluded_pairs: list = field(default_factory=list)  # (left product, right product, reason)


def _pairs(recs: list[LabelRecord]) -> list[tuple[LabelRecord, LabelRecord]]:
    """LEFT/RIGHT labels of one string exposed together (same SCLK to 1 s), both with an image."""
    lefts = [r for r in recs if r.frame_id == "LEFT" and _image_for(r)]
    rights = [r for r in recs if r.frame_id == "RIGHT" and _image_for(r)]
    out = []
    for lr in lefts:
        for rr in rights:
            if rr.string == lr.string and abs(float(rr.sclk_start) - float(lr.sclk_start)) < 1.0 \
                    and (rr.lines, rr.line_samples) == (lr.lines, lr.line_samples):
                out.append((lr, rr))
                break
    return out


def _camera_in_tilt(model: RoverModel, rec: LabelRecord, name: str, frame: str, camera_model: str):
    """A label's camera as a config camera on a new frame fixed below the tilt joint (at the label's mast angles)."""
    cam = cahvor_from_components(name, "rover_nav", (rec.line_samples, rec.lines), rec.model.components, rec.model.kind)
    az, el = rec.angle_deg("AZIMUTH-MEASURED"), rec.angle_deg("ELEVATION-MEASURED")
    tilt = model.tilt_frame
    ref = "rover_nav" if "rover_nav" in model.frame_names else "rover"
    T_tilt_ref = model.T(tilt, ref, az, el)
    if camera_model == "pinhole":
        fit, T_nav_opt = to_opencv(cam, frame=frame)
        T = T_tilt_ref @ T_nav_opt
        pc = fit.camera
        spec = {"frame": frame, "width_px": pc.width_px, "height_px": pc.height_px, "fx_px": float(pc.fx_px),
                "fy_px": float(pc.fy_px), "cx_px": float(pc.cx_px), "cy_px": float(pc.cy_px),
                "distortion": [float(x) for x in pc.distortion],
                "note": f"OpenCV fit to the label CAHVOR of {rec.product_id}: {fit.rms_px:.4f} px rms, {fit.max_px:.4f} px max"}
        fr = {"parent": tilt, "xyz_m": [float(x) for x in T[:3, 3]], "rpy_deg": [float(x) for x in rpy_deg_from_matrix(T[:3, :3])]}
        return fr, spec
    c = cam.transformed(T_tilt_ref, tilt)
    spec = {"model": cam.kind, "frame": frame, "width_px": cam.width_px, "height_px": cam.height_px,
            **{k: v for k, v in c.as_dict().items() if k != "model"}, "note": f"label CAHVOR of {rec.product_id}"}
    return {"parent": tilt}, spec


def write_stereo_station(out: Path, sid: str, pairs: list[tuple[LabelRecord, LabelRecord]], rover: str,
                         camera_model: str) -> Path:
    model = RoverModel.load(rover)
    root = out / "stations" / sid
    lr0, rr0 = pairs[0]
    cfg = read_data(model.path)[0]
    cfg["name"] = f"{model.name}-{sid}"
    cfg.pop("provenance", None)
    for side, rec in (("left", lr0), ("right", rr0)):
        fr, spec = _camera_in_tilt(model, rec, f"navcam_{side}", f"navcam_{side}_optical", camera_model)
        cfg["frames"][f"navcam_{side}_optical"] = fr
        cfg["cameras"][f"navcam_{side}"] = spec
    cfg["description"] = (f"{model.name} with the stereo pair of station {sid} from the labels "
                          f"{lr0.product_id} / {rr0.product_id}")
    atomic_write_text(root / "rover.yaml", yaml.safe_dump(cfg, sort_keys=False, width=120))
    pos, hpr = rover_pose(lr0)
    info = {"id": sid, "sol": lr0.sol, "site_frame": f"SITE_FRAME {lr0.motion_counter[0]}",
            "rover_config": str((root / "rover.yaml").resolve()),
            "rover_pose": {"position_ned_m": [float(x) for x in pos], "heading_deg": float(hpr[0]),
                           "pitch_deg": float(hpr[1]), "roll_deg": float(hpr[2])},
            "start_utc": lr0.start_time_utc, "note": f"imported by mastaim import-labels from {Path(lr0.path).parent}"}
    atomic_write_text(root / "station.yaml", yaml.safe_dump(info, sort_keys=False))
    nav = {"camera_left": "navcam_left", "camera_right": "navcam_right", "pairs": []}
    for i, (lr, rr) in enumerate(pairs):
        pid = f"{i:03d}"
        for side, rec in (("left", lr), ("right", rr)):
            img = cv2.imread(str(_image_for(rec)), cv2.IMREAD_GRAYSCALE)
            if img is None:
                raise BadInput("image not readable", file=str(_image_for(rec)))
            ok, buf = cv2.imencode(".png", img)
            atomic_write_bytes(root / "navcam" / f"{pid}_{side}.png", buf.tobytes())
        nav["pairs"].append({"id": pid, "yaw_deg": lr.angle_deg("AZIMUTH-MEASURED"),
                             "pitch_deg": lr.angle_deg("ELEVATION-MEASURED")})
    atomic_write_text(root / "navcam.yaml", yaml.safe_dump(nav, sort_keys=False))
    return root


def import_labels(src: Path, out: Path, rover: str = "msl-curiosity", camera_model: str = "pinhole") -> ImportResult:
    """Index every label under ``src`` into ``out/frames.yaml``; stereo pairs become station archives."""
    if camera_model not in ("pinhole", "cahvor"):
        raise BadInput(f"camera model {camera_model!r}; expected pinhole or cahvor", field="--camera-model")
    from pipeline.tools.labels.fit import FAR_FROM_CHAIN_PX, check_labels

    recs = read_labels(src)
    if not recs:
        raise BadInput("no PDS3 labels (*.LBL) found", file=str(src))
    entries = [frame_entry(r) for r in recs]
    checks = {c.product_id: c for c in check_labels(RoverModel.load(rover), recs)}
    flagged = [c for c in checks.values() if c.excluded]
    stations: dict[str, list[LabelRecord]] = {}
    for r in recs:
        stations.setdefault(station_id(r), []).append(r)
    index = {"schema": "mastaim.frame_index/1", "source": str(src), "n_frames": len(entries),
             "stations": {s: sorted(e.product_id for e in entries if e.station == s) for s in sorted(stations)},
             "chain_check_rule": f"frames more than {FAR_FROM_CHAIN_PX:g} px rms (256-px frame) from the rover "
                                 f"config's fitted chain at their measured angles are flagged and kept out of stations",
             "flagged": [c.as_dict() for c in flagged],
             "frames": [{**asdict(e), "chain_check": checks[e.product_id].as_dict() if e.product_id in checks else None}
                        for e in entries]}
    idx = out / "frames.yaml"
    atomic_write_text(idx, yaml.safe_dump(index, sort_keys=False, width=120))
    stereo, excluded = [], []
    bad = {c.product_id: c for c in flagged}
    for sid, rs in sorted(stations.items()):
        pairs = []
        for lr, rr in _pairs(rs):
            why = [f"{r.product_id}: {bad[r.product_id].reason}" for r in (lr, rr) if r.product_id in bad]
            if why:
                excluded.append((lr.product_id, rr.product_id, "; ".join(why)))
            else:
                pairs.append((lr, rr))
        if pairs:
            write_stereo_station(out, sid, pairs, rover, camera_model)
            stereo.append(sid)
    return ImportResult(len(entries), len(stations), stereo, idx, flagged, excluded)
