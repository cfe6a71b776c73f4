"""Work outside a daily run: aim targets given by coordinates, pick targets into a workspace catalogue.

``aim_sheet`` is ``mastaim aim``: no terrain, targets in ``rover`` or ``site``
coordinates (or a targets file, or a station archive's pose and targets) ->
a validated command sheet, written even when every target is refused.
``pick_into_catalogue`` is ``mastaim pick``: the pick stage's code on a
workspace's committed terrain, results into its catalogue.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from pipeline.catalogue import Catalogue
from pipeline.command_sheet import build_sheet
from pipeline.errors import BadInput, TargetRefused
from pipeline.lock import WorkspaceLock
from pipeline.provenance import sheet_inputs
from pipeline.results import PickedTarget, Refusal
from pipeline.rover_model import RoverModel
from pipeline.settings import Settings
from pipeline.station import Station
from pipeline.targets import RoverPose, Target, load_targets
from stages.aim.plan import plan_targets
from stages.pick.picking import pick


@dataclass
class AimRequest:
    rover: str | None = None
    station: Path | None = None
    targets_file: Path | None = None
    target_rover: tuple[float, float, float] | None = None
    target_site: tuple[float, float, float] | None = None
    pose_ned: tuple[float, float, float] | None = None
    hpr: tuple[float, float, float] | None = None
    target_id: str = "target"
    range_m: tuple[float, float] | None = None
    block: tuple[int, int] | None = None
    window: int | None = None
    current: tuple[float, float] | None = None
    settings_file: Path | None = None
    joint_sigma_deg: float | None = None
    target_sigma_m: float | None = None


def aim_sheet(req: AimRequest) -> dict:
    """The sheet for the targets of ``req`` (validated inputs; refusals listed, no commands for them)."""
    settings = Settings.load(req.settings_file)
    if req.joint_sigma_deg is not None:
        settings.errors.joint_sigma_deg = req.joint_sigma_deg
    if req.target_sigma_m is not None:
        settings.errors.target_sigma_m = req.target_sigma_m
    station = Station.open(req.station) if req.station is not None else None
    model = RoverModel.load(req.rover or (station.info.rover_config if station else "zhurong-nominal"))
    pose, pose_source, current = None, None, req.current
    targets_file = req.targets_file
    if station is not None:
        pose, pose_source = station.info.rover_pose, f"telemetry of station {station.id}"
        if current is None:
            last = station.navcam.pairs[-1]
            current = (last.yaw_deg, last.pitch_deg)
        if targets_file is None and req.target_rover is None and req.target_site is None:
            targets_file = station.root / "targets.yaml"
            if not targets_file.is_file():
                raise BadInput("the station has no targets.yaml; give --targets or a target", file=str(targets_file))
    given = sum(x is not None for x in (targets_file, req.target_rover, req.target_site))
    if given != 1:
        raise BadInput("give exactly one of --targets FILE, --target-rover X Y Z, --target-site N E D", field="target")
    if targets_file is not None:
        tf, _ = load_targets(targets_file)
        targets = list(tf.targets)
        if tf.rover_pose is not None:
            pose, pose_source = tf.rover_pose, f"rover_pose of {targets_file}"
    else:
        kw = {"rover_m": req.target_rover} if req.target_rover is not None else {"site_ned_m": req.target_site}
        lo, hi = req.range_m if req.range_m is not None else (model.mscam.min_range_m, 1e6)
        try:
            targets = [Target(id=req.target_id, range_m=(lo, hi), **kw)]
        except ValueError as exc:
            msg = exc.errors()[0]["msg"] if hasattr(exc, "errors") else str(exc)
            raise BadInput(f"invalid target: {msg}", field="--target-rover/--target-site/--range-m") from None
    if req.pose_ned is not None or req.hpr is not None:
        if req.pose_ned is None or req.hpr is None:
            raise BadInput("--pose-ned and --hpr go together", field="--pose-ned/--hpr")
        if not np.all(np.isfinite([*req.pose_ned, *req.hpr])):
            raise BadInput(f"rover pose {list(req.pose_ned)} / {list(req.hpr)} is not finite", field="--pose-ned/--hpr")
        pose = RoverPose(position_ned_m=tuple(req.pose_ned), heading_deg=req.hpr[0], pitch_deg=req.hpr[1],
                         roll_deg=req.hpr[2])
        pose_source = "command line (--pose-ned, --hpr)"
    block_override = None
    if req.block is not None or req.window is not None:
        rows, cols = req.block if req.block is not None else model.mscam.default_block
        block_override = model.mscam.grid.block(rows, cols, req.window)
    current = tuple(current) if current is not None else (0.0, 0.0)
    T = pose.T_site_rover() if pose is not None else None
    commands, refused = plan_targets(model, targets, T, settings, current, block_override)
    pose_d = None
    if pose is not None:
        pose_d = {"position_ned_m": list(pose.position_ned_m), "heading_deg": pose.heading_deg,
                  "pitch_deg": pose.pitch_deg, "roll_deg": pose.roll_deg, "source": pose_source}
    return build_sheet(station=station.id if station else None, rover=model,
                       inputs=sheet_inputs(model, station, targets_file), settings=settings, rover_pose=pose_d,
                       current_mast_deg=current, commands=[c.model_dump(mode="json") for c in commands],
                       refused=[r.model_dump(mode="json") for r in refused])


def pick_into_catalogue(ws_root: Path, targets: list[Target] | None, force: bool = False,
                        log=lambda m: None) -> tuple[list[PickedTarget], list[Refusal], Path]:
    """Pick ``targets`` (default: the station's targets.yaml) on the workspace's terrain into its catalogue."""
    from pipeline.app.day import open_day, recorded_request

    request = recorded_request(ws_root)
    ctx = open_day(request, ws_root)
    if ctx.ws.manifest("dem") is None:
        raise BadInput("the workspace has no terrain yet (run mastaim terrain STATION --out WS first)", file=str(ws_root))
    if targets is None:
        targets = ctx.targets
        if not targets:
            raise BadInput("no targets given and the station has no targets.yaml", file=str(ctx.station.root))
    picked, refused = [], []
    terrain = ctx.terrain()
    with WorkspaceLock(ctx.ws.root, warn=log):
        cat = Catalogue.of_workspace(ctx.ws.root)
        try:
            for t in targets:
                try:
                    pt = pick(t, ctx.station, ctx.ws, ctx.model, terrain, force=force)
                except TargetRefused as exc:
                    refused.append(Refusal.of(exc))
                    continue
                cat.add(pt.id, ctx.station.id, pt.site_ned_m, pt.sigma_m, pt.picked_by, pt.range_m, pt.block,
                        pt.bands_nm, pt.note, pt.detail)
                picked.append(pt)
        finally:
            cat.close()
    return picked, refused, ctx.ws.root / "catalogue.sqlite"
