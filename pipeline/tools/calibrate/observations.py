"""Observations from returned frames: for every command of a workspace, where its target really landed.

For each command of the workspace's sheet and its returned frame (a frames
folder, :mod:`pipeline.products.returned_frames`), the predicted view over the
downlinked block (planning rover, commanded angles, the station's DEM + DOM)
is registered against the frame (:mod:`.register`).  A registration that passes
its gate gives one :class:`pipeline.rover.fitting.PixelObservation`: the DEM point the
planning MSCam sees at the predicted target pixel, measured at
``predicted_target_px + shift`` with the registration's sigma.

The point was measured by the navcams, through the same mast: it is anchored
to the left navcam of the pair that saw it nearest its image centre (the point
in that camera's frame at the pair's recorded angles), so a change of a shared
mast parameter moves the terrain the way it moves the MSCam.  Nothing here
reads a station's ``truth/``.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from pydantic import ValidationError

from pipeline.errors import BadInput
from pipeline.geometry.frames import invert_T, transform_points
from pipeline.inputs.station import Station
from pipeline.products.artifacts import load_sheet, sheet_exists
from pipeline.products.context import BuiltStation, DayRequest
from pipeline.products.returned_frames import load_frames, read_frame
from pipeline.products.sheet import sheet_rover
from pipeline.products.sheet_model import Sheet
from pipeline.products.terrain import TerrainProducts
from pipeline.rover.fitting import PixelObservation
from pipeline.rover.model import RoverModel
from pipeline.run.workspace import Workspace

from .register import Gates, Registration, block_samples, comparison_scale, predicted_view, register

ANGLE_TOL_DEG = 1e-6


@dataclass
class FrameObservation:
    """One command's frame: the registration and, when it passed its gate, the observation for the fit."""

    station: str
    target_id: str
    yaw_deg: float
    pitch_deg: float
    range_m: float
    predicted_px: tuple[float, float]
    registration: Registration | None
    observation: PixelObservation | None
    pair: str | None = None
    check: str | None = None  # why there is no observation (a gate, or "no_frame", "no_terrain")
    reason: str | None = None

    @property
    def ok(self) -> bool:
        return self.observation is not None

    @property
    def measured_px(self) -> tuple[float, float] | None:
        return self.observation.uv_px if self.observation is not None else None

    def as_dict(self) -> dict:
        d = {"station": self.station, "target_id": self.target_id, "yaw_deg": self.yaw_deg, "pitch_deg": self.pitch_deg,
             "range_m": self.range_m, "predicted_px": list(self.predicted_px), "ok": self.ok, "pair": self.pair,
             "check": self.check, "reason": self.reason}
        if self.registration is not None:
            r = self.registration
            d.update(shift_px=list(r.shift_px), sigma_px=list(r.sigma_px), scale=r.scale, coverage=r.coverage,
                     peak=r.peak, second_peak=r.second_peak, ecc=r.ecc)
        if self.observation is not None:
            d["measured_px"] = list(self.observation.uv_px)
        return d


@dataclass
class PlannedWorkspace:
    """What a workspace planned with: its sheet and its built station (the station, the rover the sheet names,
    checked by sha256, the workspace's terrain and the day's settings)."""

    sheet: Sheet
    built: BuiltStation

    @classmethod
    def open(cls, ws_root: str | Path) -> "PlannedWorkspace":
        w = Workspace(ws_root)
        if not w.root.is_dir():
            raise BadInput("no such workspace folder", file=str(w.root))
        try:
            raw = w.read_json("request.json")
        except (OSError, json.JSONDecodeError) as exc:
            raise BadInput(f"unreadable request.json: {exc}", file=str(w.root / "request.json")) from None
        if raw is None:
            raise BadInput("not a mastaim workspace (no request.json)", file=str(w.root))
        try:
            req = DayRequest.model_validate(raw)
        except ValidationError as exc:
            raise BadInput(f"not a request this version reads: {exc.errors()[0]['msg']}", file=str(w.root / "request.json")) from None
        if not sheet_exists(w):
            raise BadInput("has no command sheet (run mastaim run on it first)", file=str(w.root))
        sheet = load_sheet(w)
        model = sheet_rover(sheet, w.root / "sheet.json")  # the rover it was planned for, checked by sha256
        built = BuiltStation(Station.open(req.station), model, w, req.settings)
        built.terrain()  # loaded now: a workspace without terrain is refused when it is opened
        return cls(sheet, built)

    @property
    def root(self) -> Path:
        return self.built.ws.root

    @property
    def station(self) -> Station:
        return self.built.station

    @property
    def model(self) -> RoverModel:
        return self.built.model

    @property
    def terrain(self) -> TerrainProducts:
        return self.built.terrain()

    @property
    def T_site_rover_dem(self) -> np.ndarray:
        """The pose the station's DEM was built with (its telemetry)."""
        return self.built.T_site_rover


def anchor_pair(model: RoverModel, station: Station, p_rover: np.ndarray) -> tuple[str, np.ndarray] | None:
    """(pair id, point in that pair's left navcam frame) for the pair that sees ``p_rover`` nearest its centre."""
    cam = model.camera(station.navcam.camera_left)
    best = None
    for pr in station.navcam.pairs:
        T = model.T(cam.frame, "rover", pr.yaw_deg, pr.pitch_deg)
        pc = T[:3, :3] @ p_rover + T[:3, 3]
        if pc[2] <= 0:
            continue
        uv = cam.project(pc[None])[0]
        if not cam.in_image(uv[None])[0]:
            continue
        d = float(np.hypot(uv[0] - 0.5 * (cam.width_px - 1), uv[1] - 0.5 * (cam.height_px - 1)))
        if best is None or d < best[0]:
            best = (d, pr.id, pc)
    return None if best is None else (best[1], best[2])


def window_mask(grid, windows) -> np.ndarray:
    """(H, W) True on the pixels of the downlinked ``windows``."""
    got = np.zeros((grid.height_px, grid.width_px), bool)
    for k in windows:
        if 1 <= k <= grid.n_windows:
            (r0, r1), (c0, c1) = grid.pixel_ranges(k)
            got[r0:r1 + 1, c0:c1 + 1] = True
    return got


def register_command(model: RoverModel, terrain: TerrainProducts, T_site_rover_dem: np.ndarray, cmd: dict,
                     frame: np.ndarray, downlinked: np.ndarray, gates: Gates = Gates(), max_shift_px: float = 48.0):
    """Register the frame of sheet command ``cmd`` against its predicted view over its block.

    Returns (registration, the view's sample pixels (N, 2), their DEM points in site (N, 3)).
    """
    cam = model.mscam
    b = cmd["mscam"]["block"]
    block = cam.grid.block(b["rows"], b["cols"], b["top_left_window"])
    rng = max(float(cmd["range_m"]), 1e-3)
    cell_px = cam.fx_px * terrain.grid.cell_m / rng
    s = comparison_scale(rng, terrain.grid.cell_m, cam.fx_px)
    uv, (h, w), (u0, v0) = block_samples(block, s)
    view, pts = predicted_view(model, terrain, T_site_rover_dem, cmd["mast"]["yaw_deg"], cmd["mast"]["pitch_deg"], uv)
    crop = (slice(v0, v0 + h * s), slice(u0, u0 + w * s))
    return register(frame[crop], downlinked[crop], view.reshape(h, w), s, cell_px, max_shift_px, gates), uv, pts


def frame_observations(ws: PlannedWorkspace, frames_dir: str | Path, gates: Gates = Gates(),
                       max_shift_px: float = 48.0) -> list[FrameObservation]:
    """One :class:`FrameObservation` per command of the workspace's sheet (see the module doc)."""
    frames_dir = Path(frames_dir)
    idx = load_frames(frames_dir)
    model, cam = ws.model, ws.model.mscam
    if idx.camera != ws.model.config.aim_camera or idx.bit_depth != cam.bit_depth:
        raise BadInput(f"frames of camera {idx.camera!r} ({idx.bit_depth} bit); the workspace aims "
                       f"{ws.model.config.aim_camera!r} ({cam.bit_depth} bit)", file=str(frames_dir / "frames.yaml"),
                       field="camera")
    if idx.station != ws.station.id:
        raise BadInput(f"frames of station {idx.station!r}; the workspace is station {ws.station.id!r}",
                       file=str(frames_dir / "frames.yaml"), field="station")
    T_dem = ws.T_site_rover_dem
    T_rover_site = invert_T(T_dem)
    out = []
    for c in ws.sheet.commands:
        tid = c.target_id
        yaw, pitch = c.mast.yaw_deg, c.mast.pitch_deg
        pred = tuple(c.mscam.predicted_target_px)
        base = dict(station=ws.station.id, target_id=tid, yaw_deg=yaw, pitch_deg=pitch, range_m=c.range_m,
                    predicted_px=pred)
        e = idx.get(tid)
        if e is None:
            out.append(FrameObservation(**base, registration=None, observation=None, check="no_frame",
                                        reason=f"no returned frame for {tid!r} in {frames_dir}"))
            continue
        if abs(e.yaw_deg - yaw) > ANGLE_TOL_DEG or abs(e.pitch_deg - pitch) > ANGLE_TOL_DEG:
            raise BadInput(f"frame taken at yaw {e.yaw_deg}, pitch {e.pitch_deg} deg; the sheet commanded yaw {yaw}, "
                           f"pitch {pitch} deg: not the frame of this command", file=str(frames_dir / "frames.yaml"),
                           field=f"frames[{tid}]")
        img = read_frame(frames_dir, e, (cam.height_px, cam.width_px), cam.bit_depth)
        reg, uv, pts = register_command(model, ws.terrain, T_dem, c, img, window_mask(cam.grid, e.windows), gates,
                                        max_shift_px)
        if not reg.ok:
            out.append(FrameObservation(**base, registration=reg, observation=None, check=reg.check, reason=reg.reason))
            continue
        # the known point: the DEM point seen at the predicted target pixel (or, where that ray meets no DEM
        # cell, at the nearest sample of the view that does); the whole block moved by the shift
        at, P = np.array([pred], float), predicted_view(model, ws.terrain, T_dem, yaw, pitch, np.array([pred]))[1]
        if not np.all(np.isfinite(P)):
            ok = np.all(np.isfinite(pts), axis=1)
            k = int(np.argmin(np.where(ok, np.hypot(*(uv - at).T), np.inf)))
            at, P = uv[k:k + 1], pts[k:k + 1]
        p_rover = transform_points(T_rover_site, P[0])
        anchor = anchor_pair(model, ws.station, p_rover)
        uv_meas = (float(at[0, 0] + reg.shift_px[0]), float(at[0, 1] + reg.shift_px[1]))
        sigma = float(max(reg.sigma_px))
        oid = f"{ws.station.id}/{tid}"
        if anchor is None:
            obs = PixelObservation(model.config.aim_camera, yaw, pitch, tuple(float(x) for x in p_rover), uv_meas, sigma, oid)
            pair = None
        else:
            pair, p_nav = anchor
            pr = ws.station.pair(pair)
            obs = PixelObservation(model.config.aim_camera, yaw, pitch, tuple(float(x) for x in p_nav), uv_meas, sigma, oid,
                                   point_frame=model.camera(ws.station.navcam.camera_left).frame,
                                   point_yaw_deg=pr.yaw_deg, point_pitch_deg=pr.pitch_deg)
        out.append(FrameObservation(**base, registration=reg, observation=obs, pair=pair))
    return out
