"""A day's request opened and validated, writing nothing (the day's validation, SPEC §11): ``open_day`` (every
input of a request checked, the run context built) and ``recorded_request`` (a workspace's ``request.json``).

Kept apart from the wiring (:mod:`pipeline.app.day`, which re-exports both) so that what reads a workspace's day
-- the traverse, its hand-offs -- can be wired into the day without importing the day's wiring back.
"""

from __future__ import annotations

from pathlib import Path

from pipeline.errors import BadInput
from pipeline.files.outputs import check_out_dir
from pipeline.files.strict_io import load_model
from pipeline.inputs.station import Station, check_navcam, check_targets
from pipeline.inputs.targets import load_targets
from pipeline.products.artifacts import (
    load_picks,
    picks_exist,
    sheet_exists,
    sheet_path,
)
from pipeline.products.context import DayRequest, PreviousStation, RunContext
from pipeline.products.sheet import load_sheet as read_sheet
from pipeline.rover.model import RoverModel
from pipeline.run.workspace import Workspace

TRAVERSE_NEEDS_PREVIOUS = ("needs --previous: the traverse poses the previous station, whose workspace --previous "
                           "names (without it the traverse would be ignored)")
DAY_STAGES = ("stereo", "cloud", "dem", "features", "pick", "displacement", "aim", "sheet", "report")


def _previous(path: Path, ws_root: Path, station: Station, handoff: list[str] | None,
              traverse: Path | None = None) -> PreviousStation:
    p = Path(path)
    field = "--previous"
    if p.is_dir() and p.resolve() == Path(ws_root).resolve():
        raise BadInput("is this run's own workspace; give the workspace of the previous station", file=str(p), field=field)
    req = recorded_request(p, field)  # a folder holding request.json, read strictly
    w = Workspace(p)
    prev_station = Station.open(req.station)
    if prev_station.id == station.id:
        raise BadInput(f"is a workspace of the same station {station.id!r}; --previous needs an earlier station's",
                       file=str(p), field=field)
    if not sheet_exists(w) or not picks_exist(w):
        raise BadInput("has no command sheet (run mastaim run on it first)", file=str(p), field=field)
    sheet = read_sheet(sheet_path(w))
    picks = load_picks(w)
    todo = list(handoff) if handoff is not None else \
        [r.target_id for r in sheet.refused if r.check == "science_range"]
    picked = [p.id for p in picks.picked]
    unknown = [t for t in todo if t not in picked]
    if handoff is not None and unknown:
        raise BadInput(f"station {prev_station.id!r} has no pick of {unknown[0]!r} to hand over (picked: "
                       f"{', '.join(picked) or 'none'})", field="--target")
    keys = {n: (w.manifest(n) or {}).get("key", "missing") for n in DAY_STAGES}
    if traverse is not None:  # its pose from the traverse's graph, in the frame its telemetry names
        from pipeline.traverse.model import TRAVERSE_FILE, Traverse

        _, T, C = Traverse.load(traverse, "--traverse").pose_of_workspace(
            p, prev_station.info.site_frame, file=str(Path(traverse) / TRAVERSE_FILE), option="--traverse")
        return PreviousStation.posed(w, prev_station, sheet, picks, todo, keys, T, C, source=f"traverse {traverse}")
    return PreviousStation.posed(w, prev_station, sheet, picks, todo, keys)  # its corrected pose, not its telemetry


def _present(p: Path) -> bool:
    """Whether anything is at ``p`` (a file, a folder, a device, a dangling symlink): the loader judges it."""
    return p.exists() or p.is_symlink()


def open_day(request: DayRequest, ws_root: str | Path, out_option: str | None = "--out") -> RunContext:
    """Validate every input of the request and build the run context; writes nothing.

    ``out_option``: the option that named the workspace, checked as a place to write (None: only read, status).
    """
    station = Station.open(request.station)
    if request.traverse is not None and request.previous is None:  # e.g. a request.json written by hand
        raise BadInput(TRAVERSE_NEEDS_PREVIOUS, file=str(request.traverse), field="--traverse")
    if request.previous is not None and Path(request.previous).resolve() == Path(ws_root).resolve():
        raise BadInput("is this run's own workspace; give the workspace of the previous station",
                       file=str(request.previous), field="--previous")
    if out_option is not None:
        check_out_dir(ws_root, out_option, archives=[("station archive", station.root),
                                                     ("previous workspace", request.previous)])
    model = RoverModel.load(request.rover or station.rover_ref())
    check_navcam(station, model)
    targets_path = request.targets
    if targets_path is None and _present(station.root / "targets.yaml"):
        targets_path = station.root / "targets.yaml"
    targets = list(load_targets(targets_path)[0].targets) if targets_path is not None else []
    check_targets(targets, targets_path, model, station)
    if request.block is not None:
        model.mscam.grid.block(*request.block)  # BadInput (field block) when it does not fit the window grid
    ws = Workspace(ws_root)
    previous = _previous(request.previous, ws.root, station, request.handoff, request.traverse) \
        if request.previous else None
    return RunContext(request, ws, station, model, targets, Path(targets_path) if targets_path else None, previous)



def recorded_request(ws_root: str | Path, option: str | None = None) -> DayRequest:
    """The request recorded in a workspace (``WS/request.json``), read strictly."""
    w = Workspace(ws_root)
    if not w.root.exists():
        raise BadInput("no such workspace folder", file=str(w.root), field=option)
    if not w.root.is_dir():
        raise BadInput("is a file; a workspace is a folder", file=str(w.root), field=option)
    if not (w.root / "request.json").exists():
        raise BadInput("not a mastaim workspace (no request.json)", file=str(w.root), field=option)
    return load_model(w.root / "request.json", DayRequest, what="a recorded request").model
