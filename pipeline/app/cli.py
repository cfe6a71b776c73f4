"""The ``mastaim`` command line (SPEC §10): each command parses, makes one call, renders.

Exit codes: 0 success, 2 bad input (one line naming the file and field, or the
option), 3 a target refused by a check, 1 anything else (a bug).
"""

from __future__ import annotations

import functools
import json
import sys
import time
from pathlib import Path
from typing import Optional

import typer
from rich.markup import escape
from rich.table import Table

from pipeline import __version__
from pipeline.errors import BadInput, MastaimError
from pipeline.formats.spice import fk_kernel
from pipeline.run.memory import keep_freed_memory

from .render import (
    commands_table,
    err,
    log_line,
    out,
    print_refusals,
    progress,
    replay_tables,
    stages_table,
    status_table,
)

app = typer.Typer(add_completion=True, no_args_is_help=True,
                  help="mastaim: Mars rover mast pointing for the multispectral camera.")


def _version(value: bool):
    if value:
        print(f"mastaim {__version__}")
        raise typer.Exit(0)


@app.callback()
def _main(version: bool = typer.Option(False, "--version", callback=_version, is_eager=True,
                                       help="print the version and exit")):
    """mastaim: Mars rover mast pointing for the multispectral camera."""


#: Longest error line printed (characters); messages clip huge values before this.
MAX_LINE = 600


def _one_line(text: str) -> str:
    text = " ".join(str(text).split())
    return text if len(text) <= MAX_LINE else text[: MAX_LINE - 20] + f"... ({len(text)} chars)"


def cli_errors(fn):
    """Map mastaim errors to their exit code with a one-line reason on stderr.

    A write the system refused (full disk, size limit, read-only, permissions) is exit 2 naming the path.
    """
    from pipeline.files.outputs import OUTPUT_ERRNOS, OUTPUT_MESSAGES

    def fail(code: int, text: str, label: str = "error"):
        err.print(f"[bold red]{label}[/]: {escape(_one_line(text))}", highlight=False, soft_wrap=True)
        raise typer.Exit(code) from None

    @functools.wraps(fn)
    def wrapper(*a, **kw):
        try:
            return fn(*a, **kw)
        except typer.Exit:
            raise
        except MastaimError as exc:
            fail(exc.exit_code, str(exc))
        except KeyboardInterrupt:
            err.print("interrupted")
            raise typer.Exit(1) from None
        except OSError as exc:
            if exc.errno in OUTPUT_ERRNOS:
                fail(2, f"{exc.filename or 'the output'}: cannot write: {exc.strerror}")
            fail(1, f"{type(exc).__name__}: {exc}", "internal error")
        except Exception as exc:  # noqa: BLE001 - last resort, exit 1
            if any(m in str(exc) for m in OUTPUT_MESSAGES):
                fail(2, f"cannot write the output: {exc}")
            fail(1, f"{type(exc).__name__}: {exc}", "internal error")

    return wrapper


def _check_out_file(path: Path | None, *archives, option: str = "--out", sibling_txt: bool = False) -> None:
    from pipeline.files.outputs import check_out_file

    if path is not None:
        if sibling_txt and path.suffix.lower() == ".txt":
            raise BadInput("the sheet is JSON (its text rendering goes beside it as .txt); give a .json name",
                           file=str(path), field=option)
        check_out_file(path, option, archives=[a for a in archives if a[1] is not None],
                       siblings=[path.with_suffix(".txt")] if sibling_txt else ())


def _check_out_dir(path: Path, *archives, option: str = "--out") -> None:
    from pipeline.files.outputs import check_out_dir

    check_out_dir(path, option, archives=[a for a in archives if a[1] is not None])


def _parse_block(block: str | None) -> tuple[int, int] | None:
    if block is None:
        return None
    try:
        r, c = block.lower().split("x")
        return int(r), int(c)
    except ValueError:
        raise BadInput(f"{block!r} is not ROWSxCOLS (e.g. 2x3)", field="--block") from None


def _print_json(schema: str, body: dict) -> None:
    """Machine-readable output of a verb: one JSON document on stdout carrying its schema id."""
    sys.stdout.write(json.dumps({"schema": schema, **body}, indent=2, default=str) + "\n")


def _sheet_outcome(sheet: dict, json_out: bool, written: Path | None) -> None:
    """Print a sheet (table or JSON), its refusals; exit 3 when any target was refused."""
    if json_out:
        sys.stdout.write(json.dumps(sheet, indent=2) + "\n")
    else:
        out.print(commands_table(sheet))
    print_refusals(sheet["refused"])
    if not json_out:
        if sheet["refused"] and not sheet["commands"]:
            out.print("every target was refused: the sheet holds no command, only the refusals")
        if written is not None:
            out.print(f"sheet: {written}  (+ {written.with_suffix('.txt').name})")
    if sheet["refused"]:
        raise typer.Exit(3)


# ------------------------------------------------------------------------------------------ aim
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
    target_id: str = typer.Option("target", "--id", help="id of the single target given on the command line"),
    range_m: Optional[tuple[float, float]] = typer.Option(None, help="allowed MSCam-target distance MIN MAX (m)"),
    block: Optional[str] = typer.Option(None, help="ROI block ROWSxCOLS windows (default from the rover, 2x3)"),
    window: Optional[int] = typer.Option(None, help="top-left window (1-64) of the block; default centred"),
    current: Optional[tuple[float, float]] = typer.Option(None, help="current mast YAW PITCH (deg); default 0 0"),
    settings: Optional[Path] = typer.Option(None, help="settings YAML overriding the defaults"),
    joint_sigma_deg: Optional[float] = typer.Option(None, help="1σ joint error for the 3σ prediction (deg)"),
    target_sigma_m: Optional[float] = typer.Option(None, help="1σ target location error (m)"),
    json_out: bool = typer.Option(False, "--json", help="print the sheet JSON on stdout"),
    out_file: Optional[Path] = typer.Option(None, "--out", help="write the sheet here (JSON, plus .txt beside it)"),
):
    """Solve mast yaw/pitch for targets given in rover or site coordinates -> command sheet."""
    from pipeline.products.sheet import sheet_rover, validate_sheet, write_sheet

    from .adhoc import AimRequest, aim_sheet

    _check_out_file(out_file, ("station archive", station), sibling_txt=True)
    sheet = aim_sheet(AimRequest(rover, station, targets, target_rover, target_site, pose_ned, hpr, target_id, range_m,
                                 _parse_block(block), window, current, settings, joint_sigma_deg, target_sigma_m))
    model = sheet_rover(sheet)
    validate_sheet(sheet, model)
    if out_file is not None:
        write_sheet(sheet, out_file, model)
    _sheet_outcome(sheet, json_out, out_file)


# ------------------------------------------------------------------------------------------ the day
@app.command()
@cli_errors
def run(
    station: Path = typer.Argument(..., help="station archive"),
    ws: Path = typer.Option(..., "--out", help="workspace folder of this station"),
    targets: Optional[Path] = typer.Option(None, "--targets", help="targets YAML (default: the station's targets.yaml)"),
    previous: Optional[Path] = typer.Option(None, help="workspace of the previous station (cross-station hand-off)"),
    settings: Optional[Path] = typer.Option(None, help="settings YAML overriding the defaults"),
    rover: Optional[str] = typer.Option(None, help="rover config instead of the one the station names"),
    force: bool = typer.Option(False, help="accept targets on thinly supported DEM cells"),
    rerun_from: Optional[str] = typer.Option(None, help="recompute this stage and every later one"),
    block: Optional[str] = typer.Option(None, help="ROI block ROWSxCOLS windows for targets without their own block "
                                        "(e.g. 1x1: one 256-px window; refused where its 3σ does not fit)"),
    json_out: bool = typer.Option(False, "--json", help="print the sheet JSON on stdout"),
):
    """Daily planning: stereo -> cloud -> dem -> pick -> (displacement) -> aim -> sheet -> report."""
    from .day import make_request, run_day

    t0 = time.perf_counter()
    req = make_request(station, settings_file=settings, rover=rover, targets=targets, previous=previous, force=force,
                       block=_parse_block(block))
    with progress() as pf:
        res = run_day(req, ws, rerun_from=rerun_from, progress_factory=pf, log=log_line)
    err.print(f"report: {ws}/stages/report/report.md  ({time.perf_counter() - t0:.1f} s)", highlight=False)
    _sheet_outcome(res.sheet, json_out, res.sheet_path)


@app.command()
@cli_errors
def terrain(
    station: Path = typer.Argument(..., help="station archive"),
    ws: Path = typer.Option(..., "--out", help="workspace folder of this station"),
    settings: Optional[Path] = typer.Option(None, help="settings YAML overriding the defaults"),
    rover: Optional[str] = typer.Option(None, help="rover config instead of the one the station names"),
    rerun_from: Optional[str] = typer.Option(None, help="recompute this stage and every later one"),
    json_out: bool = typer.Option(False, "--json", help="print the result as JSON on stdout (machine-readable, with a schema id)"),
):
    """DEM and DOM from the station's navcam stereo (the stages stereo, cloud, dem of the day)."""
    from .day import make_request, run_stages

    t0 = time.perf_counter()
    req = make_request(station, settings_file=settings, rover=rover, until="dem")
    with progress() as pf:
        ctx, log = run_stages(req, ws, rerun_from=rerun_from, progress_factory=pf, log=log_line)
    if json_out:
        _print_json("mastaim.run_log/1", {"station": ctx.station.id, "workspace": str(ws), **log,
                                          "products": {k: str(ws / "stages" / "dem" / f"{k}.tif")
                                                       for k in ("dem", "dom", "sigma_z", "count", "filled")}})
        return
    out.print(stages_table(f"terrain of station {ctx.station.id} -> {ws}", log))
    out.print(f"DEM: {ws}/stages/dem/dem.tif  DOM: {ws}/stages/dem/dom.tif  ({time.perf_counter() - t0:.1f} s)")


@app.command()
@cli_errors
def status(
    ws: Path = typer.Argument(..., help="workspace folder"),
    json_out: bool = typer.Option(False, "--json", help="print the result as JSON on stdout (machine-readable, with a schema id)"),
):
    """Every stage of a workspace's day: fresh, stale or missing, and what changed."""
    from pipeline.products.artifacts import displacement_exists, load_displacement

    from .day import day_status

    ctx, states = day_status(ws)
    disp = load_displacement(ctx.ws) if ctx.previous is not None and displacement_exists(ctx.ws) else None
    if json_out:
        doc = {"station": ctx.station.id, "workspace": str(ws),
               "stages": [{"stage": s.name, "status": s.status, "reason": s.reason, "key": s.key} for s in states]}
        if disp is not None:  # the last displacement attempt, passed or not
            doc["displacement"] = {"passed": disp.passed, "failed_gates": disp.failed_gates, "summary": disp.summary()}
        _print_json("mastaim.status/1", doc)
        return
    out.print(status_table(f"workspace {ws} (station {ctx.station.id})", states))
    if disp is not None:
        out.print(disp.summary(), markup=False, highlight=False)


@app.command()
@cli_errors
def handoff(
    from_ws: Path = typer.Option(..., "--from", help="workspace of the earlier station (with its sheet)"),
    to_ws: Path = typer.Option(..., "--to", help="workspace of the new station"),
    target: Optional[list[str]] = typer.Option(None, help="target id to hand over (repeatable; default: the earlier "
                                               "sheet's out-of-range targets)"),
    json_out: bool = typer.Option(False, "--json", help="print the sheet JSON on stdout"),
):
    """Cross-station: the new station's day with the earlier station's targets handed over (same stages as run)."""
    from .day import make_request, recorded_request, run_day

    recorded_request(from_ws, "--from")
    rec = recorded_request(to_ws, "--to")
    req = make_request(rec.station, settings=rec.settings, rover=rec.rover, targets=rec.targets, previous=from_ws,
                       handoff=list(target) if target else None, force=rec.force)
    with progress() as pf:
        res = run_day(req, to_ws, progress_factory=pf, log=log_line, out_option="--to")
    _sheet_outcome(res.sheet, json_out, res.sheet_path)


@app.command()
@cli_errors
def pick(
    ws: Path = typer.Argument(..., help="workspace of the station (with its terrain)"),
    targets: Optional[Path] = typer.Option(None, "--targets", help="targets YAML (default: the station's targets.yaml)"),
    site: Optional[tuple[float, float]] = typer.Option(None, "--target-site", "--site",
                                                       help="target at site N E (m); its height from the DEM"),
    dom_px: Optional[tuple[float, float]] = typer.Option(None, "--target-dom-px", "--dom-px",
                                                         help="target at DOM pixel ROW COL"),
    navcam: Optional[tuple[str, float, float]] = typer.Option(None, "--target-navcam", "--navcam",
                                                             help="target at navcam PAIR U V (left image)"),
    target_id: str = typer.Option("target", "--id", help="id of the single target given on the command line"),
    range_m: tuple[float, float] = typer.Option((1.5, 15.0), help="allowed MSCam distance MIN MAX (m)"),
    force: bool = typer.Option(False, help="accept targets on thinly supported DEM cells"),
    json_out: bool = typer.Option(False, "--json", help="print the result as JSON on stdout (machine-readable, with a schema id)"),
):
    """Pick targets on the rebuilt terrain into the workspace catalogue (3-D point and sigma)."""
    from pipeline.inputs.targets import load_targets

    from .adhoc import cli_target, pick_into_catalogue

    given = [x for x in (site, dom_px, navcam) if x is not None]
    if len(given) > 1 or (given and targets):
        raise BadInput("give one of --targets, --target-site, --target-dom-px, --target-navcam", field="pick")
    tl = None
    if site is not None:
        tl = [cli_target(id=target_id, site_ned_m=(site[0], site[1], 0.0), range_m=range_m)]
    elif dom_px is not None:
        tl = [cli_target(id=target_id, dom_px=dom_px, range_m=range_m)]
    elif navcam is not None:
        tl = [cli_target(id=target_id, navcam={"pair": navcam[0], "u": navcam[1], "v": navcam[2]}, range_m=range_m)]
    elif targets is not None:
        tl = list(load_targets(targets)[0].targets)
    picked, refused, cat = pick_into_catalogue(ws, tl, force=force, log=log_line, targets_file=targets)
    if json_out:
        _print_json("mastaim.picks/1", {"catalogue": str(cat), "picked": [p.model_dump(mode="json") for p in picked],
                                        "refused": [r.model_dump(mode="json") for r in refused]})
        if refused:
            raise typer.Exit(3)
        return
    t = Table(title=f"picked -> {cat}")
    for c in ("target", "by", "N m", "E m", "D m", "σ m", "note"):
        t.add_column(c)
    for pt in picked:
        t.add_row(escape(pt.id), pt.picked_by, *(f"{v:.3f}" for v in pt.site_ned_m), f"{pt.sigma_m:.3f}", escape(pt.note or ""))
    out.print(t)
    print_refusals([r.model_dump() for r in refused], advice=False)
    if refused:
        raise typer.Exit(3)


@app.command()
@cli_errors
def serve(
    ws: Path = typer.Argument(..., help="workspace of the station (with its terrain)"),
    host: str = typer.Option("127.0.0.1", help="address to listen on (loopback by default)"),
    port: int = typer.Option(8765, min=0, max=65535, help="port to listen on (0: any free port, printed)"),
):
    """The local picking and review page on a workspace: DOM, hillshade, navcams, picks, aim, sheet (HTTP API)."""
    from .server import serve as run_server

    run_server(ws, host, port, announce=lambda m: print(m, flush=True))


@app.command()
@cli_errors
def replay(
    archives: list[Path] = typer.Argument(..., help="workspaces of earlier runs (request.json + sheet.json)"),
    rover: Optional[str] = typer.Option(None, help="replay with this rover config instead of the recorded one"),
    out_dir: Path = typer.Option(Path("out/replay"), "--out", help="folder the replayed workspaces go into"),
    jobs: int = typer.Option(2, help="parallel sequences on the local process pool"),
    scheduler: Optional[str] = typer.Option(None, help="Dask scheduler address (tcp://host:port) instead of the pool"),
    json_out: bool = typer.Option(False, "--json", help="print the results as JSON"),
):
    """Re-run archived stations by keys (only what the change touches) and diff the new sheets against the old."""
    from .replay import replay as do_replay

    _check_out_dir(out_dir, *[("replay archive", a) for a in archives])
    with err.status(f"replaying {len(archives)} station(s) ..."):
        results = do_replay(archives, out_dir, rover, jobs, scheduler)
    if json_out:
        sys.stdout.write(json.dumps(results, indent=2) + "\n")
        return
    for t in replay_tables(results):
        out.print(t)


@app.command()
@cli_errors
def demo(out_dir: Path = typer.Option(Path("out/demo"), "--out", help="folder for the demo's workspaces")):
    """The daily run on the sample data: station A, then B with hand-off; closed loop on the truth."""
    from .demo import demo as run_demo

    _check_out_dir(out_dir)
    with progress() as pf:
        res = run_demo(out_dir, progress_factory=pf, log=log_line)
    t = Table(title="mastaim demo: sample stations A then B (closed loop on the true rover and terrain)")
    for c in ("station", "target", "flow", "yaw_deg", "pitch_deg", "windows", "3σ deg", "simulated miss px", "in block"):
        t.add_column(c)
    for sid, (day, sim) in res["stations"].items():
        for c in day.sheet["commands"]:
            r = sim[c["target_id"]]
            t.add_row(sid, c["target_id"], c["flow"], f"{c['mast']['yaw_deg']:.3f}", f"{c['mast']['pitch_deg']:.3f}",
                      ",".join(map(str, c["mscam"]["roi_windows"])), f"{c['aiming_error']['three_sigma_deg']:.2f}",
                      f"{r.miss_px:.1f}", "yes" if r.inside_block and r.visible else "[red]NO[/]")
        for r in day.sheet["refused"]:
            t.add_row(sid, r["target_id"], f"refused: {r['check']}", "", "", "", "", "", "")
    out.print(t)
    for sid, (day, _) in res["stations"].items():
        out.print(f"station {sid}: sheet {day.sheet_path}, report {day.workspace}/stages/report/report.md, "
                  f"true MSCam frames {day.workspace}/mscam/")
    out.print(f"demo finished in {res['seconds']:.1f} s")


# ------------------------------------------------------------------------------------------ tools
@app.command()
@cli_errors
def sample(force: bool = typer.Option(False, help="rebuild even if the cache is fresh")):
    """Build (or check) the embedded sample stations A and B from sample_data/scenario.yaml."""
    from pipeline.tools.simulator.sample import BUILD, ensure_sample, sample_status

    ok, why = sample_status()
    if ok and not force:
        out.print(f"sample stations are fresh: {BUILD}/A, {BUILD}/B")
        return
    ensure_sample(force=force, log=log_line)
    out.print(f"sample stations: {BUILD}/A, {BUILD}/B")


@app.command()
@cli_errors
def simulate(
    sheet_file: Path = typer.Argument(..., help="command sheet JSON"),
    station: Path = typer.Option(..., help="synthetic station archive (with truth/)"),
    out_dir: Path = typer.Option(Path("out/simulate"), "--out", help="folder for the rendered MSCam frames"),
    render: bool = typer.Option(True, help="render the MSCam frames (else only project the true targets)"),
    frames: bool = typer.Option(True, help="also write the returned frames (the downlinked windows) to OUT/frames "
                                "for mastaim calibrate"),
    json_out: bool = typer.Option(False, "--json", help="print the results as JSON"),
):
    """Render what the MSCam sees for each command on the station's truth; report miss and block."""
    from pipeline.products.sheet import load_sheet
    from pipeline.tools.simulator.closed_loop import simulate_sheet
    from pipeline.tools.simulator.truth import StationTruth

    sheet = load_sheet(sheet_file)
    StationTruth.of(station)  # a foreign or broken truth/ is exit 2 before anything is written
    if render:
        _check_out_dir(out_dir, ("station archive", station))
    with progress() as pf:
        upd = pf("simulate")
        res = simulate_sheet(sheet, station, out_dir if render else None, render=render,
                             progress=lambda k, n: upd(k / max(n, 1), f"command {k}/{n}"),
                             frames_dir=out_dir / "frames" if frames else None)
    if json_out:
        _print_json("mastaim.closed_loop/1", {"sheet": str(sheet_file), "station": str(station),
                                              "results": [r.as_dict() for r in res]})
    else:
        t = Table(title=f"closed loop on the truth of {station}")
        for c in ("target", "true px", "miss px", "in block", "visible", "truth", "frame"):
            t.add_column(c)
        for r in res:
            t.add_row(escape(r.target_id), "{:.1f}, {:.1f}".format(*r.true_px), f"{r.miss_px:.2f}",
                      "yes" if r.inside_block else "[red]NO[/]", "yes" if r.visible else "[red]NO[/]", r.truth_source,
                      Path(r.png).name if r.png else "-")
        out.print(t)
        if frames:
            out.print(f"returned frames (downlinked windows): {out_dir / 'frames'}  (mastaim calibrate WS --frames ...)")
    if not all(r.inside_block and r.visible for r in res):
        raise typer.Exit(3)


@app.command()
@cli_errors
def calibrate(
    workspaces: list[Path] = typer.Argument(..., help="workspaces whose commands came back as MSCam frames"),
    out_file: Path = typer.Option(..., "--out", help="the calibrated rover config to write (a new file: never "
                                  "overwritten, never an input)"),
    frames: Optional[list[Path]] = typer.Option(None, "--frames", help="returned-frames folder, one per workspace in "
                                                "order (default WS/frames; mastaim simulate writes OUT/frames)"),
    fit_groups: Optional[str] = typer.Option(None, "--fit", help="survey groups to fit, comma separated, or all: "
                                             "mount, pan_axis, tilt_axis, zero_offsets, camera_rotation (default: "
                                             "camera_rotation; the others are mostly unobservable from frames registered "
                                             "against the navcam terrain, and reported so)"),
    lever_arms: bool = typer.Option(False, help="also fit the lever arms (xyz_m of the pan, tilt and MSCam frames)"),
    prior_sigma_deg: float = typer.Option(0.5, help="prior 1σ of each misalignment angle (deg)"),
    control_sigma_deg: Optional[float] = typer.Option(None, help="mast control error 1σ per axis to state in the "
                                                      "config (default: the settings' errors.control_sigma_deg)"),
    name: Optional[str] = typer.Option(None, help="name of the new config (default: the --out file's stem)"),
    json_out: bool = typer.Option(False, "--json", help="print the calibration block as JSON"),
):
    """Fit the survey parameters to where the targets really landed in the returned frames -> a new rover config."""
    from pipeline.tools.calibrate.calibrate import calibrate as run_calibrate
    from pipeline.tools.calibrate.calibrate import check_out, parse_groups, write_config

    from .render import calibration_tables

    if prior_sigma_deg <= 0 or (control_sigma_deg is not None and control_sigma_deg < 0):
        raise BadInput("--prior-sigma-deg must be > 0 and --control-sigma-deg >= 0", field="--prior-sigma-deg")
    groups = parse_groups(fit_groups)
    inputs = [*workspaces, *(frames or [])]
    check_out(out_file, inputs)  # before any work: a new file, never an input
    with err.status(f"registering the frames of {len(workspaces)} workspace(s) and fitting ..."):
        run = run_calibrate(workspaces, frames, groups, lever_arms=lever_arms, rot_sigma_deg=prior_sigma_deg,
                            control_sigma_deg=control_sigma_deg, name=name or out_file.stem)
    path = write_config(run.config, out_file, [*inputs, run.base.path])
    if json_out:
        sys.stdout.write(json.dumps(run.config["calibration"], indent=2) + "\n")
    else:
        for t in calibration_tables(run):
            out.print(t)
    err.print(f"calibrated config: {path}  (based on {run.base.name}; replay with mastaim replay WS... --rover {path})",
              highlight=False)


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
    json_out: bool = typer.Option(False, "--json", help="print the result as JSON on stdout (machine-readable, with a schema id)"),
):
    """Monte Carlo aiming-error maps (PNG + SVG, like the paper's Figs. 7-8), grid values (NPZ, CSV), 3σ figures (JSON)."""
    from rich.progress import Progress

    from pipeline.files.atomic import atomic_write_text
    from pipeline.inputs.settings import ErrorMapSettings
    from pipeline.rover.model import RoverModel
    from pipeline.tools.error_analysis import error_maps
    from pipeline.tools.error_analysis.plots import write_error_maps

    if joint_sigma_deg < 0 or target_sigma_m < 0 or samples < 16 or step_m <= 0:
        raise BadInput("sigmas must be >= 0, samples >= 16 and step > 0", field="error-map options")
    _check_out_dir(out_dir)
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
    files = write_error_maps(maps, out_dir)
    summary.update(files)
    atomic_write_text(out_dir / "error_map.json", json.dumps(summary, indent=2) + "\n")
    if json_out:
        _print_json("mastaim.error_map/1", summary)
        return
    t = Table(title="aiming error, 3σ over the grid (deg)")
    for c in ("source", "max", "mean", "min", "paper"):
        t.add_column(c, justify="right")
    for k, paper in (("joint", "0.85"), ("target", "0.4"), ("combined", "1.25")):
        s = summary["three_sigma_deg"][k]
        if s:
            t.add_row(k, f"{s['max']:.3f}", f"{s['mean']:.3f}", f"{s['min']:.3f}", paper)
    out.print(t)
    out.print(f"written: {out_dir}/error_map.json, " + ", ".join(Path(p).name for k in ("png", "svg", "data") for p in files[k]))


@app.command("rover")
@cli_errors
def rover_cmd(
    config: Optional[str] = typer.Argument(None, metavar="[ROVER]", help="rover config name or YAML path (or --rover)"),
    rover: Optional[str] = typer.Option(None, help="rover config name under configs/rovers/ or a YAML path "
                                        "(default: zhurong-nominal)"),
    urdf: Optional[Path] = typer.Option(None, help="write the tree as URDF here"),
    spice: Optional[Path] = typer.Option(None, help="write a SPICE frames kernel here"),
    json_out: bool = typer.Option(False, "--json", help="print the result as JSON on stdout (machine-readable, with a schema id)"),
):
    """Validate a rover config, show its frames and export URDF / SPICE FK."""
    from pipeline.files.atomic import atomic_write_text
    from pipeline.rover.model import RoverModel

    if config is not None and rover is not None and config != rover:
        raise BadInput(f"two rover configs given ({config!r} and --rover {rover!r}); give one", field="--rover")
    _check_out_file(urdf, option="--urdf")
    _check_out_file(spice, option="--spice")
    model = RoverModel.load(rover or config or "zhurong-nominal")
    if json_out:
        frames = [{"frame": f, "parent": model.config.frames[f].parent,
                   "joint": None if model.config.frames[f].joint is None else model.config.frames[f].joint.model_dump(mode="json"),
                   "origin_in_rover_m": [float(v) for v in model.T_rover(f)[:3, 3]]} for f in model.frame_names[1:]]
        if urdf:
            atomic_write_text(urdf, model.to_urdf())
        if spice:
            atomic_write_text(spice, fk_kernel(model))
        _print_json("mastaim.rover/1", {"name": model.name, "file": str(model.path), "sha256": model.sha256,
                                        "frames": frames, "cameras": sorted(model.config.cameras),
                                        "urdf": str(urdf) if urdf else None, "spice_fk": str(spice) if spice else None})
        return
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
        atomic_write_text(spice, fk_kernel(model))
        out.print(f"SPICE FK: {spice}")


@app.command("spice")
@cli_errors
def spice_cmd(
    sheet_file: Path = typer.Argument(..., help="command sheet JSON"),
    out_dir: Path = typer.Option(..., "--out", help="folder for the kernels (FK, site FK, SCLK, CK, SPK, meta-kernel)"),
    rover: Optional[str] = typer.Option(None, help="rover config (default: the file the sheet names; its sha256 must match)"),
    prefix: Optional[str] = typer.Option(None, help="SPICE name prefix (default: the rover name's first word)"),
    naif_id: int = typer.Option(-999, help="NAIF ID of the rover (negative); frame IDs are NAIF_ID*1000 - n"),
    name: list[str] = typer.Option([], "--name", help="FRAME=SPICE_NAME: rename one frame (rover, site or a config frame)"),
    json_out: bool = typer.Option(False, "--json", help="print the kernel index JSON on stdout"),
):
    """SPICE kernels of a sheet: pxform/spkpos reproduce every commanded camera pose."""
    from pipeline.formats.spice import SpiceNaming, write_sheet_kernels
    from pipeline.products.sheet import load_sheet
    from pipeline.rover.model import RoverModel

    sheet = load_sheet(sheet_file)
    names = {}
    for n in name:
        k, sep, v = n.partition("=")
        if not sep or not k or not v:
            raise BadInput(f"{n!r} is not FRAME=SPICE_NAME", field="--name")
        names[k] = v
    model = RoverModel.load(rover or sheet["rover"]["file"] or sheet["rover"]["name"])
    k = write_sheet_kernels(sheet, model, out_dir, SpiceNaming(prefix=prefix, naif_id=naif_id, names=names),
                            sheet_path=sheet_file)
    if json_out:
        sys.stdout.write(k.index.read_text())
        return
    t = Table(title=f"SPICE kernels of {sheet_file} -> {out_dir}")
    for c in ("target", "yaw_deg", "pitch_deg", "ET (TDB s past J2000)", "calendar (TDB)"):
        t.add_column(c)
    for e in k.epochs:
        t.add_row(e.target_id, f"{e.yaw_deg:.4f}", f"{e.pitch_deg:.4f}", f"{e.et_s:.1f}", e.calendar_tdb)
    out.print(t)
    out.print(f"kernels: {', '.join(p.name for p in k.kernels)}; load all with furnsh('{k.meta}')")
    out.print(f"check: pxform/spkpos vs the rover FK at every command: {k.check.max_angle_deg:.2e} deg, "
              f"{k.check.max_position_m:.2e} m (frames {', '.join(k.rover.name(f) for f in k.check.frames)})")


@app.command("import-labels")
@cli_errors
def import_labels_cmd(
    labels: Path = typer.Argument(..., help="folder of PDS3 labels (*.LBL, searched recursively)"),
    out_dir: Path = typer.Option(..., "--out", help="output folder: frames.yaml and stations/<id>/ for stereo pairs"),
    rover: str = typer.Option("msl-curiosity", help="rover config the station archives start from"),
    camera_model: str = typer.Option("pinhole", help="cameras of the archives: pinhole (fitted) or cahvor (the labels')"),
):
    """Index real frames from their PDS3 labels; stereo pairs become station archives."""
    from pipeline.tools.labels.archive import import_labels

    _check_out_dir(out_dir, ("label folder", labels))
    r = import_labels(labels, out_dir, rover, camera_model)
    out.print(f"{r.n_frames} frames at {r.n_stations} stations -> {r.index}; "
              f"stereo station archives: {', '.join(r.stereo_stations) or 'none (no LEFT/RIGHT pair with images)'}")


def main():  # pragma: no cover - console entry point
    keep_freed_memory()  # glibc keeps freed large blocks for reuse (pipeline/run/memory.py); before the first array
    app()


if __name__ == "__main__":  # pragma: no cover
    main()
