"""The day: ``run`` (the whole day of a station), ``terrain`` (its DEM and DOM only), ``status``, ``handoff``
(the day again with an earlier station's targets), ``replay`` (archived days again by keys) and ``traverse``
(the stations' days as one pose graph in site frames)."""

import time
from pathlib import Path
from typing import Annotated, Optional

import typer

from pipeline.app.day import wired_stage_names

from .. import render
from .base import parse_block, verb
from .options import (
    Block,
    DayRover,
    Json,
    Settings,
    StationArg,
    Targets,
    ThinForce,
    WsArg,
    out_dir_option,
    rerun_from_option,
    rover_option,
)

Workspace = Annotated[Path, out_dir_option("of this station's workspace (its day resumes there by keys)")]
Previous = Annotated[Optional[Path], typer.Option(help="workspace of the previous station (cross-station hand-off)")]
TraverseDir = Annotated[Optional[Path], typer.Option("--traverse", metavar="DIR", help="traverse folder (mastaim "
                                                     "traverse): the previous station posed where its graph puts it "
                                                     "(default: its sheet's pose)")]
DayRerun = Annotated[Optional[str], rerun_from_option(wired_stage_names())]
TerrainRerun = Annotated[Optional[str], rerun_from_option(wired_stage_names("dem"))]


@verb()
def run(station: StationArg, ws: Workspace, targets: Targets = None, previous: Previous = None,
        settings: Settings = None, rover: DayRover = None, force: ThinForce = False, rerun_from: DayRerun = None,
        block: Block = None, traverse: TraverseDir = None, json_out: Json = False):
    """Daily planning: stereo -> cloud -> dem -> pick -> (displacement) -> aim -> sheet -> report."""
    from pipeline.app.day import make_request, run_day

    t0 = time.perf_counter()
    req = make_request(station, settings_file=settings, rover=rover, targets=targets, previous=previous, force=force,
                       block=parse_block(block), traverse=traverse)
    with render.progress() as pf:
        res = run_day(req, ws, rerun_from=rerun_from, progress_factory=pf, log=render.log_line)
    return render.day_outcome(res, json_out, time.perf_counter() - t0)


@verb()
def terrain(station: StationArg, ws: Workspace, settings: Settings = None, rover: DayRover = None,
            rerun_from: TerrainRerun = None, json_out: Json = False):
    """DEM and DOM from the station's navcam stereo (the stages stereo, cloud, dem of the day)."""
    from pipeline.app.day import make_request, run_stages
    from pipeline.app.day_verbs import terrain_products

    t0 = time.perf_counter()
    req = make_request(station, settings_file=settings, rover=rover, until="dem")
    with render.progress() as pf:
        ctx, log = run_stages(req, ws, rerun_from=rerun_from, progress_factory=pf, log=render.log_line)
    return render.terrain_outcome(ctx, ws, log, terrain_products(ws), json_out, time.perf_counter() - t0)


@verb()
def status(ws: Annotated[Path, typer.Argument(metavar="WS", help="workspace folder of a station's day, or a "
                                             "traverse folder (its stations, poses and edges)")],
           json_out: Json = False):
    """Every stage of a workspace's day: fresh, stale or missing, and what changed (a traverse folder: the
    traverse)."""
    from pipeline.app.day_verbs import workspace_status

    return render.status_outcome(workspace_status(ws), json_out)


@verb()
def handoff(from_ws: Annotated[Path, typer.Option("--from", metavar="WS", help="workspace of the earlier station "
                                                  "(with its sheet)")],
            to_ws: Annotated[Path, typer.Option("--to", metavar="WS", help="workspace of the new station (its day "
                                                "run first: mastaim run STATION --out WS)")],
            target: Annotated[Optional[list[str]], typer.Option(help="target id to hand over (repeatable; default: "
                                                                "the earlier sheet's out-of-range targets)")] = None,
            traverse: TraverseDir = None, json_out: Json = False):
    """Cross-station: the new station's day with the earlier station's targets handed over (same stages as run)."""
    from pipeline.app.day_verbs import handoff_day

    with render.progress() as pf:
        res = handoff_day(from_ws, to_ws, target, progress_factory=pf, log=render.log_line, traverse=traverse)
    return render.sheet_outcome(res.sheet, json_out, res.sheet_path)


@verb()
def replay(archives: Annotated[list[Path], typer.Argument(metavar="WS...", help="workspaces of earlier runs "
                                                          "(request.json + sheet.json), or one traverse folder "
                                                          "(mastaim traverse: its stations in order, the graph "
                                                          "re-solved once)")],
           out_dir: Annotated[Path, out_dir_option("the replayed workspaces go into")],
           rover: Annotated[Optional[str], rover_option("the recorded one")] = None,
           jobs: Annotated[int, typer.Option(help="parallel sequences on the local process pool")] = 2,
           scheduler: Annotated[Optional[str], typer.Option(help="Dask scheduler address (tcp://host:port) instead "
                                                            "of the pool")] = None,
           json_out: Json = False):
    """Re-run archived stations by keys (only what the change touches) and diff the new sheets against the old."""
    from pipeline.app.out_rules import out_dir as check_out_dir
    from pipeline.app.replay import replay_any

    check_out_dir(out_dir, *[("replay archive", a) for a in archives])
    with render.err.status(f"replaying {len(archives)} archive(s) ..."):
        results, traverse_dir = replay_any(archives, out_dir, rover, jobs, scheduler, log=render.log_line)
    return render.replay_outcome(results, json_out, traverse_dir)


@verb()
def traverse(workspaces: Annotated[list[Path], typer.Argument(metavar="WS...", help="workspaces of the stations' "
                                                              "days, in driving order")],
             out_dir: Annotated[Path, out_dir_option("for traverse.json")],
             new_frame: Annotated[Optional[list[str]], typer.Option("--new-frame", metavar="WS_OR_ID", help="a "
                                                                    "station (its workspace or id) opening a new "
                                                                    "site frame at its rover (repeatable)")] = None,
             loop_closures: Annotated[bool, typer.Option("--loop-closures/--no-loop-closures", help="also register "
                                                         "each station against nearby earlier ones (the rover "
                                                         "back near earlier ground)")] = True,
             json_out: Json = False):
    """The stations' days as one traverse: odometry and registrations solved as a pose graph, in site frames."""
    from pipeline.app.day_verbs import traverse_of

    with render.err.status(f"solving the traverse of {len(workspaces)} station(s) ..."):
        tr = traverse_of(workspaces, out_dir, new_frame or [], loop_closures, log=render.log_line)
    return render.traverse_outcome(tr, out_dir, json_out)


@verb("traverse-handoff")
def traverse_handoff(traverse_dir: Annotated[Path, typer.Argument(metavar="DIR", help="traverse folder (mastaim "
                                                                  "traverse) holding the station")],
                     to_station: Annotated[str, typer.Option("--to-station", metavar="ID", help="the station of the "
                                                             "traverse the earlier targets are handed to")],
                     target: Annotated[Optional[list[str]], typer.Option(help="target id to hand over (repeatable; "
                                                                         "default: every earlier out-of-range "
                                                                         "target in reach)")] = None,
                     reidentify: Annotated[bool, typer.Option("--reidentify/--no-reidentify", help="find each target "
                                                              "on the station's DOM (else its catalogue position)")] = True,
                     json_out: Json = False):
    """Targets catalogued at any earlier station of a traverse handed to one station (written to DIR/handoffs/)."""
    from pipeline.app.traverse_handoff import handoffs_to, outcome
    from stages.aim.reidentify import DEFAULT_REID

    res = handoffs_to(traverse_dir, to_station, target, reid=DEFAULT_REID if reidentify else None)
    return outcome(res, traverse_dir, json_out)
