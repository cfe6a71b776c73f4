"""The planning day, wired in one place (SPEC §11).

    stereo -> features -> cloud -> dem -> pick -> [displacement] -> aim -> sheet -> report

The cross-station branch (``displacement``, and the hand-off in ``aim``) is
chosen here, when the pipeline is wired: a day with a previous station whose
sheet left targets out of range.  Everything a run reads is validated by
:func:`open_day` before anything is written; only then is the workspace locked,
its request recorded and the stages run.  A run that fails validation leaves
the workspace byte-identical.
"""

from __future__ import annotations

import inspect
import json
from pathlib import Path

from pydantic import ValidationError

from pipeline.app.opening import (
    DAY_STAGES,
    TRAVERSE_NEEDS_PREVIOUS,
    open_day,
    recorded_request,
)
from pipeline.app.traverse_handoff import TraverseHandoffStep
from pipeline.errors import BadInput
from pipeline.files.atomic import atomic_write_bytes
from pipeline.files.strict_io import short
from pipeline.inputs.catalogue import Catalogue
from pipeline.inputs.settings import Settings, settings_file_for
from pipeline.products.artifacts import (
    load_aim,
    load_picks,
    load_sheet,
    sheet_path,
)
from pipeline.products.context import DayRequest, RunContext
from pipeline.products.results import DailyResult
from pipeline.run.lock import WorkspaceLock
from pipeline.run.runner import Runner, Stage, StageState
from pipeline.run.workspace import Workspace
from stages.aim.stage import AimStage
from stages.displacement.stage import DisplacementStage
from stages.features.stage import FeaturesStage
from stages.pick.stage import PickStage
from stages.sheet.report_stage import ReportStage
from stages.sheet.stage import SheetStage
from stages.terrain.cloud_stage import CloudStage
from stages.terrain.dem_stage import DemStage
from stages.terrain.stereo_stage import StereoStage


def _wired(cross: bool, traverse: Path | None = None) -> list[Stage]:
    """The day's stages in order; ``cross``: the cross-station branch (displacement, the hand-off in aim);
    ``traverse``: the day's traverse (``--traverse DIR``), whose hand-offs of every earlier station's target in
    reach the aim stage makes (:class:`pipeline.app.traverse_handoff.TraverseHandoffStep`, the verb's code)."""
    stages: list[Stage] = [StereoStage(), CloudStage(), DemStage(), FeaturesStage(), PickStage()]  # terrain = up to dem
    if cross:
        stages.append(DisplacementStage())
    step = TraverseHandoffStep(traverse) if cross and traverse is not None else None
    return stages + [AimStage(cross, step), SheetStage(cross), ReportStage(cross)]


def stages_for(ctx: RunContext, until: str | None = None) -> list[Stage]:
    """The day's stages for this context, in order; the cross-station branch is chosen here: a previous station
    with targets to hand over, or a traverse (the station is posed against its graph, and any earlier station's
    target in reach is handed over)."""
    traverse = ctx.request.traverse if ctx.previous is not None else None
    stages = _wired(ctx.previous is not None and (bool(ctx.previous.handoff) or traverse is not None), traverse)
    until = until or ctx.request.until
    names = [s.name for s in stages]
    if until not in names:
        raise BadInput(f"no stage {until!r}; the day's stages are {', '.join(names)}", field="until")
    return stages[: names.index(until) + 1]


def wired_stage_names(until: str = "report") -> list[str]:
    """The names of the day's stages up to ``until``, as wired (the cross-station branch included): for --help."""
    names = [s.name for s in _wired(cross=True)]
    return names[: names.index(until) + 1]


_OPTION_OF = {"station": "STATION", "rover": "--rover", "targets": "--targets", "previous": "--previous",
              "handoff": "--target", "force": "--force", "until": "until", "settings": "--settings", "block": "--block",
              "traverse": "--traverse"}


def make_request(station: Path, *, settings_file: Path | None = None, settings: Settings | None = None,
                 rover: str | None = None, targets: Path | None = None, previous: Path | None = None,
                 handoff: list[str] | None = None, force: bool = False, until: str = "report",
                 block: tuple[int, int] | None = None, traverse: Path | None = None) -> DayRequest:
    """A request with absolute paths; the settings file (else the station archive's ``settings.yaml``, when it
    has one) and the traverse (``traverse``: a folder of ``mastaim traverse``, posing the ``previous`` station)
    are read and validated here."""
    if traverse is not None:  # checked here as the settings are: a folder holding a valid traverse.json
        from pipeline.traverse.model import Traverse

        if previous is None:
            raise BadInput(TRAVERSE_NEEDS_PREVIOUS, file=str(traverse), field="--traverse")
        Traverse.load(traverse, "--traverse")
    if settings is None:
        settings_file = settings_file_for(station, settings_file)
    s = settings if settings is not None else Settings.load(settings_file)
    r = str(Path(rover).resolve()) if rover and (Path(rover).suffix in (".yaml", ".yml") or Path(rover).exists()) else rover
    try:
        return DayRequest(station=Path(station).resolve(), settings=s, rover=r,
                          targets=Path(targets).resolve() if targets else None,
                          previous=Path(previous).resolve() if previous else None, handoff=handoff, force=force,
                          until=until, block=tuple(block) if block is not None else None,
                          traverse=Path(traverse).resolve() if traverse else None)
    except ValidationError as exc:
        e = exc.errors(include_url=False)[0]
        opt = _OPTION_OF.get(str(e["loc"][0]), str(e["loc"][0]))
        raise BadInput(f"{e['msg']} (got {short(e.get('input'))})", field=opt) from None


def rebased_request(recorded: DayRequest, **changes) -> DayRequest:
    """A recorded request (``WS/request.json``) made again, with ``changes`` (e.g. ``rover``, ``targets``,
    ``previous``, ``handoff``, ``until``): everything else as recorded (station, settings, rover, targets,
    previous, hand-off, force, until, block), paths resolved and validated as :func:`make_request` does.
    The one way ``mastaim handoff``, ``mastaim replay`` and the picking page rebuild a day's request."""
    fields = {k: getattr(recorded, k) for k in DayRequest.model_fields}
    unknown = set(changes) - set(fields)
    if unknown:
        raise TypeError(f"a DayRequest has no field {sorted(unknown)[0]!r}")
    fields.update(changes)
    made = {k for k in inspect.signature(make_request).parameters if k != "station"}
    req = make_request(fields.pop("station"), **{k: v for k, v in fields.items() if k in made})
    rest = {k: v for k, v in fields.items() if k not in made}  # fields make_request does not take: as recorded
    return req.model_copy(update=rest) if rest else req


# ------------------------------------------------------------------------------------------ running
def run_stages(request: DayRequest, ws_root: str | Path, *, rerun_from: str | None = None, progress_factory=None,
               log=lambda msg: None, out_option: str = "--out") -> tuple[RunContext, dict]:
    """Validate, lock, record the request and run the requested stages; returns (context, run log)."""
    ctx = open_day(request, ws_root, out_option)
    stages = stages_for(ctx)
    if rerun_from is not None and rerun_from not in [s.name for s in stages]:
        raise BadInput(f"no stage {rerun_from!r} in this run; its stages are {', '.join(s.name for s in stages)}",
                       field="--rerun-from")
    with WorkspaceLock(ctx.ws.root, warn=log) as lock:
        ctx.ws.write_json("request.json", json.loads(request.model_dump_json()))
        run_log = Runner(ctx.ws, stages, ctx, progress_factory, log).run(lock, rerun_from=rerun_from)
        if "sheet" in [s.name for s in stages]:
            _publish(ctx.ws)
            _record_catalogue(ctx)
    return ctx, run_log


def run_day(request: DayRequest, ws_root: str | Path, *, rerun_from: str | None = None, progress_factory=None,
            log=lambda msg: None, out_option: str = "--out") -> DailyResult:
    """The whole day (``request.until`` = report): the sheet is written and published, whatever was refused."""
    ctx, run_log = run_stages(request, ws_root, rerun_from=rerun_from, progress_factory=progress_factory, log=log,
                              out_option=out_option)
    return DailyResult(station=ctx.station.id, workspace=ctx.ws.root, sheet_path=ctx.ws.root / "sheet.json",
                       sheet=load_sheet(ctx.ws), run_log=run_log)


def _publish(ws: Workspace) -> None:
    """The committed sheet also at ``WS/sheet.json`` (+ ``.txt``), where planners look for it."""
    src = sheet_path(ws)
    for suffix in (".txt", ".json"):
        atomic_write_bytes(ws.root / f"sheet{suffix}", src.with_suffix(suffix).read_bytes())


def _record_catalogue(ctx: RunContext) -> None:
    """The day's picks and hand-offs into the workspace catalogue (the target histories)."""
    cat = Catalogue.of_workspace(ctx.ws.root)
    try:
        if ctx.previous is not None:
            cat.carry_from(ctx.previous.ws.root)
        for pt in load_picks(ctx.ws).picked:
            cat.add(pt.id, ctx.station.id, pt.site_ned_m, pt.sigma_m, pt.picked_by, pt.range_m, pt.block, pt.bands_nm,
                    pt.note, pt.detail)
        aim = load_aim(ctx.ws)
        for c in aim.commands:
            if c.target_id in aim.handed_over:
                cat.add(c.target_id, ctx.station.id, c.target.site_ned_m, c.target.sigma_m, "handoff", c.allowed_range_m,
                        detail={"from_station": c.handoff.from_station if c.handoff else ctx.previous.station.id,
                                "rover_m": list(c.target.rover_m),
                                "relocalised": aim.relocalised.get(c.target_id)})
    finally:
        cat.close()


# ------------------------------------------------------------------------------------------ status
def day_status(ws_root: str | Path) -> tuple[RunContext, list[StageState]]:
    """Every stage of the workspace's day: fresh / stale / missing with the reason; the branch not taken is listed."""
    request = recorded_request(ws_root, "WORKSPACE")
    ctx = open_day(request, ws_root, out_option=None)
    stages = stages_for(ctx, until="report")
    states = Runner(ctx.ws, stages, ctx).states()
    if "displacement" not in [s.name for s in stages]:
        why = "not part of this day: same-station flow (no previous station" + \
              (" with out-of-range targets)" if ctx.previous is not None else ")")
        states.insert(DAY_STAGES.index("displacement"), StageState("displacement", "skipped", why, ""))
    return ctx, states
