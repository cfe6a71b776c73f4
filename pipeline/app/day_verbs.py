"""The day's verbs beyond ``run``: ``handoff`` (the new station's day again, with the earlier station's
targets handed over), ``status`` (the stages' states and the last displacement; on a traverse folder the
traverse), ``traverse`` (the stations' days as one pose graph) and the products ``terrain`` names.  Requests
are rebuilt only by :func:`pipeline.app.day.rebased_request`.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from pipeline.errors import BadInput
from pipeline.products.context import RunContext
from pipeline.products.results import DailyResult
from pipeline.run.runner import StageState

from pipeline.traverse.model import TRAVERSE_FILE, Traverse

from .day import day_status, rebased_request, recorded_request, run_day

def terrain_products(ws: Path) -> dict[str, str]:
    """The terrain products ``mastaim terrain`` reports: name -> path (pipeline.products.artifacts owns them)."""
    from pipeline.products.artifacts import TERRAIN_TIFS, terrain_tif_path

    return {k: str(terrain_tif_path(ws, k)) for k in TERRAIN_TIFS}


def handoff_day(from_ws: Path, to_ws: Path, targets: list[str] | None = None, progress_factory=None,
                log=lambda m: None, traverse: Path | None = None) -> DailyResult:
    """The day of ``to_ws``'s station re-run with ``from_ws`` as its previous station (same stages as run);
    ``traverse``: a traverse folder posing ``from_ws``'s station (None: as ``to_ws`` recorded it)."""
    recorded_request(from_ws, "--from")
    if not (Path(to_ws) / "request.json").is_file() and not Path(to_ws).is_file():
        raise BadInput(f"no day of the new station here yet: run it first, e.g. mastaim run STATION_ARCHIVE --out "
                       f"{to_ws} --previous {from_ws} (that hands the targets over too), then mastaim handoff again",
                       file=str(to_ws), field="--to")
    rec = recorded_request(to_ws, "--to")
    changes = {"traverse": Path(traverse)} if traverse is not None else {}
    req = rebased_request(rec, previous=Path(from_ws), handoff=list(targets) if targets else None, until="report",
                          **changes)
    return run_day(req, to_ws, progress_factory=progress_factory, log=log, out_option="--to")


@dataclass
class WorkspaceStatus:
    ws: Path  # as given
    ctx: RunContext
    states: list[StageState]
    displacement: object | None  # the last displacement attempt (passed or not), on a cross-station day

    def as_dict(self) -> dict:
        doc = {"station": self.ctx.station.id, "workspace": str(self.ws),
               "stages": [{"stage": s.name, "status": s.status, "reason": s.reason, "key": s.key} for s in self.states]}
        d = self.displacement
        if d is not None:
            doc["displacement"] = {"passed": d.passed, "failed_gates": d.failed_gates, "summary": d.summary()}
        return doc


@dataclass
class TraverseStatus:
    """``mastaim status`` on a traverse folder (``mastaim traverse --out``): the traverse it holds."""

    folder: Path  # as given
    traverse: Traverse


def workspace_status(ws: Path) -> WorkspaceStatus | TraverseStatus:
    """The day's stages of a workspace; a traverse folder (``traverse.json``, no ``request.json``): its traverse."""
    from pipeline.products.artifacts import displacement_exists, load_displacement

    if (Path(ws) / TRAVERSE_FILE).is_file() and not (Path(ws) / "request.json").exists():
        return TraverseStatus(Path(ws), Traverse.load(ws, "WS"))
    ctx, states = day_status(ws)
    disp = load_displacement(ctx.ws) if ctx.previous is not None and displacement_exists(ctx.ws) else None
    return WorkspaceStatus(Path(ws), ctx, states, disp)


def traverse_of(workspaces: list[Path], out: Path, new_frames: list[str] = (), loop_closures: bool = True,
                log=lambda m: None) -> Traverse:
    """``mastaim traverse``: the stations of ``workspaces`` (in order) as one solved pose graph into
    ``out/traverse.json``; ``new_frames``: stations opening a new site frame, by id or by workspace."""
    from pipeline.inputs.station import Station

    from .out_rules import out_dir as check_out_dir
    from .traverse import build_traverse

    check_out_dir(out, *[("station workspace", w) for w in workspaces])
    by_ws = {Path(w).resolve(): w for w in workspaces}
    ids = [Station.open(recorded_request(by_ws[Path(f).resolve()], "--new-frame").station).id
           if Path(f).resolve() in by_ws else f for f in new_frames]
    return build_traverse(list(workspaces), out, new_frames=ids, loop_closures=loop_closures, log=log)
