"""A real Navcam stereo pair as a station archive (SPEC §8, §12), with or without labels.

Images: JPEG, PNG (8 or 16 bit) or a PDS3 product (its label: ``.LBL``/``.IMG``
8/16-bit integers; signed 16-bit values are kept as they are, never below 0 in
practice) -> the archive's PNGs, 8-bit or 16-bit as given (a colour JPEG is
refused: the Navcams are grey).  Both images must have the same size, one the
rover config's Navcam frames have (1024 px full frame or 256 px 4x4-summed);
otherwise the pair is refused with the reason.

Cameras: the rover config's left/right Navcams of the string (msl-curiosity:
``navcam_left_b`` / ``navcam_right_b``), defined for the 256-px summed frame
and :meth:`~pipeline.cameras.cahvor.CahvorCamera.upscaled` to the images'
size, written into the station's ``rover.yaml`` as ``navcam_left`` /
``navcam_right`` on the same mast frames (no thermal model: the temperature of
an unlabelled image is unknown; the left string's reference temperature).

Mast angles: a label's AZIMUTH/ELEVATION-MEASURED when there is one; without
labels they are estimated (:func:`estimate_mast`): azimuth the one whose camera
axis points along the rover's forward axis (MSL's RSM: 180 deg), elevation
and the rover's roll from the ground under the rover (the stereo points'
dominant plane, RANSAC, taken as level); the rover's pitch is 0 (it cannot be
told from the mast elevation with one pair).  On the simulator's forward-looking
pairs (rough ground, rover pitched and rolled by up to 3.6 deg) the camera axis's
elevation comes out within 3-4.5 deg of the truth, the image's horizon tilt within
3 deg: an estimate, marked as such, for a pair that has no label.  What is estimated is written as
``station.yaml``'s typed ``estimated`` (:class:`~pipeline.inputs.station.Estimated`: the pair's
``yaw_deg``/``pitch_deg`` and the rover pose's ``roll_deg``/``pitch_deg``, with the method), which every product
carrying the station's angles repeats; with a label only the rover's attitude is (assumed level: the label's
rover quaternion is not read).  The ``note`` says it in words, :class:`RealPairResult` carries the numbers.

Aim camera: the rover config has no MSCam, so the station's ``rover.yaml`` names the left Navcam as
``mast.aim_camera`` (its whole frame one ROI window) and says so in ``mast.note``: the day (pick, aim, sheet,
report) and the picking page run on a real station, pointing the Navcam.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np
import yaml

from pipeline.errors import BadInput
from pipeline.files.atomic import atomic_write_bytes, atomic_write_text
from pipeline.files.strict_io import read_data
from pipeline.formats.pds3 import read_image_data, read_label
from pipeline.rover.model import RoverModel
from pipeline.stereo.rectify import rectify_pair, stereo_rectify

#: the rover config's cameras per string: (left, right)
STRING_CAMERAS = {"B": ("navcam_left_b", "navcam_right_b"), "A": ("navcam_left_a", "navcam_right_a")}


@dataclass(frozen=True)
class MastEstimate:
    """Mast angles (deg) and rover roll (deg) estimated from the ground plane, and how well the plane fits."""

    azimuth_deg: float
    elevation_deg: float
    rover_roll_deg: float
    n_points: int
    plane_inlier_fraction: float
    plane_rms_m: float
    method: str


@dataclass(frozen=True)
class RealPairResult:
    root: Path
    size_px: tuple[int, int]
    bit_depth: int
    azimuth_deg: float
    elevation_deg: float
    estimated: MastEstimate | None  # None: the angles came from a label


def read_any_image(path: str | Path) -> np.ndarray:
    """A grey image as stored: uint8 or uint16 (PNG/JPEG), or a PDS3 product's IMAGE (via its label)."""
    p = Path(path)
    if p.suffix.lower() in (".lbl", ".img"):
        lbl = p if p.suffix.lower() == ".lbl" else next((q for q in (p.with_suffix(".LBL"), p.with_suffix(".lbl"))
                                                         if q.is_file()), None)
        if lbl is None:
            raise BadInput("a PDS3 .IMG needs its detached label (.LBL) beside it", file=str(p))
        img = read_image_data(lbl)
        if img.dtype.kind == "i":
            if img.min() < 0:
                raise BadInput(f"negative pixel values (min {int(img.min())})", file=str(p), field="IMAGE")
            img = img.astype(np.uint16 if img.dtype.itemsize == 2 else np.uint8)
        return np.ascontiguousarray(img.astype(img.dtype.newbyteorder("=")))
    img = cv2.imread(str(p), cv2.IMREAD_UNCHANGED)
    if img is None:
        raise BadInput("not a readable image (JPEG, PNG or PDS3 .LBL/.IMG expected)", file=str(p))
    if img.ndim == 3:
        b, g, r = (img[..., i].astype(np.int32) for i in range(3))
        if not (np.array_equal(b, g) and np.array_equal(g, r)):
            raise BadInput(f"a colour image ({img.shape[2]} channels); the Navcams are grey", file=str(p))
        img = img[..., 0]
    if img.dtype not in (np.uint8, np.uint16):
        raise BadInput(f"{img.dtype} pixels; expected 8- or 16-bit", file=str(p))
    return img


def _station_cameras(model: RoverModel, string: str, size: int) -> tuple[dict, dict, object, object]:
    left, right = STRING_CAMERAS[string]
    for c in (left, right):
        if c not in model.config.cameras:
            raise BadInput(f"rover {model.name!r} has no camera {c!r} (string {string})", file=str(model.path),
                           field="cameras")
    cams = []
    for c in (left, right):
        cam = model.camera(c)
        if size % cam.width_px or size < cam.width_px:
            raise BadInput(f"image is {size} px; {c} is defined for {cam.width_px}-px frames (or s x that)",
                           field="images")
        cams.append(cam.upscaled(size // cam.width_px))
    specs = []
    for cam in cams:
        specs.append({"model": cam.kind, "frame": cam.frame, "width_px": cam.width_px, "height_px": cam.height_px,
                      **{k: v for k, v in cam.as_dict().items() if k != "model"},
                      "note": f"{cam.name} of {model.name}, upscaled to the {cam.width_px}-px frame"})
    return specs[0], specs[1], cams[0], cams[1]


def ground_points(cam_l, cam_r, T_r_l: np.ndarray, left: np.ndarray, right: np.ndarray, scale: int = 2) -> np.ndarray:
    """Stereo points (N, 3) in the left camera's frame from SGBM on the rectified pair (``scale`` downsampled)."""
    from pipeline.stereo.rectify import to_u8

    rect = stereo_rectify(cam_l, cam_r, T_r_l, scale, check=False)
    lr, rr = rectify_pair(rect, to_u8(_stretch(left)), to_u8(_stretch(right)))
    m = cv2.StereoSGBM_create(minDisparity=1, numDisparities=96 // scale // 16 * 16 or 16, blockSize=7, P1=8 * 49,
                              P2=32 * 49, uniquenessRatio=10, speckleWindowSize=100, speckleRange=2, disp12MaxDiff=1)
    d = m.compute(lr, rr).astype(np.float32) / 16.0
    ok = (d > 1.0) & (lr > 0)
    v, u = np.nonzero(ok)
    z = rect.f_px * rect.baseline_m / d[v, u]
    p_rect = np.column_stack([(u - rect.cx_px) * z / rect.f_px, (v - rect.cy_px) * z / rect.f_px, z])
    return p_rect @ rect.R1 + rect.origin_left_m  # R1^T p_rect, then the rectified origin


def _stretch(img: np.ndarray) -> np.ndarray:
    """An 8-bit view with the 0.5-99.5 % range stretched (16-bit RAD products use a few hundred DN)."""
    lo, hi = np.percentile(img, [0.5, 99.5])
    return np.clip((img.astype(np.float32) - lo) / max(hi - lo, 1.0) * 255.0, 0, 255).astype(np.uint8)


def fit_plane(P: np.ndarray, tol_m: float = 0.05, iters: int = 400, seed: int = 0) -> tuple[np.ndarray, float, np.ndarray]:
    """RANSAC plane n.p = c (unit n) through points ``P``; returns (n, c, inlier mask), refined by least squares."""
    rng = np.random.default_rng(seed)
    best = np.zeros(len(P), bool)
    for _ in range(iters):
        a, b, c = P[rng.choice(len(P), 3, replace=False)]
        n = np.cross(b - a, c - a)
        if np.linalg.norm(n) < 1e-9:
            continue
        n /= np.linalg.norm(n)
        inl = np.abs((P - a) @ n) < tol_m
        if inl.sum() > best.sum():
            best = inl
    Q = P[best]
    mu = Q.mean(0)
    n = np.linalg.svd(Q - mu, full_matrices=False)[2][-1]
    return n, float(n @ mu), np.abs((P - mu) @ n) < tol_m


def estimate_mast(model: RoverModel, left_cam: str, cam_l, cam_r, T_r_l, left: np.ndarray,
                  right: np.ndarray) -> MastEstimate:
    """Azimuth looking along the rover's forward axis; elevation and rover roll that make the ground plane level."""
    from scipy.optimize import least_squares, minimize_scalar

    frame = model.config.cameras[left_cam].frame
    up_rover = np.array([1.0, 0.0, 0.0])  # our rover frame: X up, Y right, Z forward

    # the tilt at which the camera axis is most nearly horizontal (MSL's RSM: elevation 90 deg; others: 0)
    tilts = np.linspace(*model.limits_deg("pitch"), 181)
    level = float(tilts[np.argmin([abs(model.T_rover(frame, 0.0, t)[:3, :3] @ cam_l.axis @ up_rover) for t in tilts])])

    def axis_heading(az):
        a = model.T_rover(frame, az, level)[:3, :3] @ cam_l.axis
        return np.arctan2(a[1], a[2])  # angle from forward (Z) toward right (Y)

    lo, hi = model.limits_deg("yaw")
    grid = np.linspace(lo, hi, 73)
    az0 = grid[np.argmin([abs(axis_heading(a)) for a in grid])]
    az = float(minimize_scalar(lambda a: axis_heading(a) ** 2, bounds=(az0 - 6, az0 + 6), method="bounded").x)
    P = ground_points(cam_l, cam_r, T_r_l, left, right)
    P = P[np.linalg.norm(P, axis=1) < 15.0]  # the ground near the rover
    if len(P) < 500:
        raise BadInput(f"only {len(P)} stereo points within 15 m: the mast angles cannot be estimated; give labels",
                       field="images")
    n, c, inl = fit_plane(P)
    # the normal toward the camera (the ground lies below it): n . (C - p) > 0
    if n @ (-P[inl].mean(0)) < 0:
        n, c = -n, -c

    def resid(x):
        el, roll = x
        R = model.T_rover(frame, az, el)[:3, :3]
        cr, sr = np.cos(np.radians(roll)), np.sin(np.radians(roll))
        R_roll = np.array([[cr, -sr, 0.0], [sr, cr, 0.0], [0.0, 0.0, 1.0]])  # rover roll about its forward (Z) axis
        return (R_roll @ R @ n) - up_rover

    el0 = np.linspace(*model.limits_deg("pitch"), 37)
    start = el0[np.argmin([np.linalg.norm(resid((e, 0.0))) for e in el0])]
    sol = least_squares(resid, [start, 0.0])
    el, roll = (float(v) for v in sol.x)
    rms = float(np.sqrt(np.mean(((P[inl] @ n) - c) ** 2)))
    return MastEstimate(az, el, roll, len(P), float(inl.mean()), rms,
                        "azimuth: camera axis along the rover's forward axis; elevation, rover roll: the ground plane "
                        "(RANSAC over the stereo points within 15 m) made level; rover pitch 0")


def import_real_pair(left: str | Path, right: str | Path, out: str | Path, rover: str = "msl-curiosity",
                     string: str = "B", station_id: str = "real", sol: int = 0, left_label: str | Path | None = None,
                     right_label: str | Path | None = None) -> RealPairResult:
    """Write the station archive ``out`` (station.yaml, navcam.yaml, rover.yaml, navcam/000_{left,right}.png)."""
    out = Path(out)
    L, R = read_any_image(left), read_any_image(right)
    if L.shape != R.shape:
        raise BadInput(f"left is {L.shape[1]}x{L.shape[0]} px, right {R.shape[1]}x{R.shape[0]}: not a pair",
                       file=str(right))
    if L.dtype != R.dtype:
        raise BadInput(f"left is {L.dtype}, right {R.dtype}: not a pair", file=str(right))
    if L.shape[0] != L.shape[1] or float(L.std()) < 1.0 or float(R.std()) < 1.0:
        raise BadInput(f"a {L.shape[1]}x{L.shape[0]} image with std {float(L.std()):.2f}/{float(R.std()):.2f} DN: "
                       "expected square Navcam frames with content", file=str(left))
    model = RoverModel.load(rover)
    spec_l, spec_r, cam_l, cam_r = _station_cameras(model, string, L.shape[0])
    T_r_l = model.T(cam_r.frame, cam_l.frame)
    est = None
    if left_label is not None:
        rec = read_label(left_label)
        if rec.frame_id != "LEFT" or rec.string != string:
            raise BadInput(f"{rec.instrument_id} is a {rec.frame_id or 'unknown'} frame; expected the LEFT Navcam of "
                           f"string {string}", file=str(left_label), field="FRAME_ID")
        if right_label is not None:
            rr = read_label(right_label)
            if rr.frame_id != "RIGHT" or rr.string != string or abs(float(rr.sclk_start) - float(rec.sclk_start)) > 1.0:
                raise BadInput(f"{rr.instrument_id} at SCLK {rr.sclk_start} is not the RIGHT frame of the left's "
                               f"exposure ({rec.instrument_id} at {rec.sclk_start})", file=str(right_label),
                               field="FRAME_ID")
        if rec.lines != L.shape[0]:
            raise BadInput(f"label is for {rec.line_samples}x{rec.lines} px, the image {L.shape[1]}x{L.shape[0]}",
                           file=str(left_label), field="IMAGE.LINES")
        az, el = rec.angle_deg("AZIMUTH-MEASURED"), rec.angle_deg("ELEVATION-MEASURED")
        roll, note = 0.0, f"mast angles from the label {rec.product_id}"
        sol = rec.sol
        estimated = {"method": "rover attitude assumed level (pitch 0, roll 0): the label's rover quaternion is not "
                               "read; mast angles AZIMUTH/ELEVATION-MEASURED of the label",
                     "rover_pose": ["pitch_deg", "roll_deg"]}
    else:
        est = estimate_mast(model, STRING_CAMERAS[string][0], cam_l, cam_r, T_r_l, L, R)
        az, el, roll = est.azimuth_deg, est.elevation_deg, est.rover_roll_deg
        note = (f"mast angles estimated (no label): azimuth {az:.2f} deg, elevation {el:.2f} deg, rover roll "
                f"{roll:.2f} deg; {est.method}; plane inliers {est.plane_inlier_fraction:.0%}, rms {est.plane_rms_m:.3f} m")
        estimated = {"method": f"{est.method} (assumed); pipeline.tools.labels.real_pair.estimate_mast, no label; "
                               f"plane inliers {est.plane_inlier_fraction:.0%} of {est.n_points} points, "
                               f"rms {est.plane_rms_m:.3f} m",
                     "mast_angles": [{"pair": "000", "angles": ["yaw_deg", "pitch_deg"]}],
                     "rover_pose": ["pitch_deg", "roll_deg"]}
    cfg = read_data(model.path)[0]
    cfg["name"] = f"{model.name}-{station_id}"
    cfg.pop("provenance", None)
    cfg["cameras"]["navcam_left"], cfg["cameras"]["navcam_right"] = spec_l, spec_r
    if cfg.get("mast", {}).get("aim_camera") is None and "mscam" not in cfg["cameras"]:
        # no MSCam: the day and the page aim the left Navcam (its whole frame one ROI window)
        spec_l["roi"] = {"window_px": int(spec_l["width_px"]), "block_windows": [1, 1]}
        cfg["mast"] = {**cfg.get("mast", {}), "aim_camera": "navcam_left",
                       "note": f"{model.name} has no MSCam: the left Navcam is the aim camera of this real station "
                               "(written by import-pair)"}
    atomic_write_text(out / "rover.yaml", yaml.safe_dump(cfg, sort_keys=False, width=120))
    info = {"id": station_id, "sol": int(sol), "site_frame": "site_real", "rover_config": "rover.yaml",
            "rover_pose": {"position_ned_m": [0.0, 0.0, 0.0], "heading_deg": 0.0, "pitch_deg": 0.0,
                           "roll_deg": round(float(roll), 4)},
            "note": f"real pair {Path(left).name} / {Path(right).name}: {note}"[:2000], "estimated": estimated}
    atomic_write_text(out / "station.yaml", yaml.safe_dump(info, sort_keys=False, width=120))
    nav = {"camera_left": "navcam_left", "camera_right": "navcam_right",
           "pairs": [{"id": "000", "yaw_deg": round(float(az), 6), "pitch_deg": round(float(el), 6)}]}
    atomic_write_text(out / "navcam.yaml", yaml.safe_dump(nav, sort_keys=False))
    for side, img in (("left", L), ("right", R)):
        ok, buf = cv2.imencode(".png", img)
        if not ok:
            raise BadInput(f"the {side} image cannot be encoded as PNG ({img.dtype}, {img.shape})", field="images")
        atomic_write_bytes(out / "navcam" / f"000_{side}.png", buf.tobytes())
    return RealPairResult(out, (L.shape[1], L.shape[0]), 8 * L.dtype.itemsize, float(az), float(el), est)
