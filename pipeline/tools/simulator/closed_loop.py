"""Closed-loop check of a command sheet: what the MSCam truly sees when the commands run.

For each command: the true rover (truth/rover_true.yaml) at the true pose,
mast at the commanded angles, renders the MSCam frame of the true terrain;
the true target is projected to find where it really lands, its miss from
the aim pixel (px), whether it is inside the downlinked block, and whether
the terrain hides it.  Annotated PNGs show the windows, the block, the aim
point and the true target.  With ``frames_dir`` the returned frames are
written too (:mod:`pipeline.products.returned_frames`): per command the downlinked
ROI windows as the MSCam records them (rendered at the true rover, DN of its
bit depth, zero outside the block), indexed with the commanded angles, the
input of ``mastaim calibrate``.
"""

from __future__ import annotations

import dataclasses
import hashlib
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from pipeline.files.atomic import atomic_write_bytes
from pipeline.geometry.frames import invert_T, transform_points
from pipeline.geometry.roi import RoiBlock
from pipeline.products.returned_frames import FrameEntry, write_frames
from pipeline.products.sheet_model import Sheet

from .render import render_image
from .scene import Scene
from .truth import StationTruth


@dataclass
class LoopResult:
    target_id: str
    truth_source: str
    true_px: tuple[float, float]
    aim_px: tuple[float, float]
    miss_px: float
    inside_block: bool
    visible: bool
    png: str | None

    def as_dict(self) -> dict:
        return self.__dict__.copy()


def _annotate(img: np.ndarray, bit_depth: int, block: RoiBlock, aim, true_px, label: str, scale: int = 1) -> np.ndarray:
    """The frame with the window grid, the block, the aim point and the true target; ``img`` rendered at
    1/``scale`` of the MSCam's size (pixel coordinates mapped with the pixel-centre convention)."""
    def px(u: float) -> float:
        return (u + 0.5) / scale - 0.5

    g = (img.astype(np.float32) / (2**bit_depth - 1) * 255.0).clip(0, 255).astype(np.uint8)
    rgb = cv2.cvtColor(g, cv2.COLOR_GRAY2BGR)
    w = block.grid.window_px / scale
    for k in range(1, block.grid.n_cols):
        cv2.line(rgb, (int(round(k * w)), 0), (int(round(k * w)), rgb.shape[0]), (90, 90, 90), 1)
    for k in range(1, block.grid.n_rows):
        cv2.line(rgb, (0, int(round(k * w))), (rgb.shape[1], int(round(k * w))), (90, 90, 90), 1)
    u0, u1, v0, v1 = block.edges_px
    cv2.rectangle(rgb, (int(px(u0) + 0.5), int(px(v0) + 0.5)), (int(px(u1) - 0.5), int(px(v1) - 0.5)), (0, 220, 0),
                  max(1, 3 // scale))
    a = (int(round(px(aim[0]))), int(round(px(aim[1]))))
    cv2.drawMarker(rgb, a, (255, 255, 0), cv2.MARKER_CROSS, max(10, 40 // scale), 2)
    if np.all(np.isfinite(true_px)):
        cv2.circle(rgb, (int(round(px(true_px[0]))), int(round(px(true_px[1])))), max(6, 24 // scale), (0, 0, 255),
                   max(1, 3 // scale))
    cv2.putText(rgb, label, (max(5, 20 // scale), max(15, 50 // scale)), cv2.FONT_HERSHEY_SIMPLEX, 1.4 / scale ** 0.5,
                (0, 255, 255), max(1, 3 // scale))
    return rgb


def downlinked_frame(scene: Scene, cam, T_site_cam: np.ndarray, light, block: RoiBlock, seed: int) -> np.ndarray:
    """The full-size frame (DN) with only ``block``'s windows rendered (a pinhole camera cropped to the block)."""
    u0, u1, v0, v1 = (int(round(x + 0.5)) for x in block.edges_px)
    full = np.zeros((cam.height_px, cam.width_px), np.uint8 if cam.bit_depth <= 8 else np.uint16)
    if getattr(cam, "kind", "") == "pinhole":
        crop = dataclasses.replace(cam, width_px=u1 - u0, height_px=v1 - v0, cx_px=cam.cx_px - u0, cy_px=cam.cy_px - v0,
                                   grid=None)
        full[v0:v1, u0:u1] = render_image(scene, crop, T_site_cam, light, seed=seed)
    else:
        full[v0:v1, u0:u1] = render_image(scene, cam, T_site_cam, light, seed=seed)[v0:v1, u0:u1]
    return full


_SCENES: dict[str, Scene] = {}


def truth_scene(truth: StationTruth) -> Scene:
    """The ray-casting scene of a station's true terrain, built once per terrain per process (the stations of
    one scenario share their terrain: a sequence of sheets renders on one scene)."""
    key = truth.scene.terrain.model_dump_json()  # the terrain's parameters: not generated again when cached
    if key not in _SCENES:
        _SCENES.clear()
        _SCENES[key] = Scene(truth.terrain)
    return _SCENES[key]


def simulate_sheet(sheet: Sheet, station_dir: str | Path, out_dir: str | Path | None = None, render: bool = True,
                   progress=None, frames_dir: str | Path | None = None, preview_scale: int = 1) -> list[LoopResult]:
    """Run every command of ``sheet`` on the truth of ``station_dir``; PNGs into ``out_dir`` (rendered at
    1/``preview_scale`` of the MSCam's size; the miss and the block are computed exactly either way), returned
    frames (the downlinked windows at full size, see the module doc) into ``frames_dir``."""
    truth = StationTruth.of(station_dir)
    model = truth.rover
    cam = model.mscam
    scene = truth_scene(truth)  # also for the line-of-sight check
    T_site_rover = truth.T_site_rover
    results = []
    frames = []
    for k, c in enumerate(sheet.commands):
        tid = c.target_id
        if tid in truth.targets:
            p_site = np.array(truth.targets[tid]["site_ned_m"], float)
            src = "truth"
        elif c.target.site_ned_m is not None:
            p_site = np.array(c.target.site_ned_m, float)
            src = "as commanded (site)"
        else:
            p_site = transform_points(T_site_rover, np.array(c.target.rover_m, float))
            src = "as commanded (rover)"
        yaw, pitch = c.mast.yaw_deg, c.mast.pitch_deg
        T_site_cam = T_site_rover @ model.T_rover(cam.frame, yaw, pitch)
        pc = transform_points(invert_T(T_site_cam), p_site)
        uv = cam.project(pc[None])[0] if pc[2] > 0 else np.array([np.nan, np.nan])
        b = c.mscam.block
        block = cam.grid.block(b.rows, b.cols, b.top_left_window)
        aim = tuple(c.mscam.aim_px)
        miss = float(np.hypot(uv[0] - aim[0], uv[1] - aim[1]))
        inside = bool(np.all(np.isfinite(uv)) and block.contains(*uv))
        o = T_site_cam[:3, 3]
        dvec = p_site - o
        dist = float(np.linalg.norm(dvec))
        t_hit, _, _ = scene.cast(o[None], (dvec / dist)[None].astype(np.float32))
        visible = bool(t_hit[0] >= dist - 0.03)
        png = None
        if render and out_dir is not None:
            img = render_image(scene, cam.scaled(preview_scale), T_site_cam, truth.lighting, seed=1000 + k)
            label = f"{tid}: miss {miss:.1f} px, {'inside' if inside else 'OUTSIDE'} block" + ("" if visible else ", HIDDEN")
            ok, buf = cv2.imencode(".png", _annotate(img, cam.bit_depth, block, aim, uv, label, preview_scale))
            png = str(Path(out_dir) / f"{tid}_mscam.png")
            atomic_write_bytes(png, buf.tobytes())
        if frames_dir is not None:
            seed = int(hashlib.sha256(f"{sheet.station}/{tid}/{yaw!r}/{pitch!r}".encode()).hexdigest()[:8], 16)
            img = downlinked_frame(scene, cam, T_site_cam, truth.lighting, block, seed)
            frames.append((FrameEntry(target_id=tid, file=f"{tid}.png", yaw_deg=yaw, pitch_deg=pitch,
                                      windows=block.windows), img))
        results.append(LoopResult(tid, src, (float(uv[0]), float(uv[1])), aim, miss, inside, visible, png))
        if progress:
            progress(k + 1, len(sheet.commands))
    if frames_dir is not None:
        write_frames(frames_dir, str(sheet.station or Path(station_dir).name), cam.name, cam.bit_depth, frames)
    return results
