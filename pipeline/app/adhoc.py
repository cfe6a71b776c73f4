"""Work outside a daily run: aim targets given by coordinates, pick targets into a workspace catalogue.

``aim_sheet`` is ``mastaim aim``: targets in ``rover`` or ``site`` coordinates
(or a targets file, or a station archive's pose and targets) -> a validated
command sheet, written even when every target is refused.  Without terrain no
pick and no visibility check can run: every command then lists them under
``unchecked`` and every rendering says UNCHECKED.  Given the station's
workspace (``workspace``: a day with committed terrain) it runs the day's pick
and visibility checks on that terrain, so it refuses what the day refuses.
``pick_into_catalogue`` is ``mastaim pick``: the pick stage's code on a
workspace's committed terrain, results into its catalogue.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
from pydantic import ValidationError

from pipeline.errors import BadInput, TargetRefused
from pipeline.files.strict_io import short
from pipeline.inputs.catalogue import Catalogue
from pipeline.inputs.physical import AngleDeg, JointSigmaDeg, SigmaM, bounds_of
from pipeline.inputs.settings import Settings, settings_file_for
from pipeline.inputs.station import Station, check_targets
from pipeline.inputs.targets import RoverPose, Target, load_targets
from pipeline.products.provenance import sheet_inputs
from pipeline.products.results import PickedTarget, Refusal
from pipeline.products.sheet import build_sheet
from pipeline.rover.model import RoverModel
from pipeline.run.lock import WorkspaceLock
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
    #: the station's workspace (its committed terrain): the day's pick and visibility checks run on it
    workspace: Path | None = None


_TARGET_OPTIONS = {"id": "--id", "rover_m": "--target-rover", "site_ned_m": "--target-site", "range_m": "--range-m",
                   "dom_px": "--dom-px", "navcam": "--navcam"}


def cli_target(**kw) -> Target:
    """A target given on the command line; a bad value is exit 2 naming the option.  ``range_m=None``: the
    science range every verb defaults to (:data:`~pipeline.inputs.targets.SCIENCE_RANGE_M`)."""
    if kw.get("range_m", 0) is None:
        kw.pop("range_m")
    try:
        return Target(**kw)
    except ValidationError as exc:
        e = exc.errors(include_url=False)[0]
        opt = _TARGET_OPTIONS.get(str(e["loc"][0]) if e["loc"] else "", "/".join(_TARGET_OPTIONS[k] for k in kw
                                                                               if k in _TARGET_OPTIONS))
        msg = e["msg"].removeprefix("Value error, ")
        raise BadInput(f"invalid target: {msg}" + ("" if e["type"] == "value_error" else f" (got {short(e.get('input'))})"),
                       field=opt) from None


def _finite_option(values, option: str, lo: float, hi: float) -> None:
    if values is not None and not all(np.isfinite(v) and lo <= v <= hi for v in values):
        raise BadInput(f"{list(values)} is not finite within [{lo:g}, {hi:g}]", field=option)


def aim_sheet(req: AimRequest) -> dict:
    """The sheet for the targets of ``req`` (validated inputs; refusals listed, no commands for them)."""
    day = _workspace_day(req) if req.workspace is not None else None
    settings_file = settings_file_for(req.station if day is None else None, req.settings_file)
    settings = Settings.load(settings_file) if (settings_file is not None or day is None) else \
        day.settings.model_copy(deep=True)
    for opt, key, value, kind in (("--joint-sigma-deg", "joint_sigma_deg", req.joint_sigma_deg, JointSigmaDeg),
                                  ("--target-sigma-m", "target_sigma_m", req.target_sigma_m, SigmaM)):
        if value is not None:
            _finite_option([value], opt, *bounds_of(kind))
            setattr(settings.errors, key, float(value))
    _finite_option(req.current, "--current", *bounds_of(AngleDeg))
    if day is not None:
        station, model = day.station, day.model
    else:
        station = Station.open(req.station) if req.station is not None else None
        model = RoverModel.load(req.rover or (station.rover_ref() if station else "zhurong-nominal"))
    pose, pose_source, current = None, None, req.current
    targets_file = req.targets_file
    if station is not None:
        pose, pose_source = station.info.rover_pose, f"telemetry of station {station.id}"
        if current is None:
            last = station.navcam.pairs[-1]
            current = (last.yaw_deg, last.pitch_deg)
        if targets_file is None and req.target_rover is None and req.target_site is None:
            targets_file = station.root / "targets.yaml"
            if not (targets_file.exists() or targets_file.is_symlink()):
                raise BadInput("the station has no targets.yaml; give --targets or a target", file=str(targets_file))
    given = sum(x is not None for x in (targets_file, req.target_rover, req.target_site))
    if given != 1:
        raise BadInput("give exactly one of --targets FILE, --target-rover X Y Z, --target-site N E D", field="target")
    if targets_file is not None:
        tf, _ = load_targets(targets_file)
        targets = list(tf.targets)
        if tf.rover_pose is not None and day is not None:
            raise BadInput("states a rover_pose, but the workspace's terrain is in the station's telemetry frame "
                           "(drop --workspace to aim in that pose without terrain)", file=str(targets_file),
                           field="rover_pose")
        if tf.rover_pose is not None:
            pose, pose_source = tf.rover_pose, f"rover_pose of {targets_file}"
        check_targets(targets, targets_file, model, station)
    else:
        kw = {"rover_m": req.target_rover} if req.target_rover is not None else {"site_ned_m": req.target_site}
        targets = [cli_target(id=req.target_id, range_m=req.range_m, **kw)]
    if req.pose_ned is not None or req.hpr is not None:
        if req.pose_ned is None or req.hpr is None:
            raise BadInput("--pose-ned and --hpr go together", field="--pose-ned/--hpr")
        if not np.all(np.isfinite([*req.pose_ned, *req.hpr])):
            raise BadInput(f"rover pose {list(req.pose_ned)} / {list(req.hpr)} is not finite", field="--pose-ned/--hpr")
        try:
            pose = RoverPose(position_ned_m=tuple(req.pose_ned), heading_deg=req.hpr[0], pitch_deg=req.hpr[1],
                             roll_deg=req.hpr[2])
        except ValidationError as exc:
            e = exc.errors(include_url=False)[0]
            opt = "--pose-ned" if e["loc"][0] == "position_ned_m" else "--hpr"
            raise BadInput(f"{e['loc'][0]}: {e['msg']} (got {short(e.get('input'))})", field=opt) from None
        pose_source = "command line (--pose-ned, --hpr)"
    if pose is None:
        for i, t in enumerate(targets):
            if t.site_ned_m is not None:
                raise BadInput("given in site coordinates but no rover pose was given (use --pose-ned/--hpr, --station, "
                               "or rover_pose in the targets file)", file=str(targets_file) if targets_file else None,
                               field=f"targets[{i}] (id {t.id!r}).site_ned_m" if targets_file else "--target-site")
    block_override = None
    if req.block is not None or req.window is not None:
        rows, cols = req.block if req.block is not None else model.mscam.default_block
        block_override = model.mscam.grid.block(rows, cols, req.window)
    current = tuple(current) if current is not None else (0.0, 0.0)
    T = pose.T_site_rover() if pose is not None else None
    if day is not None:
        commands, refused = _plan_on_terrain(day, targets, settings, current, block_override)
    else:
        commands, refused = plan_targets(model, targets, T, settings, current, block_override)
    pose_d = None
    if pose is not None:
        pose_d = {"position_ned_m": list(pose.position_ned_m), "heading_deg": pose.heading_deg,
                  "pitch_deg": pose.pitch_deg, "roll_deg": pose.roll_deg, "source": pose_source}
    return build_sheet(station=station.id if station else None, rover=model,
                       inputs=sheet_inputs(model, station, targets_file), settings=settings, rover_pose=pose_d,
                       current_mast_deg=current, commands=[c.model_dump(mode="json") for c in commands],
                       refused=[r.model_dump(mode="json") for r in refused], picked_on_terrain=day is not None)


def _workspace_day(req: AimRequest):
    """The day context of ``req.workspace`` (its committed terrain), after refusing options that contradict it."""
    from pipeline.app.day import open_day, recorded_request

    for given, opt in ((req.rover, "--rover"), (req.pose_ned or req.hpr, "--pose-ned/--hpr")):
        if given is not None:
            raise BadInput("cannot be given with --workspace: the workspace's terrain fixes the rover and its pose",
                           field=opt)
    ctx = open_day(recorded_request(req.workspace, "--workspace"), req.workspace, out_option=None)
    if req.station is not None and Station.open(req.station).root.resolve() != ctx.station.root.resolve():
        raise BadInput(f"is not the station of workspace {req.workspace} ({ctx.station.root})", file=str(req.station),
                       field="--station")
    if ctx.ws.manifest("dem") is None:
        raise BadInput("the workspace has no terrain yet (run mastaim terrain STATION --out WS first)",
                       file=str(req.workspace), field="--workspace")
    return ctx


def _plan_on_terrain(ctx, targets: list[Target], settings: Settings, current, block_override):
    """The day's pick and aim for each target on the workspace's committed terrain (the aim stage's calls)."""
    from stages.aim.plan import plan_command
    from stages.aim.visibility import dem_visibility

    terrain = ctx.terrain()
    T = ctx.station.T_site_rover()
    commands, refused = [], []
    for t in targets:
        try:
            pt = pick(t, ctx.station, ctx.ws, ctx.model, terrain, force=ctx.request.force, settings=settings.pick)
            commands.append(plan_command(ctx.model, pt.as_target(), T, settings, current, block_override=block_override,
                                         visibility=dem_visibility(ctx.model, terrain, T, pt.sigma_m),
                                         picked_by=pt.picked_by))
        except TargetRefused as exc:
            refused.append(Refusal.of(exc))
    return commands, refused


def pick_into_catalogue(ws_root: Path, targets: list[Target] | None, force: bool = False,
                        log=lambda m: None, targets_file: Path | None = None,
                        replace: bool = False) -> tuple[list[PickedTarget], list[Refusal], Path]:
    """Pick ``targets`` (default: the station's targets.yaml) on the workspace's terrain into its catalogue.

    A target id that already has a different observation at this station is bad input (exit 2, nothing added)
    unless ``replace`` (``--replace``): then this station's earlier observations of it are dropped first.  The
    same observation again (the same pick re-run) is recorded once, as before."""
    from pipeline.app.day import open_day, recorded_request

    request = recorded_request(ws_root, "WORKSPACE")
    ctx = open_day(request, ws_root, out_option="WORKSPACE")
    if ctx.ws.manifest("dem") is None:
        raise BadInput("the workspace has no terrain yet (run mastaim terrain STATION --out WS first)", file=str(ws_root))
    if targets is None:
        targets = ctx.targets
        if not targets:
            raise BadInput("no targets given and the station has no targets.yaml", file=str(ctx.station.root))
    elif targets_file is not None:
        check_targets(targets, targets_file, ctx.model, ctx.station)
    else:
        check_targets(targets, None, ctx.model, ctx.station)
    picked, refused = [], []
    terrain = ctx.terrain()
    with WorkspaceLock(ctx.ws.root, warn=log):
        for t in targets:
            try:
                picked.append(pick(t, ctx.station, ctx.ws, ctx.model, terrain, force=force, settings=ctx.settings.pick))
            except TargetRefused as exc:
                refused.append(Refusal.of(exc))
        cat = Catalogue.of_workspace(ctx.ws.root)
        try:
            if not replace:
                for pt in picked:
                    _refuse_reused_id(cat, pt, ctx.station.id, targets_file)
            for pt in picked:
                if replace:
                    cat.drop(pt.id, ctx.station.id)
                cat.add(pt.id, ctx.station.id, pt.site_ned_m, pt.sigma_m, pt.picked_by, pt.range_m, pt.block,
                        pt.bands_nm, pt.note, pt.detail)
        finally:
            cat.close()
    return picked, refused, ctx.ws.root / "catalogue.sqlite"


def _refuse_reused_id(cat: Catalogue, pt: PickedTarget, station: str, targets_file: Path | None) -> None:
    """BadInput when the catalogue holds an observation of ``pt.id`` at ``station`` other than this very pick."""
    same = (pt.picked_by, *(float(x) for x in pt.site_ned_m), float(pt.sigma_m))
    for h in cat.history(pt.id):
        if h["station"] == station and (h["picked_by"], *h["site_ned_m"], h["sigma_m"]) != same:
            n, e, d = h["site_ned_m"]
            raise BadInput(f"target id {pt.id!r} was already picked at station {station} (N {n:.3f} E {e:.3f} D {d:.3f} m, "
                           f"{h['picked_by']}, {h['created_utc']}); give --replace to pick it again, or another --id",
                           file=str(targets_file) if targets_file else str(cat.path),
                           field=f"targets (id {pt.id!r}).id" if targets_file else "--id")
