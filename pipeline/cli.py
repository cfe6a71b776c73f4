"""The ``mastaim`` command line (SPEC §10).

Exit codes: 0 success, 2 bad input (one line naming the file and field),
3 a target refused by a check, 1 anything else.
"""

from __future__ import annotations

import functools
import json
import sys
import time
from pathlib import Path
from typing import Optional

import numpy as np
import typer
from rich.console import Console
from rich.markup import escape
from rich.table import Table

from .errors import BadInput, MastaimError

app = typer.Typer(add_completion=False, no_args_is_help=True,
                  help="mastaim: Mars rover mast pointing for the multispectral camera.")
out = Console(width=None if sys.stdout.isatty() else 160)
err = Console(stderr=True, width=None if sys.stderr.isatty() else 160)
REPO = Path(__file__).resolve().parent.parent


def cli_errors(fn):
    """Map mastaim errors to their exit code with a one-line reason on stderr."""

    @functools.wraps(fn)
    def wrapper(*a, **kw):
        try:
            return fn(*a, **kw)
        except typer.Exit:
            raise
        except MastaimError as exc:
            err.print(f"[bold red]error[/]: {escape(str(exc))}", highlight=False, soft_wrap=True)
            raise typer.Exit(exc.exit_code) from None
        except KeyboardInterrupt:
            err.print("interrupted")
            raise typer.Exit(1) from None
        except Exception as exc:  # noqa: BLE001 - last resort, exit 1
            err.print(f"[bold red]internal error[/]: {type(exc).__name__}: {escape(str(exc))}", highlight=False, soft_wrap=True)
            raise typer.Exit(1) from None

    return wrapper


def _parse_block(block: str) -> tuple[int, int]:
    try:
        r, c = block.lower().split("x")
        return int(r), int(c)
    except ValueError:
        raise BadInput(f"{block!r} is not ROWSxCOLS (e.g. 2x3)", field="--block") from None


def _commands_table(sheet: dict) -> Table:
    t = Table(title=f"commands ({sheet['rover']['name']})", show_lines=False)
    for col in ("target", "flow", "yaw_deg", "pitch_deg", "range_m", "windows", "pred px", "3σ deg", "margin px", "iter"):
        t.add_column(col, justify="right" if col not in ("target", "flow", "windows") else "left")
    for c in sheet["commands"]:
        e = c["aiming_error"]
        t.add_row(c["target_id"], c["flow"], f"{c['mast']['yaw_deg']:.4f}", f"{c['mast']['pitch_deg']:.4f}",
                  f"{c['range_m']:.2f}", ",".join(map(str, c["mscam"]["roi_windows"])),
                  "{:.1f}, {:.1f}".format(*c["mscam"]["predicted_target_px"]), f"{e['three_sigma_deg']:.3f}",
                  f"{min(e['margin_px']):.0f}" + (" [red]FLAG[/]" if e["flagged"] else ""), str(c["solver"]["iterations"]))
    return t


def _print_refusals(sheet: dict) -> None:
    for r in sheet["refused"]:
        err.print(f"[yellow]refused[/] {escape(r['target_id'])}: {escape('[' + r['check'] + ']')} {escape(r['reason'])}",
                  highlight=False, soft_wrap=True)


def run_aim(rover: Optional[str], targets_file: Optional[Path], target_rover, target_site, pose_ned, hpr, target_id: str,
            range_m, block: Optional[str], window: Optional[int], current, settings_file: Optional[Path],
            joint_sigma_deg: Optional[float], target_sigma_m: Optional[float], station_dir: Optional[Path] = None):
    """Shared body of ``aim`` and the interim ``demo``: returns (sheet or None, refusals)."""
    import hashlib

    from pipeline.command_sheet import build_sheet
    from pipeline.rover_model import RoverModel
    from pipeline.settings import Settings
    from pipeline.station import Station
    from pipeline.targets import RoverPose, Target, load_targets
    from stages.aim.plan import plan_targets

    settings = Settings.load(settings_file)
    if joint_sigma_deg is not None:
        settings.errors.joint_sigma_deg = joint_sigma_deg
    if target_sigma_m is not None:
        settings.errors.target_sigma_m = target_sigma_m
    station = Station.open(station_dir) if station_dir is not None else None
    model = RoverModel.load(rover or (station.info.rover_config if station else "zhurong-nominal"))
    inputs = [{"role": "rover", "path": str(model.path), "sha256": model.sha256}]
    pose = None
    targets: list[Target] = []
    if station is not None:
        pose = station.info.rover_pose
        f = station.root / "station.yaml"
        inputs.append({"role": "station", "path": str(f), "sha256": hashlib.sha256(f.read_bytes()).hexdigest()})
        if current is None:
            last = station.navcam.pairs[-1]
            current = (last.yaw_deg, last.pitch_deg)
        if targets_file is None and target_rover is None and target_site is None:
            targets_file = station.root / "targets.yaml"
            if not targets_file.exists():
                raise BadInput("the station has no targets.yaml; give --targets or a target", file=str(targets_file))
    given = sum(x is not None for x in (targets_file, target_rover, target_site))
    if given != 1:
        raise BadInput("give exactly one of --targets FILE, --target-rover X Y Z, --target-site N E D", field="target")
    if targets_file is not None:
        tf, digest = load_targets(targets_file)
        inputs.append({"role": "targets", "path": str(targets_file), "sha256": digest})
        targets = list(tf.targets)
        pose = tf.rover_pose or pose
    else:
        kw = {"rover_m": target_rover} if target_rover is not None else {"site_ned_m": target_site}
        lo, hi = range_m if range_m is not None else (model.mscam.min_range_m, 1e6)
        try:
            targets = [Target(id=target_id, range_m=(lo, hi), **kw)]
        except Exception as exc:  # pydantic
            raise BadInput(f"invalid target: {exc.errors()[0]['msg'] if hasattr(exc, 'errors') else exc}", field="--target") from None
    if pose_ned is not None or hpr is not None:
        if pose_ned is None or hpr is None:
            raise BadInput("--pose-ned and --hpr go together", field="--pose-ned/--hpr")
        if not np.all(np.isfinite([*pose_ned, *hpr])):
            raise BadInput(f"rover pose {list(pose_ned)} / {list(hpr)} is not finite", field="--pose-ned/--hpr")
        pose = RoverPose(position_ned_m=tuple(pose_ned), heading_deg=hpr[0], pitch_deg=hpr[1], roll_deg=hpr[2])
    T_site_rover = pose.T_site_rover() if pose is not None else None
    block_override = None
    if block is not None or window is not None:
        rows, cols = _parse_block(block) if block else model.mscam.default_block
        block_override = model.mscam.grid.block(rows, cols, window)
    current = tuple(current) if current is not None else (0.0, 0.0)
    commands, refused = plan_targets(model, targets, T_site_rover, settings, current, block_override)
    pose_d = None
    if pose is not None:
        pose_d = {"position_ned_m": list(pose.position_ned_m), "heading_deg": pose.heading_deg,
                  "pitch_deg": pose.pitch_deg, "roll_deg": pose.roll_deg}
    if not commands:
        return None, refused
    sheet = build_sheet(station=station.id if station else None, rover=model, inputs=inputs, settings=settings, rover_pose=pose_d,
                        current_mast_deg=current, commands=commands, refused=refused)
    return sheet, refused


@app.command()
@cli_errors
def aim(
    rover: Optional[str] = typer.Option(None, help="rover config name under configs/rovers/ or a YAML path "
                                        "(default: the station's, else zhurong-nominal)"),
    station: Optional[Path] = typer.Option(None, help="station archive: rover pose, config, targets and mast state"),
    targets: Optional[Path] = typer.Option(None, "--targets", help="targets YAML file (SPEC §8)"),
    target_rover: Optional[tuple[float, float, float]] = typer.Option(None, help="target X Y Z in the rover frame (m)"),
    target_site: Optional[tuple[float, float, float]] = typer.Option(None, help="target N E D in the site frame (m)"),
    pose_ned: Optional[tuple[float, float, float]] = typer.Option(None, help="rover origin N E D in site (m)"),
    hpr: Optional[tuple[float, float, float]] = typer.Option(None, help="rover heading pitch roll (deg)"),
    target_id: str = typer.Option("target", "--id", help="id of a single target"),
    range_m: Optional[tuple[float, float]] = typer.Option(None, help="allowed MSCam-target distance MIN MAX (m)"),
    block: Optional[str] = typer.Option(None, help="ROI block ROWSxCOLS windows (default from the rover, 2x3)"),
    window: Optional[int] = typer.Option(None, help="top-left window (1-64) of the block; default centred"),
    current: Optional[tuple[float, float]] = typer.Option(None, help="current mast YAW PITCH (deg); default 0 0"),
    settings: Optional[Path] = typer.Option(None, help="settings YAML overriding the defaults"),
    joint_sigma_deg: Optional[float] = typer.Option(None, help="1σ joint error for the 3σ prediction (deg)"),
    target_sigma_m: Optional[float] = typer.Option(None, help="1σ target location error (m)"),
    json_out: bool = typer.Option(False, "--json", help="print the sheet JSON on stdout"),
    out_file: Optional[Path] = typer.Option(None, "--out", help="write the sheet here (JSON, plus .txt)"),
):
    """Solve mast yaw/pitch for targets given in rover or site coordinates -> command sheet."""
    from pipeline.command_sheet import to_json, validate_sheet, write_sheet

    sheet, refused = run_aim(rover, targets, target_rover, target_site, pose_ned, hpr, target_id, range_m, block,
                             window, current, settings, joint_sigma_deg, target_sigma_m, station)
    if sheet is None:
        if len(refused) == 1:
            r = refused[0]
            raise_refused(r)
        _print_refusals({"refused": refused})
        err.print("[bold red]error[/]: every target was refused; no sheet written")
        raise typer.Exit(3)
    validate_sheet(sheet)
    if out_file is not None:
        write_sheet(sheet, out_file)
    if json_out:
        sys.stdout.write(to_json(sheet))
    else:
        out.print(_commands_table(sheet))
        if out_file is not None:
            out.print(f"sheet: {out_file}  (+ {out_file.with_suffix('.txt').name})")
    _print_refusals(sheet)
    if sheet["refused"]:
        raise typer.Exit(3)


def raise_refused(r: dict):
    from pipeline.errors import TargetRefused

    raise TargetRefused(r["target_id"], r["check"], r["reason"])


@app.command("error-map")
@cli_errors
def error_map(
    rover: str = typer.Option("zhurong-nominal", help="rover config name or YAML path"),
    joint_sigma_deg: float = typer.Option(0.2, help="1σ error of each mast axis (deg)"),
    target_sigma_m: float = typer.Option(0.1, help="1σ target location error per axis (m)"),
    samples: int = typer.Option(1024, help="Monte Carlo samples per grid cell"),
    step_m: float = typer.Option(0.25, help="grid step (m)"),
    forward_m: tuple[float, float] = typer.Option((1.5, 7.5), help="grid extent along rover Z (m)"),
    lateral_m: tuple[float, float] = typer.Option((-2.0, 2.0), help="grid extent along rover Y (m)"),
    plane_x_m: float = typer.Option(-0.3, help="ground plane height, rover X (m)"),
    seed: int = typer.Option(0, help="random seed"),
    out_dir: Path = typer.Option(Path("out/error_map"), "--out", help="output folder"),
):
    """Monte Carlo aiming-error maps (PNG, like the paper's Figs. 7-8) and 3σ figures (JSON)."""
    from rich.progress import Progress

    from pipeline.atomic import atomic_write_text
    from pipeline.rover_model import RoverModel
    from pipeline.settings import ErrorMapSettings
    from stages.error_analysis import error_maps
    from stages.error_analysis.plots import write_map_png

    if joint_sigma_deg < 0 or target_sigma_m < 0 or samples < 16 or step_m <= 0:
        raise BadInput("sigmas must be >= 0, samples >= 16 and step > 0", field="error-map options")
    model = RoverModel.load(rover)
    g = ErrorMapSettings(plane_x_m=plane_x_m, forward_m=forward_m, lateral_m=lateral_m, step_m=step_m,
                         samples=samples, seed=seed)
    aim_px = model.mscam.grid.block(*model.mscam.default_block).centre_px
    t0 = time.perf_counter()
    with Progress(console=err, transient=True) as prog:
        task = prog.add_task("Monte Carlo", total=1.0)
        maps = error_maps(model, aim_px, joint_sigma_deg, target_sigma_m, g,
                          progress=lambda f: prog.update(task, completed=f))
    summary = maps.summary()
    summary["rover"] = {"name": model.name, "sha256": model.sha256}
    summary["aim_px"] = list(aim_px)
    summary["seconds"] = round(time.perf_counter() - t0, 2)
    out_dir.mkdir(parents=True, exist_ok=True)
    pngs = []
    for which, title in (("joint", f"mast control error {joint_sigma_deg}° 1σ per axis"),
                         ("target", f"target location error {target_sigma_m} m 1σ per axis"),
                         ("combined", "combined")):
        pngs.append(str(write_map_png(maps, which, out_dir / f"{which}_error.png", f"Aiming error (3σ): {title}")))
    summary["png"] = pngs
    atomic_write_text(out_dir / "error_map.json", json.dumps(summary, indent=2) + "\n")
    t = Table(title="aiming error, 3σ over the grid (deg)")
    for c in ("source", "max", "mean", "min", "paper"):
        t.add_column(c, justify="right")
    for k, paper in (("joint", "0.85"), ("target", "0.4"), ("combined", "1.25")):
        s = summary["three_sigma_deg"][k]
        if s:
            t.add_row(k, f"{s['max']:.3f}", f"{s['mean']:.3f}", f"{s['min']:.3f}", paper)
    out.print(t)
    out.print(f"written: {out_dir}/error_map.json, " + ", ".join(Path(p).name for p in pngs))


@app.command("rover")
@cli_errors
def rover_cmd(
    rover: str = typer.Argument("zhurong-nominal", help="rover config name or YAML path"),
    urdf: Optional[Path] = typer.Option(None, help="write the tree as URDF here"),
    spice: Optional[Path] = typer.Option(None, help="write a SPICE frames kernel here"),
):
    """Validate a rover config, show its frames and export URDF / SPICE FK."""
    from pipeline.atomic import atomic_write_text
    from pipeline.rover_model import RoverModel

    model = RoverModel.load(rover)
    t = Table(title=f"{model.name}  ({model.path})")
    for c in ("frame", "parent", "joint", "origin in rover at 0,0 (m)"):
        t.add_column(c)
    for f in model.frame_names[1:]:
        spec = model.config.frames[f]
        j = spec.joint
        js = "" if j is None else (f"{j.name} {list(j.limits_deg)}" if j.name else f"fixed {j.fixed_deg}°")
        o = model.T_rover(f)[:3, 3]
        t.add_row(f, spec.parent, js, f"{o[0]:+.3f} {o[1]:+.3f} {o[2]:+.3f}")
    out.print(t)
    if urdf:
        atomic_write_text(urdf, model.to_urdf())
        out.print(f"URDF: {urdf}")
    if spice:
        atomic_write_text(spice, model.to_spice_fk())
        out.print(f"SPICE FK: {spice}")


def _progress_factory(prog):
    def factory(stage: str):
        task = prog.add_task(stage, total=1.0)

        def update(frac: float, msg: str = ""):
            prog.update(task, completed=frac, description=f"{stage} {msg}".strip())

        return update

    return factory


@app.command()
@cli_errors
def terrain(
    station: Path = typer.Argument(..., help="station archive"),
    ws: Path = typer.Option(..., "--out", help="workspace folder"),
    settings: Optional[Path] = typer.Option(None, help="settings YAML overriding the defaults"),
    rerun_from: Optional[str] = typer.Option(None, help="recompute this stage and every later one"),
):
    """DEM and DOM from the station's navcam stereo (stages: stereo, cloud, dem)."""
    from rich.progress import Progress

    from pipeline.wiring import open_terrain_run

    t0 = time.perf_counter()
    with Progress(console=err, transient=True) as prog:
        runner = open_terrain_run(station, ws, settings, progress_factory=_progress_factory(prog), record=False)
        runner.ctx.check_inputs()
        runner.ws.write_json("request.json", {"station": str(Path(station).resolve()),
                                              "settings": runner.ctx.settings.model_dump(mode="json")})
        log = runner.run(rerun_from=rerun_from)
    t = Table(title=f"terrain of station {runner.ctx.station.id} -> {ws}")
    for c in ("stage", "status", "seconds"):
        t.add_column(c)
    for s in log["stages"]:
        t.add_row(s["stage"], s["status"], f"{s['seconds']:.1f}")
    out.print(t)
    out.print(f"DEM: {ws}/stages/dem/dem.tif  DOM: {ws}/stages/dem/dom.tif  ({time.perf_counter() - t0:.1f} s)")


@app.command()
@cli_errors
def status(ws: Path = typer.Argument(..., help="workspace folder")):
    """Fresh, stale or missing for every stage of a workspace, and why."""
    from pipeline.wiring import open_terrain_run

    runner = open_terrain_run(None, ws, record=False)
    t = Table(title=f"workspace {ws} (station {runner.ctx.station.id})")
    for c in ("stage", "status", "why"):
        t.add_column(c)
    colour = {"fresh": "green", "stale": "yellow", "missing": "red"}
    for s in runner.states():
        t.add_row(s.name, f"[{colour[s.status]}]{s.status}[/]", escape(s.reason))
    out.print(t)


def _closed_loop_cached(sheet: dict, station_dir: Path, out_dir: Path, simulate_sheet) -> dict:
    """Closed-loop results of a sheet on the truth, reused while the sheet's commands are unchanged."""
    import hashlib

    from pipeline.atomic import atomic_write_text
    from stages.simulator.closed_loop import LoopResult

    key = hashlib.sha256(json.dumps([sheet["commands"], str(station_dir)], sort_keys=True).encode()).hexdigest()
    cache = out_dir / "closed_loop.json"
    if cache.exists():
        data = json.loads(cache.read_text())
        if data.get("key") == key and all(Path(r["png"]).exists() for r in data["results"] if r["png"]):
            return {r["target_id"]: LoopResult(**r) for r in data["results"]}
    with err.status(f"rendering the true MSCam frames on the truth of {station_dir} ..."):
        res = simulate_sheet(sheet, station_dir, out_dir, render=True)
    atomic_write_text(cache, json.dumps({"key": key, "results": [r.as_dict() for r in res]}, indent=2))
    return {r.target_id: r for r in res}


def _ws_station(ws: Path):
    from pipeline.station import Station
    from pipeline.workspace import Workspace

    w = Workspace(ws)
    req = w.read_json("request.json")
    if req is None or w.manifest("dem") is None:
        raise BadInput("not a terrain workspace (run mastaim terrain STATION --out WS first)", file=str(ws))
    return w, Station.open(req["station"])


@app.command()
@cli_errors
def pick(
    ws: Path = typer.Argument(..., help="terrain workspace of the station"),
    targets: Optional[Path] = typer.Option(None, "--targets", help="targets YAML (default: the station's targets.yaml)"),
    site: Optional[tuple[float, float]] = typer.Option(None, help="site N E (m): height from the DEM"),
    dom_px: Optional[tuple[float, float]] = typer.Option(None, help="DOM pixel ROW COL"),
    navcam: Optional[tuple[str, float, float]] = typer.Option(None, help="navcam PAIR U V (left image)"),
    target_id: str = typer.Option("target", "--id"),
    range_m: tuple[float, float] = typer.Option((1.5, 15.0), help="allowed MSCam distance MIN MAX (m)"),
    force: bool = typer.Option(False, help="accept hole-filled DEM cells"),
):
    """Pick targets on the rebuilt terrain into the workspace catalogue (3-D point and sigma)."""
    from pipeline.catalogue import Catalogue
    from pipeline.rover_model import RoverModel
    from pipeline.targets import NavcamPick, Target, load_targets
    from pipeline.terrain_products import TerrainProducts
    from stages.pick.picking import pick as do_pick
    from stages.pick.picking import to_catalogue

    w, st = _ws_station(ws)
    model = RoverModel.load(st.info.rover_config)
    given = [x for x in (site, dom_px, navcam) if x is not None]
    if len(given) > 1 or (given and targets):
        raise BadInput("give one of --targets, --site, --dom-px, --navcam", field="pick")
    if site is not None:
        tl = [Target(id=target_id, site_ned_m=(site[0], site[1], 0.0), range_m=range_m)]
    elif dom_px is not None:
        tl = [Target(id=target_id, dom_px=dom_px, range_m=range_m)]
    elif navcam is not None:
        tl = [Target(id=target_id, navcam=NavcamPick(pair=navcam[0], u=navcam[1], v=navcam[2]), range_m=range_m)]
    else:
        tl = list(load_targets(targets or st.root / "targets.yaml")[0].targets)
    terrain = TerrainProducts.load(ws)
    cat = Catalogue.of_workspace(ws)
    t = Table(title=f"picked at station {st.id} -> {cat.path}")
    for c in ("target", "by", "N m", "E m", "D m", "σ m", "note"):
        t.add_column(c)
    refused = 0
    for tg in tl:
        try:
            pt = do_pick(tg, st, w, model, terrain, force=force)
        except MastaimError as exc:
            refused += 1
            err.print(f"[yellow]refused[/] {escape(tg.id)}: {escape(str(getattr(exc, 'reason', exc)))}", highlight=False)
            continue
        to_catalogue(cat, st.id, pt)
        t.add_row(pt.id, pt.picked_by, *(f"{v:.3f}" for v in pt.site_ned_m), f"{pt.sigma_m:.3f}", pt.note or "")
    out.print(t)
    if refused:
        raise typer.Exit(3)


@app.command()
@cli_errors
def handoff(
    from_ws: Path = typer.Option(..., "--from", help="terrain workspace of the earlier station (with its catalogue)"),
    to_ws: Path = typer.Option(..., "--to", help="terrain workspace of the new station"),
    target: list[str] = typer.Option(..., help="catalogue target id (repeatable)"),
    out_file: Optional[Path] = typer.Option(None, "--out", help="write the sheet here"),
    json_out: bool = typer.Option(False, "--json"),
):
    """Cross-station: displacement from shared features, then the targets re-aimed from the new station."""
    from pipeline.command_sheet import build_sheet, to_json, write_sheet
    from pipeline.rover_model import RoverModel
    from pipeline.settings import Settings
    from stages.displacement.run import displacement
    from stages.flows.plan import handoff_command

    wa, sa = _ws_station(from_ws)
    wb, sb = _ws_station(to_ws)
    model = RoverModel.load(sb.info.rover_config)
    settings = Settings.model_validate(wb.read_json("request.json")["settings"])
    with err.status("cross-station displacement (SIFT, matching under the odometry prior, bundle adjustment) ..."):
        d, reused = displacement(wa, sa, wb, sb, model, settings.displacement)
    dd = d.as_dict()
    err.print(f"displacement {sa.id} -> {sb.id}{' (reused)' if reused else ''}: {dd['inliers']} inliers of {dd['matches']}, "
              f"correction {np.linalg.norm(dd['correction_m']):.3f} m and {dd['heading_correction_deg']:+.3f} deg to the "
              f"odometry; sigma {np.linalg.norm(dd['sigma_position_m']):.3f} m, {dd['sigma_rotation_deg'][2]:.3f} deg",
              highlight=False)
    last = sb.navcam.pairs[-1]
    commands, refused = [], []
    from pipeline.errors import TargetRefused

    for tid in target:
        try:
            commands.append(handoff_command(tid, wa, wb, sb, model, settings, d, (last.yaw_deg, last.pitch_deg)))
        except TargetRefused as exc:
            refused.append({"target_id": tid, "check": exc.check, "reason": exc.reason, "advice": None})
    if not commands:
        if len(refused) == 1:
            raise_refused(refused[0])
        _print_refusals({"refused": refused})
        raise typer.Exit(3)
    import hashlib

    inputs = [{"role": "rover", "path": str(model.path), "sha256": model.sha256}]
    for w in (wa, wb):
        f = w.stage_dir("stereo") / "manifest.json"
        inputs.append({"role": f"stereo:{w.root}", "path": str(f), "sha256": hashlib.sha256(f.read_bytes()).hexdigest()})
    f = wb.path("displacement", "displacement.json")
    inputs.append({"role": "displacement", "path": str(f), "sha256": hashlib.sha256(f.read_bytes()).hexdigest()})
    pose = {"position_ned_m": dd["position_ned_m"], "heading_deg": dd["heading_deg"], "pitch_deg": dd["pitch_deg"],
            "roll_deg": dd["roll_deg"]}
    sheet = build_sheet(station=sb.id, rover=model, inputs=inputs, settings=settings, rover_pose=pose,
                        current_mast_deg=(last.yaw_deg, last.pitch_deg), commands=commands, refused=refused)
    if out_file:
        write_sheet(sheet, out_file)
    if json_out:
        sys.stdout.write(to_json(sheet))
    else:
        out.print(_commands_table(sheet))
    _print_refusals(sheet)
    if refused:
        raise typer.Exit(3)


@app.command()
@cli_errors
def run(
    station: Path = typer.Argument(..., help="station archive"),
    ws: Path = typer.Option(..., "--out", help="workspace folder of this station"),
    targets: Optional[Path] = typer.Option(None, "--targets", help="targets YAML (default: the station's targets.yaml)"),
    previous: Optional[Path] = typer.Option(None, help="workspace of the previous station (cross-station hand-off)"),
    settings: Optional[Path] = typer.Option(None, help="settings YAML overriding the defaults"),
    force: bool = typer.Option(False, help="accept targets on hole-filled DEM cells"),
    json_out: bool = typer.Option(False, "--json", help="print the sheet JSON on stdout"),
):
    """Daily planning: terrain -> pick -> flow -> (displacement, hand-off) -> visibility -> solve -> sheet."""
    from rich.progress import Progress

    from pipeline.command_sheet import to_json, write_sheet
    from stages.flows.daily import daily_run

    t0 = time.perf_counter()
    with Progress(console=err, transient=True) as prog:
        res = daily_run(station, ws, targets, previous, settings, progress_factory=_progress_factory(prog),
                        log=lambda m: err.print(m, highlight=False), force=force)
    sheet = res["sheet"]
    if sheet is None:
        _print_refusals({"refused": res["refused"]})
        err.print("[bold red]error[/]: every target was refused; no sheet written")
        raise typer.Exit(3)
    write_sheet(sheet, Path(ws) / "sheet.json")
    from stages.flows.report import write_report

    with err.status("writing the run report ..."):
        md = write_report(ws, sheet, res["model"], res["station"].T_site_rover())
    if json_out:
        sys.stdout.write(to_json(sheet))
    else:
        out.print(_commands_table(sheet))
    _print_refusals(sheet)
    err.print(f"report: {md}")
    for r in sheet["refused"]:
        if r.get("advice"):
            err.print(f"  advice for {escape(r['target_id'])}: {escape(r['advice'])}", highlight=False, soft_wrap=True)
    err.print(f"sheet: {ws}/sheet.json ({time.perf_counter() - t0:.1f} s)")
    if sheet["refused"]:
        raise typer.Exit(3)


@app.command()
@cli_errors
def replay(
    archives: list[Path] = typer.Argument(..., help="workspaces of earlier runs (request.json + sheet.json)"),
    rover: Optional[str] = typer.Option(None, help="replay with this rover config instead of the recorded one"),
    out_dir: Path = typer.Option(Path("out/replay"), "--out", help="where the replays run"),
    jobs: int = typer.Option(2, help="parallel stations on the local process pool"),
    scheduler: Optional[str] = typer.Option(None, help="Dask scheduler address (tcp://host:port) instead of the pool"),
    json_out: bool = typer.Option(False, "--json"),
):
    """Re-run archived stations from their stored inputs and diff the new sheets against the recorded ones."""
    from stages.flows.replay import replay as do_replay

    with err.status(f"replaying {len(archives)} station(s) ..."):
        results = do_replay(archives, out_dir, rover, jobs, scheduler)
    if json_out:
        sys.stdout.write(json.dumps(results, indent=2) + "\n")
        return
    for r in results:
        t = Table(title=f"replay of {r['archive']} (station {r['station']}) with {r['rover']}")
        for c in ("target", "status", "Δyaw deg", "Δpitch deg", "windows", "Δpred px"):
            t.add_column(c)
        for row in r["rows"]:
            if row["status"] == "commanded":
                t.add_row(row["target_id"], row["status"], f"{row['d_yaw_deg']:+.6f}", f"{row['d_pitch_deg']:+.6f}",
                          "CHANGED" if row["windows_changed"] else "same",
                          "{:+.2f}, {:+.2f}".format(*row["d_predicted_px"]))
            else:
                t.add_row(row["target_id"], row["status"], "", "", "", "")
        out.print(t)


@app.command()
@cli_errors
def sample(force: bool = typer.Option(False, help="rebuild even if the cache is fresh")):
    """Build (or check) the embedded sample stations A and B from sample_data/scenario.yaml."""
    from stages.simulator.sample import BUILD, ensure_sample, sample_status

    ok, why = sample_status()
    if ok and not force:
        out.print(f"sample stations are fresh: {BUILD}/A, {BUILD}/B")
        return
    ensure_sample(force=force, log=lambda m: err.print(m, highlight=False))
    out.print(f"sample stations: {BUILD}/A, {BUILD}/B")


@app.command()
@cli_errors
def simulate(
    sheet_file: Path = typer.Argument(..., help="command sheet JSON"),
    station: Path = typer.Option(..., help="synthetic station archive (with truth/)"),
    out_dir: Path = typer.Option(Path("out/simulate"), "--out", help="folder for the rendered MSCam frames"),
    render: bool = typer.Option(True, help="render the MSCam frames (else only project the true targets)"),
    json_out: bool = typer.Option(False, "--json", help="print the results as JSON"),
):
    """Render what the MSCam sees for each command on the station's truth; report miss and block."""
    from rich.progress import Progress

    from pipeline.command_sheet import load_sheet
    from stages.simulator.closed_loop import simulate_sheet

    sheet = load_sheet(sheet_file)
    with Progress(console=err, transient=True) as prog:
        task = prog.add_task("rendering MSCam frames" if render else "projecting", total=len(sheet["commands"]))
        res = simulate_sheet(sheet, station, out_dir if render else None, render=render,
                             progress=lambda k, n: prog.update(task, completed=k))
    if json_out:
        sys.stdout.write(json.dumps([r.as_dict() for r in res], indent=2) + "\n")
    else:
        t = Table(title=f"closed loop on the truth of {station}")
        for c in ("target", "true px", "miss px", "in block", "visible", "truth", "frame"):
            t.add_column(c)
        for r in res:
            t.add_row(r.target_id, "{:.1f}, {:.1f}".format(*r.true_px), f"{r.miss_px:.2f}",
                      "yes" if r.inside_block else "[red]NO[/]", "yes" if r.visible else "[red]NO[/]", r.truth_source,
                      Path(r.png).name if r.png else "-")
        out.print(t)
    if not all(r.inside_block and r.visible for r in res):
        raise typer.Exit(3)


@app.command()
@cli_errors
def demo(out_dir: Path = typer.Option(Path("out/demo"), "--out", help="output folder")):
    """The daily run on the sample data: station A, then B with hand-off; closed loop on the truth."""
    from rich.progress import Progress

    from pipeline.command_sheet import write_sheet
    from stages.flows.daily import daily_run
    from stages.simulator.closed_loop import simulate_sheet
    from stages.simulator.sample import ensure_sample

    t0 = time.perf_counter()
    build = ensure_sample(log=lambda m: err.print(m, highlight=False))
    t = Table(title="mastaim demo: sample stations A then B (closed loop on the true rover and terrain)")
    for c in ("station", "target", "flow", "yaw_deg", "pitch_deg", "windows", "3σ deg", "simulated miss px", "in block"):
        t.add_column(c)
    prev = None
    reports = []
    for sid in ("A", "B"):
        ws = out_dir / f"ws_{sid}"
        with Progress(console=err, transient=True) as prog:
            res = daily_run(build / sid, ws, previous_ws=prev, progress_factory=_progress_factory(prog),
                            log=lambda m: err.print(m, highlight=False))
        sheet = res["sheet"]
        if sheet is None:
            raise MastaimError(f"demo: every target of station {sid} was refused")
        write_sheet(sheet, ws / "sheet.json")
        from stages.flows.report import write_report

        with err.status(f"writing the run report of station {sid} ..."):
            reports.append(write_report(ws, sheet, res["model"], res["station"].T_site_rover()))
        sim = _closed_loop_cached(sheet, build / sid, ws / "mscam", simulate_sheet)
        for c in sheet["commands"]:
            r = sim[c["target_id"]]
            t.add_row(sid, c["target_id"], c["flow"], f"{c['mast']['yaw_deg']:.3f}", f"{c['mast']['pitch_deg']:.3f}",
                      ",".join(map(str, c["mscam"]["roi_windows"])), f"{c['aiming_error']['three_sigma_deg']:.2f}",
                      f"{r.miss_px:.1f}", "yes" if r.inside_block and r.visible else "[red]NO[/]")
        for r in sheet["refused"]:
            t.add_row(sid, r["target_id"], f"refused: {r['check']}", "", "", "", "", "", "")
        prev = ws
    out.print(t)
    for sid, md in zip(("A", "B"), reports):
        out.print(f"station {sid}: sheet {out_dir}/ws_{sid}/sheet.json, report {md}, "
                  f"true MSCam frames {out_dir}/ws_{sid}/mscam/")
    out.print(f"demo finished in {time.perf_counter() - t0:.1f} s")


def main():  # pragma: no cover - console entry point
    app()


if __name__ == "__main__":  # pragma: no cover
    main()
