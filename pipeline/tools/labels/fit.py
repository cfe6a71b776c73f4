"""A rover config fitted to flight-label camera poses (MSL Navcam + Remote Sensing Mast).

Each label gives the CAHVOR of its frame in ROVER_NAV_FRAME and the mast's
measured azimuth/elevation.  From it:

* the camera's pose ``T_rover_nav_<cam>`` — origin C, axes of the CAHVOR's
  pinhole optical frame (z = A, x along H', y = z x x) — becomes a
  :class:`pipeline.rover.fitting.PoseObservation` of the camera frame in ``rover_nav``
  at the joint angles AZIMUTH-MEASURED / ELEVATION-MEASURED (degrees);
* the CAHVOR expressed in that optical frame is the camera's intrinsic model
  (c_m = 0, a = z); per string the median over the fit labels, and for string B
  a linear model of H and V against the CCD temperature of the label
  (``thermal`` in the config).

:func:`fit_msl` fits the mast geometry with :func:`pipeline.rover.fitting.fit`;
``python -m pipeline.tools.labels.fit LABEL_DIR --out configs/rovers/msl-curiosity.yaml``
writes the config with its provenance.
"""

from __future__ import annotations

import argparse
import datetime as _dt
from dataclasses import dataclass
from pathlib import Path
from typing import Sequence

import numpy as np
import yaml

from pipeline.cameras.cahvor import CahvorCamera, cahvor_from_components
from pipeline.files.strict_io import read_data
from pipeline.formats.pds3 import LabelRecord, read_labels
from pipeline.geometry.frames import make_T
from pipeline.rover.config import RoverConfig
from pipeline.rover.fitting import FitResult, Param, PoseObservation, fit, param_values
from pipeline.rover.model import RoverModel

#: the labels' cameras -> (config camera name, config frame name)
STRINGS = {"NAV_LEFT_A": ("navcam_left_a", "navcam_left_a"), "NAV_LEFT_B": ("navcam_left_b", "navcam_left_b")}
#: the right Navcams: fixed below the tilt joint from their labels through the fitted chain (:func:`fit_right_cameras`)
RIGHT_STRINGS = {"NAV_RIGHT_A": ("navcam_right_a", "navcam_right_a"), "NAV_RIGHT_B": ("navcam_right_b", "navcam_right_b")}
CAMERAS = {**STRINGS, **RIGHT_STRINGS}
SIZE_PX = 256  # the frames' size in this data set (4x4 summed); 1024-px frames scale by 4


def label_camera(rec: LabelRecord, frame: str = "rover_nav") -> CahvorCamera:
    """The label's own camera model, in its reference frame (ROVER_NAV_FRAME -> our ``rover_nav``)."""
    return cahvor_from_components(rec.product_id, frame, (rec.line_samples, rec.lines), rec.model.components,
                                  rec.model.kind)


def label_pose(rec: LabelRecord) -> np.ndarray:
    """``T_rover_nav_cam``: the pose of the CAHVOR's optical frame (at C, z = A, x ~ H') in ROVER_NAV_FRAME."""
    cam = label_camera(rec)
    return make_T(cam.R_frame_optical(), cam.C)


def intrinsic_camera(rec: LabelRecord, name: str, frame: str) -> CahvorCamera:
    """The label's CAHVOR in its own optical frame (C = 0, A = z), scaled to ``SIZE_PX`` frames."""
    cam = label_camera(rec)
    T_opt_nav = np.linalg.inv(label_pose(rec))
    c = cam.transformed(T_opt_nav, frame)
    s = rec.lines // SIZE_PX
    c = c.scaled(s) if s > 1 else c
    return CahvorCamera(name, frame, c.width_px, c.height_px, np.zeros(3), c.A, c.H, c.V, c.O, c.R)


@dataclass(frozen=True)
class StringModel:
    """One camera string's intrinsic CAHVOR in its frame, optionally with a linear thermal model."""

    camera: CahvorCamera
    thermal: dict | None  # ThermalSpec fields
    n_labels: int


def string_model(recs: Sequence[LabelRecord], name: str, frame: str, thermal: bool) -> StringModel:
    """Median intrinsics of a string; with ``thermal``, H and V linear in the CCD temperature (least squares)."""
    cams = [intrinsic_camera(r, name, frame) for r in recs]
    H = np.array([c.H for c in cams])
    V = np.array([c.V for c in cams])
    O = np.median(np.array([c.O for c in cams]), 0)
    R = np.median(np.array([c.R for c in cams]), 0)
    A = np.array([0.0, 0.0, 1.0])
    th = None
    if thermal:
        T = np.array([r.ccd_temperature_degc for r in recs], dtype=float)
        t0 = float(np.round(np.median(T), 1))
        X = np.column_stack([np.ones_like(T), T - t0])
        ch, *_ = np.linalg.lstsq(X, H, rcond=None)
        cv, *_ = np.linalg.lstsq(X, V, rcond=None)
        Hm, Vm = ch[0], cv[0]
        th = {"reference_degc": t0, "dh_px_per_degc": [float(x) for x in ch[1]],
              "dv_px_per_degc": [float(x) for x in cv[1]], "range_degc": [float(T.min()), float(T.max())]}
    else:
        Hm, Vm = np.median(H, 0), np.median(V, 0)
    return StringModel(CahvorCamera(name, frame, SIZE_PX, SIZE_PX, np.zeros(3), A, Hm, Vm, O, R), th, len(recs))


def pose_observations(recs: Sequence[LabelRecord], angles: str = "MEASURED", sigma_m: float = 5e-5,
                      sigma_deg: float = 1e-3) -> list[PoseObservation]:
    """One pose observation per label, at the label's ``AZIMUTH-<angles>`` / ``ELEVATION-<angles>`` (degrees)."""
    out = []
    for r in recs:
        _, frame = CAMERAS[r.instrument_id]
        out.append(PoseObservation(frame, "rover_nav", r.angle_deg(f"AZIMUTH-{angles}"), r.angle_deg(f"ELEVATION-{angles}"),
                                   label_pose(r), sigma_m, sigma_deg, r.product_id))
    return out


def split_by_sol(recs: Sequence[LabelRecord], every: int = 3) -> tuple[list[LabelRecord], list[LabelRecord]]:
    """(fit, validation): per string, every ``every``-th sol (the 2nd of each run of 3) is held back."""
    fit_r, val_r = [], []
    for inst in STRINGS:
        sols = sorted({r.sol for r in recs if r.instrument_id == inst})
        held = set(sols[1::every])
        for r in recs:
            if r.instrument_id == inst:
                (val_r if r.sol in held else fit_r).append(r)
    return fit_r, val_r


# ------------------------------------------------------------ the config
def nominal_config(strings: dict[str, StringModel]) -> dict:
    """The starting tree (before the fit): rover -> rover_nav -> rsm_azimuth -> rsm_elevation -> cameras."""
    frames = {
        "rover_nav": {"parent": "rover", "xyz_m": [0.0, 0.0, 0.0], "rpy_deg": [0.0, -90.0, 0.0]},
        "rsm_azimuth": {"parent": "rover_nav", "xyz_m": [0.8, 0.55, -1.4], "rpy_deg": [0.0, 0.0, 180.0],
                        "joint": {"name": "azimuth", "axis": [0, 0, 1], "limits_deg": [0.0, 360.0], "zero_offset_deg": 0.0}},
        "rsm_elevation": {"parent": "rsm_azimuth", "xyz_m": [0.0, 0.0, -0.5], "rpy_deg": [0.0, -90.0, 0.0],
                          "joint": {"name": "elevation", "axis": [0, 1, 0], "limits_deg": [0.0, 180.0],
                                    "zero_offset_deg": 0.0}},
    }
    cams = {}
    for inst, (cname, fname) in STRINGS.items():
        frames[fname] = {"parent": "rsm_elevation", "xyz_m": [0.1, -0.2 if inst.endswith("A") else -0.2, 0.05],
                         "rpy_deg": [90.0, 0.0, 90.0]}
        sm = strings[inst]
        spec = {"model": "cahvor", "frame": fname, "width_px": SIZE_PX, "height_px": SIZE_PX, **{
            k: v for k, v in sm.camera.as_dict().items() if k != "model"}}
        if sm.thermal:
            spec["thermal"] = sm.thermal
        cams[cname] = spec
    return {"name": "msl-curiosity", "frames": frames, "cameras": cams,
            "mast": {"pan_joint": "azimuth", "tilt_joint": "elevation"}}


def msl_params(model: RoverModel, rot_sigma_deg: float = 3.0, lever_sigma_m: float = 0.5) -> list[Param]:
    """Everything of the mast the labels can inform: lever arms too (there is no ground survey to hold them to)."""
    ps = []
    for f in ("rsm_azimuth", "rsm_elevation", *(fr for _, fr in STRINGS.values())):
        ps += [Param(f, "xyz_m", i, lever_sigma_m, "lever_arms") for i in range(3)]
    ps += [Param("rsm_azimuth", "rpy_deg", i, rot_sigma_deg, "pan_axis") for i in (0, 1)]
    ps += [Param("rsm_elevation", "rpy_deg", i, rot_sigma_deg, "tilt_axis") for i in (0, 2)]
    ps += [Param("rsm_azimuth", "zero_offset_deg", 0, rot_sigma_deg, "zero_offsets"),
           Param("rsm_elevation", "zero_offset_deg", 0, rot_sigma_deg, "zero_offsets")]
    for _, fr in STRINGS.values():
        ps += [Param(fr, "rpy_deg", i, rot_sigma_deg, "camera_rotation") for i in range(3)]
    return ps


#: a label whose camera lies further than this (rms, in 256-px summed pixels, over points 2-20 m along its rays)
#: from where the fitted chain puts it at the label's measured angles belongs to no mast pose (a frame taken during a
#: slew, or a model from another pose): it is excluded from the fit and flagged.  Good labels agree to 0.003-0.1 px.
FAR_FROM_CHAIN_PX = 5.0


@dataclass(frozen=True)
class LabelCheck:
    """One label against a fitted chain at its measured angles: distances, and whether it was excluded and why."""

    product_id: str
    instrument_id: str
    sol: int
    reprojection_rms_px: float  # 256-px summed pixels
    centre_m: float
    pointing_deg: float
    excluded: bool
    reason: str | None

    def as_dict(self) -> dict:
        return {"product_id": self.product_id, "instrument_id": self.instrument_id, "sol": self.sol,
                "reprojection_rms_px": round(self.reprojection_rms_px, 4), "centre_mm": round(self.centre_m * 1e3, 3),
                "pointing_deg": round(self.pointing_deg, 4), "excluded": self.excluded, "reason": self.reason}


def check_labels(model: RoverModel, recs: Sequence[LabelRecord], threshold_px: float = FAR_FROM_CHAIN_PX,
                 thermal: bool = True) -> list[LabelCheck]:
    """Each label's camera against ``model``'s at the label's measured angles (:func:`agreement` of one label);
    labels of cameras the model does not have are skipped.  ``excluded`` where the rms exceeds ``threshold_px``."""
    out = []
    for r in recs:
        cam = CAMERAS.get(r.instrument_id)
        if cam is None or cam[0] not in model.config.cameras:
            continue
        a = agreement(model, [r], thermal=thermal)
        far = not a.reprojection_rms_px <= threshold_px
        why = None
        if far:
            d_az = r.angle_deg("AZIMUTH-FINAL") - r.angle_deg("AZIMUTH-MEASURED") if "AZIMUTH-FINAL" in r.rsm_rad else None
            slew = f"; the mast's final azimuth is {d_az:+.3f} deg from the measured one" if d_az is not None else ""
            why = (f"camera model {a.reprojection_rms_px:.1f} px rms (> {threshold_px:g} px), {a.centre_rms_m * 1e3:.1f} mm, "
                   f"{a.pointing_rms_deg:.2f} deg from the fitted chain at the measured angles: the frame belongs to no "
                   f"mast pose (taken in a slew?){slew}")
        out.append(LabelCheck(r.product_id, r.instrument_id, r.sol, a.reprojection_rms_px, a.centre_rms_m,
                              a.pointing_rms_deg, far, why))
    return out


@dataclass(frozen=True)
class MslFit:
    """:func:`fit_msl`'s result: the config dict, the fit, its labels, and the labels it excluded (with why)."""

    config: dict
    fit: FitResult
    fit_labels: list[LabelRecord]
    validation_labels: list[LabelRecord]
    excluded: list[LabelCheck]


def fit_msl(recs: Sequence[LabelRecord], threshold_px: float = FAR_FROM_CHAIN_PX) -> MslFit:
    """Fit the Curiosity mast to the labels (split by sol).

    Labels further than ``threshold_px`` from the fitted chain (:func:`check_labels`) are excluded and the chain
    refitted without them; they are listed in ``excluded`` and in the config's ``provenance.excluded_frames``.
    """
    fit_r, val_r = split_by_sol(recs)
    d, res = _fit_chain(fit_r, val_r)
    checks = [c for c in check_labels(RoverModel(RoverConfig.model_validate(d)), [*fit_r, *val_r], threshold_px)
              if c.excluded]
    if checks:
        bad = {c.product_id for c in checks}
        fit_r = [r for r in fit_r if r.product_id not in bad]
        val_r = [r for r in val_r if r.product_id not in bad]
        d, res = _fit_chain(fit_r, val_r)
        final = RoverModel(RoverConfig.model_validate(d))
        recs_bad = [r for r in recs if r.product_id in bad]
        first = {c.product_id: c for c in checks}
        checks = [c if c.excluded else  # distances to the refitted chain; excluded by the first fit's check
                  LabelCheck(**{**c.__dict__, "excluded": True, "reason": first[c.product_id].reason})
                  for c in check_labels(final, recs_bad, threshold_px)]
    d["provenance"]["excluded_frames"] = [c.as_dict() for c in checks]
    d["provenance"]["exclusion_rule"] = (f"labels whose camera lies more than {threshold_px:g} px rms (256-px frame, "
                                         "points 2-20 m) from the fitted chain at their measured angles are excluded "
                                         "and the chain refitted (pipeline.tools.labels.fit.check_labels)")
    return MslFit(d, res, fit_r, val_r, checks)


def _fit_chain(fit_r: list[LabelRecord], val_r: list[LabelRecord]) -> tuple[dict, FitResult]:
    """One fit of the chain and the strings' models to ``fit_r`` (validated on ``val_r``): (config dict, fit)."""
    strings = {inst: string_model([r for r in fit_r if r.instrument_id == inst and r.lines == SIZE_PX], *STRINGS[inst],
                                  thermal=inst.endswith("B")) for inst in STRINGS}
    cfg = RoverConfig.model_validate(nominal_config(strings))
    model = RoverModel(cfg)
    # two passes: the nominal start is far (decimetres, degrees); a first pass without a robust loss gets close
    res0 = fit(model, msl_params(model), pose_observations(fit_r), loss="linear")
    model = RoverModel(res0.config)
    res = fit(model, msl_params(model), pose_observations(fit_r), pose_observations(val_r))
    d = nominal_config(strings)
    for p, v in zip(res.params, param_values(res.config, res.params)):
        spec = d["frames"][p.frame]
        if p.key == "zero_offset_deg":
            spec["joint"]["zero_offset_deg"] = float(v)
        else:
            spec[p.key][p.index] = float(v)
    for p in res.held:  # held parameters keep the first pass's value (their prior in the second)
        v = param_values(res0.config, [p])[0]
        spec = d["frames"][p.frame]
        if p.key == "zero_offset_deg":
            spec["joint"]["zero_offset_deg"] = float(v)
        else:
            spec[p.key][p.index] = float(v)
    # string B: its camera centre also moves with the CCD temperature (~5 um/degC along x); regress the fitted
    # chain's centre residual in the camera frame on the temperature
    fitted = RoverModel(RoverConfig.model_validate(d))
    for inst, (cname, frame) in STRINGS.items():
        th = d["cameras"][cname].get("thermal")
        if not th:
            continue
        rs = [r for r in fit_r if r.instrument_id == inst]
        res_c = np.array([fitted.T(frame, "rover_nav", r.angle_deg("AZIMUTH-MEASURED"), r.angle_deg("ELEVATION-MEASURED"))
                          @ np.r_[label_camera(r).C, 1.0] for r in rs])[:, :3]
        T = np.array([r.ccd_temperature_degc for r in rs]) - th["reference_degc"]
        X = np.column_stack([np.ones_like(T), T])
        coef, *_ = np.linalg.lstsq(X, res_c, rcond=None)
        th["dc_m_per_degc"] = [float(x) for x in coef[1]]
        d["cameras"][cname]["c_m"] = [float(x) for x in coef[0]]  # the centre at reference_degc (micrometres)
    d["provenance"] = {
        "fitted_by": "pipeline.tools.labels.fit.fit_msl (pipeline.rover.fitting.fit, soft-L1 robust least squares)",
        "date_utc": _dt.datetime.now(_dt.timezone.utc).strftime("%Y-%m-%dT%H:%M:%SZ"),
        "data_set": "MSL-M-NAVCAM-2-EDR-V1.0 (Maki 2013), labels of ../shared/real/msl_navcam",
        "observations": "camera pose per label (C, A, H' of the label CAHVOR in ROVER_NAV_FRAME) at AZIMUTH-MEASURED/ELEVATION-MEASURED",
        "fit_sols": sorted({r.sol for r in fit_r}),
        "validation_sols": sorted({r.sol for r in val_r}),
        "n_fit_labels": len(fit_r),
        "n_validation_labels": len(val_r),
        "fit": {"after": res.after.as_dict(), "validation_after": res.validation_after.as_dict() if res.validation_after else None},
        "parameters": [{k: v for k, v in row.items() if k != "prior"} for row in res.table()],
        "held_unobservable": [p.name for p in res.held],
        "singular_values": [float(s) for s in res.singular_values],
        "thermal": "string B: H, V linear in the label's CCD temperature (INSTRUMENT_TEMPERATURE B_LEFT_NAV_CCD), "
                   "least squares over the fit labels; the centre's drift (dc_m_per_degc) regressed on the fitted "
                   "chain's centre residuals of the fit labels",
    }
    return d, res


# ------------------------------------------------------- the right Navcams
@dataclass(frozen=True)
class RightCamera:
    """A right Navcam fixed below the tilt joint from its labels: the mount ``T_tilt_cam`` (mean over the labels,
    their spread in ``spread_m`` / ``spread_deg``) and its intrinsic CAHVOR (256-px summed frame)."""

    instrument_id: str
    T_tilt_cam: np.ndarray
    string: StringModel
    labels: tuple[str, ...]
    temperatures_degc: tuple[float | None, ...]
    spread_m: float
    spread_deg: float


def fit_right_cameras(model: RoverModel, recs: Sequence[LabelRecord]) -> dict[str, RightCamera]:
    """Each right string's mount below the fitted chain's tilt frame: the label pose carried through
    ``model.T(tilt, rover_nav)`` at the label's measured angles, averaged over its labels (rotation mean)."""
    from scipy.spatial.transform import Rotation

    out = {}
    tilt = model.tilt_frame
    for inst, (cname, frame) in RIGHT_STRINGS.items():
        rs = [r for r in recs if r.instrument_id == inst]
        if not rs:
            continue
        Ts = [model.T(tilt, "rover_nav", r.angle_deg("AZIMUTH-MEASURED"), r.angle_deg("ELEVATION-MEASURED"))
              @ label_pose(r) for r in rs]
        rot = Rotation.from_matrix(np.array([T[:3, :3] for T in Ts]))
        Rm = rot.mean()
        t = np.mean([T[:3, 3] for T in Ts], 0)
        spread_m = max(float(np.linalg.norm(T[:3, 3] - t)) for T in Ts)
        spread_deg = float(np.degrees((rot * Rm.inv()).magnitude().max()))
        out[inst] = RightCamera(inst, make_T(Rm.as_matrix(), t), string_model(rs, cname, frame, thermal=False),
                                tuple(r.product_id for r in rs), tuple(r.ccd_temperature_degc for r in rs),
                                spread_m, spread_deg)
    return out


def add_right_cameras(d: dict, recs: Sequence[LabelRecord]) -> dict:
    """The config dict ``d`` (the fitted chain) with the right Navcams of ``recs`` added below its tilt frame."""
    from pipeline.geometry.frames import rpy_deg_from_matrix

    model = RoverModel(RoverConfig.model_validate(d))
    rights = fit_right_cameras(model, recs)
    d = dict(d, frames=dict(d["frames"]), cameras=dict(d["cameras"]), provenance=dict(d.get("provenance") or {}))
    prov = {}
    for inst, rc in rights.items():
        cname, frame = RIGHT_STRINGS[inst]
        d["frames"][frame] = {"parent": model.tilt_frame, "xyz_m": [float(x) for x in rc.T_tilt_cam[:3, 3]],
                              "rpy_deg": [float(x) for x in rpy_deg_from_matrix(rc.T_tilt_cam[:3, :3])]}
        d["cameras"][cname] = {"model": "cahvor", "frame": frame, "width_px": SIZE_PX, "height_px": SIZE_PX,
                               **{k: v for k, v in rc.string.camera.as_dict().items() if k != "model"}}
        prov[cname] = {"labels": list(rc.labels), "ccd_temperatures_degc": list(rc.temperatures_degc),
                       "mount_spread_m": rc.spread_m, "mount_spread_deg": rc.spread_deg,
                       "note": "mount = the label pose through the fitted chain at AZIMUTH/ELEVATION-MEASURED; "
                               "intrinsics the label CAHVOR summed 4x4 (CahvorCamera.scaled); no thermal model "
                               "(one temperature)"}
    d["provenance"]["right_cameras"] = prov
    return d


HEADER = """\
# msl-curiosity: Curiosity's Remote Sensing Mast (RSM) and Navcams (left A, B; right B), fitted to flight labels.
#
# Written by `python -m pipeline.tools.labels.fit` from the PDS3 labels of
# MSL-M-NAVCAM-2-EDR-V1.0 (1561 NAV_LEFT_A/B frames, 44 sols); see `provenance`.
# Frames: our root `rover` (X up, Y right, Z forward); `rover_nav` is MSL's
# ROVER_NAV_FRAME (X forward, Y right, Z down) at the rover origin; the labels'
# camera models are in ROVER_NAV_FRAME.
#
# Where the labels' angles enter: the joint `azimuth` (frame rsm_azimuth, about
# rover_nav +Z = down, so +azimuth turns clockwise seen from above) takes
# AZIMUTH-MEASURED, the joint `elevation` (frame rsm_elevation, about its +Y,
# +elevation looks up) takes ELEVATION-MEASURED, both converted rad -> deg.
# T_parent_child = Trans(xyz_m) . Rot(rpy_deg) . Rot(axis, q + zero_offset_deg).
# Measured vs requested: the labels' REQUESTED angles are what was commanded;
# the encoders (MEASURED) sit 0.24-0.29 deg rms (max 0.37) away from them,
# mostly a systematic offset (elevation -0.24 deg; azimuth -0.30 deg after a
# positive move, -0.11..-0.13 deg after a negative one, like backlash) with a
# random part of 0.015-0.04 deg; a chain refitted to the REQUESTED angles
# still misses by 0.05-0.10 deg rms on held-back sols
# (configs/mast_control/msl-rsm-navcam.yaml, benchmarks/bench_real_cameras.py).
# This config is fitted with the MEASURED angles, so it predicts where a camera
# looked given the encoders; a plan that uplinks angles must add the control
# error (or model its bias) in its error budget, in place of the paper's
# 0.2 deg (1 sigma) per axis.
#
# Cameras: one per string, CAHVOR in the camera's own frame (a = z; c_m = 0
# for A, a few micrometres for B): the median of the fit labels' models for
# the 256x256 frames (4x4 summed).  String B's flight models are
# temperature-compensated: its principal point moves ~0.27 px over
# -29..+4 degC and its centre ~5 um/degC; `thermal` gives C, H and V linear in
# the CCD temperature (the label's B_LEFT_NAV_CCD):
# RoverModel.camera(name, temperature_degc=T).
# Right Navcams (navcam_right_b; no right-A label in the data): fixed below
# rsm_elevation, their mount the right label's pose carried through the fitted
# chain at its measured angles (add_right_cameras; provenance.right_cameras);
# intrinsics the label's, summed 4x4; no thermal model (one label, one temperature).
# Full frames (1024 px): RoverModel.camera(name).upscaled(4); the summing
# convention is pixel centres: x_full = 4 x_summed + 1.5 (CahvorCamera.upscaled),
# which the 1024-px flight labels confirm to 0.01 px (a corner convention would be 0.375 px off).
# The aim camera is unset: Curiosity carries no MSCam in this config.
"""


def write_config(d: dict, out: Path) -> None:
    text = HEADER + yaml.safe_dump(d, sort_keys=False, width=120, default_flow_style=None)
    out.write_text(text)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description="fit configs/rovers/msl-curiosity.yaml to MSL Navcam labels")
    ap.add_argument("labels", type=Path)
    ap.add_argument("--out", type=Path, required=True)
    ap.add_argument("--right", type=Path, action="append", default=[],
                    help="right-Navcam labels (file or folder) to add below the fitted chain")
    ap.add_argument("--chain", type=Path, help="keep this config's fitted chain (no refit): only add --right cameras")
    a = ap.parse_args(argv)
    rights = [r for p in a.right for r in read_labels(p) if r.instrument_id in RIGHT_STRINGS]
    if a.chain:
        d = read_data(a.chain)[0]
        d = add_right_cameras(d, rights)
        write_config(d, a.out)
        print(f"wrote {a.out}: right cameras {sorted(d['provenance']['right_cameras'])} on the chain of {a.chain}")
        return 0
    recs = read_labels(a.labels)
    mf = fit_msl(recs)
    d, res = mf.config, mf.fit
    if rights:
        d = add_right_cameras(d, rights)
    write_config(d, a.out)
    print(f"wrote {a.out}: fit {res.after.as_dict()}, validation {res.validation_after.as_dict()}, held {[p.name for p in res.held]}")
    print(f"excluded {len(mf.excluded)} label(s) far from the fitted chain (> {FAR_FROM_CHAIN_PX:g} px rms):")
    for c in mf.excluded:
        print(f"  {c.product_id} (sol {c.sol}, {c.instrument_id}): {c.reason}")
    return 0



# ------------------------------------------------------------- evaluation
@dataclass(frozen=True)
class PoseAgreement:
    """Config camera vs label camera over a set of labels: centre (m), pointing of A (deg), reprojection (px)."""

    n: int
    centre_rms_m: float
    centre_max_m: float
    pointing_rms_deg: float
    pointing_max_deg: float
    reprojection_rms_px: float
    reprojection_max_px: float


def _rms(a) -> float:
    a = np.asarray(a, float)
    return float(np.sqrt(np.mean(a * a))) if a.size else float("nan")


def agreement(model: RoverModel, recs: Sequence[LabelRecord], angles: str = "MEASURED", thermal: bool = True,
              ranges_m: Sequence[float] = (2.0, 5.0, 10.0, 20.0), grid: int = 7) -> PoseAgreement:
    """How well ``model`` reproduces each label's camera (reprojection in summed 256-px pixels; a 1024-px label
    is compared with the config camera :meth:`~pipeline.cameras.cahvor.CahvorCamera.upscaled` to its frame).

    Reprojection: points on the label camera's rays through a ``grid``² grid of pixels at ``ranges_m``,
    projected by the config camera at the label's angles (and CCD temperature when ``thermal``).
    """
    dc, da, dr = [], [], []
    ref = "rover_nav"
    u = np.linspace(0.0, SIZE_PX - 1.0, grid)
    uv = np.array([(a, b) for a in u for b in u])
    for r in recs:
        cname, frame = CAMERAS[r.instrument_id]
        az, el = r.angle_deg(f"AZIMUTH-{angles}"), r.angle_deg(f"ELEVATION-{angles}")
        T_ref_cam = model.T(ref, frame, az, el)
        lab = label_camera(r)
        cam = model.camera(cname, r.ccd_temperature_degc if thermal else None)
        if r.lines != SIZE_PX and r.lines % SIZE_PX == 0:  # a full frame: the config's summed camera upscaled
            cam = cam.upscaled(r.lines // SIZE_PX)
        C_cfg = T_ref_cam[:3, :3] @ cam.centre_m + T_ref_cam[:3, 3]
        A_cfg = T_ref_cam[:3, :3] @ cam.axis
        dc.append(np.linalg.norm(C_cfg - lab.C))
        da.append(np.degrees(np.arccos(np.clip(A_cfg @ lab.A, -1.0, 1.0))))
        if r.lines != cam.height_px:
            continue
        rays = lab.unproject(uv * (r.lines / SIZE_PX) + 0.5 * (r.lines / SIZE_PX - 1))
        P = np.concatenate([lab.C + rays * d for d in ranges_m])
        T_cam_ref = np.linalg.inv(T_ref_cam)
        pc = P @ T_cam_ref[:3, :3].T + T_cam_ref[:3, 3]
        e = np.linalg.norm(cam.project(pc) - np.tile(uv * (r.lines / SIZE_PX) + 0.5 * (r.lines / SIZE_PX - 1),
                                                      (len(ranges_m), 1)), axis=1)
        dr.append(e * (SIZE_PX / r.lines))  # in summed (256-px) pixels for every frame size
    dr = np.concatenate(dr) if dr else np.zeros(0)
    return PoseAgreement(len(recs), _rms(dc), float(np.max(dc)), _rms(da), float(np.max(da)), _rms(dr),
                         float(dr.max()) if dr.size else float("nan"))


if __name__ == "__main__":
    raise SystemExit(main())
