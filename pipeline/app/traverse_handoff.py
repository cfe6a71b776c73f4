"""Hand-off across a traverse (issue 30 items 4 and 5): a target catalogued at any earlier station handed to
station k, wired here.

    handoffs_to(TRAVERSE_DIR, "H")            -> TraverseHandoffs (DIR/handoffs/H.json)
    handoff_target(tr, picked, "A", "H")      -> HandoffDecision  (one target, e.g. a pick made elsewhere)
    TraverseHandoffStep(DIR)                  -> the same hand-offs inside a day's aim stage (the day wires it:
                                                 ``mastaim run ST --previous WS --traverse DIR``), onto its sheet

For each target: the best connection of its station i to k (:func:`pipeline.traverse.handoff.best_connection`:
the pose graph's joint marginal, a registration of the traverse, or one made here when the two stations are
within ``register_radius_m`` and have none), the target and station k's pose moved into k's site frame through
it, and the decision of :func:`stages.aim.handoff.traverse_handoff_command` (the target re-identified on k's
DOM; refused, naming the chain, when its 3-sigma does not fit its block).  Which targets: every earlier
station's out-of-range refusals (science_range) not commanded at a station after it, whose horizontal distance
from k is within their allowed range (the others are listed as out of reach).
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from pydantic import BaseModel, ConfigDict

from pipeline.errors import BadInput, TargetRefused
from pipeline.files.atomic import atomic_write_text
from pipeline.geometry.frames import invert_T, transform_points
from pipeline.products.artifacts import (
    load_picks,
    load_sheet,
    picks_exist,
    sheet_exists,
)
from pipeline.products.context import BuiltStation
from pipeline.products.results import Command, HandoffInfo, PickedTarget, Refusal
from pipeline.products.terrain import TerrainProducts
from pipeline.traverse.handoff import Connection, best_connection
from pipeline.traverse.model import Traverse
from pipeline.traverse.uncertain import relative
from stages.aim.handoff import traverse_handoff_command
from stages.aim.reidentify import DEFAULT_REID, ReidSettings

HANDOFFS_DIR = "handoffs"


class TraverseHandoffs(BaseModel):
    """The hand-offs to one station of a traverse (``DIR/handoffs/<station>.json``)."""

    model_config = ConfigDict(extra="forbid")
    schema_id: str = "mastaim.traverse_handoffs/1"
    to_station: str
    frame: str  # the site frame the commands' site coordinates are in (the station's)
    commands: list[Command] = []
    refused: list[Refusal] = []
    detail: dict[str, dict] = {}  # per target: from_station, connection (chain, kind, sigma), candidates, position
    out_of_reach: dict[str, str] = {}  # target id -> why it is not handed to this station


@dataclass
class HandoffDecision:
    target_id: str
    from_station: str
    to_station: str
    decision: Command | Refusal
    connection: Connection
    candidates: list[Connection] = field(default_factory=list)
    position: dict = field(default_factory=dict)  # how the position was found (re-identified or catalogue)

    def summary(self) -> dict:
        c = self.connection
        sig = np.sqrt(np.clip(np.diag(c.cov6), 0, None))
        return {"from_station": self.from_station, "chain": c.text, "kind": c.kind, "stations": list(c.chain),
                "sigma_position_m": float(np.linalg.norm(sig[3:])), "sigma_heading_deg": c.sigma_heading_deg,
                "candidates": [{"kind": x.kind, "chain": x.text} for x in self.candidates],
                "position": self.position}


def built_station(ws: Path) -> BuiltStation:
    """A station's workspace as its day built it (its terrain loaded on demand)."""
    from pipeline.app.opening import open_day, recorded_request

    return open_day(recorded_request(ws, "WS"), ws, out_option=None).built


def _made_registration(tr: Traverse, i: str, k: str, radius_m: float) -> list[Connection]:
    """A registration of i and k made for the hand-off when the traverse has none and they are near."""
    root = tr.frames[0].name
    if any(e.kind == "registration" and {e.from_station, e.to_station} == {i, k} for e in tr.edges):
        return []
    (Ti, _), (Tk, Ck) = tr.pose_in(i, root), tr.pose_in(k, root)
    if np.linalg.norm(Ti[:2, 3] - Tk[:2, 3]) > radius_m:
        return []
    from pipeline.app.traverse import register, usable

    rec = register(Path(tr.station(i).workspace), Ti, Path(tr.station(k).workspace), Tk, Ck)
    if not usable(rec):
        return []
    Z, C = relative(Ti, rec.T_site_rover, rec.cov)
    return [Connection(i, k, "registration", Z, C, (i, k), ("registration made for the hand-off",),
                       {"inliers": rec.inliers, "rms_px": rec.rms_px})]


def handoff_target(tr: Traverse, picked: PickedTarget, from_id: str, to_id: str, *,
                   built: BuiltStation | None = None, reid: ReidSettings | None = DEFAULT_REID,
                   register_radius_m: float = 8.0, block: tuple[int, int] | None = None) -> HandoffDecision:
    """``picked`` (made at station ``from_id``, in its telemetry frame: its DEM's) handed to station ``to_id``."""
    from stages.aim.judge import with_run_block

    si, sk = tr.require_station(from_id, "from_station"), tr.require_station(to_id, "--to-station")
    if [s.id for s in tr.stations].index(from_id) >= [s.id for s in tr.stations].index(to_id):
        raise BadInput(f"station {from_id!r} is not earlier than {to_id!r} in the traverse", field="--target")
    built = built or built_station(Path(sk.workspace))
    picked = with_run_block(picked, block)
    # planned in station k's own site frame (its telemetry's, which its DEM, sheet and catalogue state points in),
    # not the traverse's frame for k (another with --new-frame): station i's pose moved there through the links
    f = sk.telemetry.frame
    T_f_i, _ = tr.pose_in(from_id, f)
    T_tel_i = si.telemetry.matrix  # the pick and the DEM of station i are in its telemetry frame
    p_i = transform_points(invert_T(T_tel_i), picked.p_site)
    extra = _made_registration(tr, from_id, to_id, register_radius_m) if register_radius_m > 0 else []
    conn, cands = best_connection(tr, from_id, to_id, p_i, picked.sigma_m**2 * np.eye(3), extra)
    A = np.zeros((6, 6))
    A[:3, :3] = A[3:, 3:] = T_f_i[:3, :3]
    T_corr = T_f_i @ conn.T_i_k
    cov6 = A @ conn.cov6 @ A.T
    source = TerrainProducts.load(Path(si.workspace)) if reid is not None else None
    try:
        cmd, loc = traverse_handoff_command(built, picked, p_site=transform_points(T_f_i, p_i), T_site_rover_corr=T_corr,
                                            cov6=cov6, chain=conn.text, from_station=from_id, source_terrain=source,
                                            T_site_source_dem=T_f_i @ invert_T(T_tel_i),
                                            source_range_m=float(np.linalg.norm(p_i)), reid=reid)
        cmd = cmd.model_copy(update={"frame": f, "handoff": HandoffInfo(
            via="traverse", from_station=from_id, chain=conn.text, reidentification=loc.detail.get("reidentification"))})
        return HandoffDecision(picked.id, from_id, to_id, cmd, conn, cands, loc.detail)
    except TargetRefused as exc:
        return HandoffDecision(picked.id, from_id, to_id, Refusal.of(exc), conn, cands)


def _candidates(tr: Traverse, to_id: str) -> tuple[list[tuple[str, PickedTarget]], dict[str, str]]:
    """(station, pick) of every earlier out-of-range target not commanded since, in reach of ``to_id``; and the
    targets left out with why.  One per target id: its latest observation (an id out of range at several earlier
    stations: the latest station's pick), in the order of the stations."""
    ids = [s.id for s in tr.stations]
    k = ids.index(to_id)
    Tk = tr.pose_in(to_id, tr.frames[0].name)[0]
    out, left, seen = [], {}, set()
    for a in reversed(range(k)):  # the latest station first: its observation of an id wins
        ws = Path(tr.stations[a].workspace)
        if not (sheet_exists(ws) and picks_exist(ws)):
            continue
        picks = load_picks(ws)
        found = []
        for r in load_sheet(ws).refused:
            pt = picks.get(r.target_id)
            if r.check != "science_range" or pt is None or pt.id in seen:
                continue
            seen.add(pt.id)
            done = [ids[b] for b in range(a + 1, k) if sheet_exists(Path(tr.stations[b].workspace))
                    and load_sheet(Path(tr.stations[b].workspace)).command(pt.id) is not None]
            if done:
                left[pt.id] = f"commanded at station {done[0]} already"
                continue
            p_root = transform_points(tr.pose_in(ids[a], tr.frames[0].name)[0] @ invert_T(tr.stations[a].telemetry.matrix),
                                      pt.p_site)
            d = float(np.linalg.norm(p_root[:2] - Tk[:2, 3]))
            if d > pt.range_m[1]:
                left[pt.id] = f"{d:.1f} m from station {to_id}, beyond its allowed range {pt.range_m[1]:g} m"
                continue
            found.append((ids[a], pt))
        out[:0] = found
    return out, left


def handoffs_to(traverse_dir: str | Path, to_id: str, targets: list[str] | None = None, *,
                reid: ReidSettings | None = DEFAULT_REID, register_radius_m: float = 8.0,
                save: bool = True) -> TraverseHandoffs:
    """Every earlier target in reach handed to station ``to_id`` (or only ``targets``); written to
    ``DIR/handoffs/<to_id>.json`` (``save``)."""
    tr = Traverse.load(traverse_dir, "--traverse")
    sk = tr.require_station(to_id, "--to-station")
    built = built_station(Path(sk.workspace))
    todo, left = _candidates(tr, to_id)
    if targets is not None:
        known = {pt.id for _, pt in todo}
        missing = [t for t in targets if t not in known]
        if missing:
            raise BadInput(f"no earlier out-of-range target {missing[0]!r} in reach of station {to_id} "
                           f"({left.get(missing[0], 'not catalogued at an earlier station')})", field="--target")
        todo = [(s, pt) for s, pt in todo if pt.id in targets]
    res = TraverseHandoffs(to_station=to_id, frame=sk.telemetry.frame, out_of_reach=left)
    for sid, pt in todo:
        d = handoff_target(tr, pt, sid, to_id, built=built, reid=reid, register_radius_m=register_radius_m)
        (res.commands if isinstance(d.decision, Command) else res.refused).append(d.decision)
        res.detail[pt.id] = d.summary()
    if save:
        atomic_write_text(Path(traverse_dir) / HANDOFFS_DIR / f"{to_id}.json", res.model_dump_json(indent=1) + "\n")
    return res


def outcome(res: TraverseHandoffs, traverse_dir: str | Path, json_out: bool) -> int:
    """``mastaim traverse-handoff``: every hand-off's command or refusal (with its chain), where it was written;
    exit 3 when a target was refused."""
    from pipeline.app import render

    if json_out:
        render.print_json(res.schema_id, res.model_dump(mode="json", exclude={"schema_id"}))
    else:
        for c in res.commands:
            d = res.detail[c.target_id]
            render.out.print(f"{c.target_id}: yaw {c.mast.yaw_deg:.3f} deg, pitch {c.mast.pitch_deg:.3f} deg, "
                             f"3-sigma {max(c.aiming_error.three_sigma_px):.0f} px, from {d['from_station']} through "
                             f"{d['chain']}; {d['position'].get('reidentification', '')}", markup=False, highlight=False)
        for r in res.refused:
            render.out.print(f"{r.target_id}: REFUSED ({r.check}): {r.reason}", markup=False, highlight=False)
        for tid, why in res.out_of_reach.items():
            render.out.print(f"{tid}: not handed over ({why})", markup=False, highlight=False)
        render.out.print(f"hand-offs to {res.to_station}: {Path(traverse_dir) / HANDOFFS_DIR / (res.to_station + '.json')}",
                         markup=False, highlight=False)
    return 3 if res.refused else 0


# ------------------------------------------------------------------------------------------ in a day
def _day_station(ctx, tr: Traverse) -> tuple[Traverse, str, int]:
    """(the traverse as station k's day sees it, k's id, how many stations precede k in it).

    Station k as the traverse records it when it lists the station (by id; its workspace is this day's); else
    k added after its previous station (the one the traverse poses for the day), in that station's site frame,
    with the drive's odometry and -- when the day's displacement is a registration (:func:`usable`) -- that
    registration as edges; k's pose is the previous station's composed with the registration (else the
    odometry), its covariance with it.  The graph is not re-solved (the joint marginal is linearised there)."""
    from pipeline.app.traverse import _telemetry, usable
    from pipeline.products.artifacts import displacement_exists, load_displacement
    from pipeline.traverse.model import Edge, StationRecord, UncertainPose
    from pipeline.traverse.uncertain import compose

    sid = ctx.station.id
    if ctx.station.info.site_frame != tr.frames[0].name:  # k's commands are stated in its own telemetry frame
        raise BadInput(f"names site frame {ctx.station.info.site_frame!r}; the traverse's telemetry is in "
                       f"{tr.frames[0].name!r}", file=str(ctx.station.root / "station.yaml"), field="site_frame")
    ids = [s.id for s in tr.stations]
    if sid in ids:
        k = ids.index(sid)
        recs = list(tr.stations)
        recs[k] = recs[k].model_copy(update={"workspace": ctx.ws.root.resolve()})
        return tr.model_copy(update={"stations": recs}), sid, k
    prev_id = tr.pose_of_workspace(ctx.previous.ws.root, tr.frames[0].name)[0]
    j = ids.index(prev_id)
    sp = tr.station(prev_id)
    T_tel, C_tel = _telemetry(ctx.station)
    Zo, Co = relative(sp.telemetry.matrix, T_tel, C_tel)
    edges = [Edge(kind="odometry", from_station=prev_id, to_station=sid, pose=UncertainPose.of(f"rover:{prev_id}", Zo, Co))]
    Z, C, source = Zo, Co, f"odometry from station {prev_id} (the day's displacement is no registration)"
    if displacement_exists(ctx.ws):
        rec = load_displacement(ctx.ws)
        if usable(rec):
            Z, C = relative(ctx.previous.T_site_rover, rec.T_site_rover, rec.cov)
            edges.append(Edge(kind="registration", from_station=prev_id, to_station=sid,
                              pose=UncertainPose.of(f"rover:{prev_id}", Z, C),
                              detail={"workspace": str(ctx.ws.root), "made_by": "day", "inliers": rec.inliers,
                                      "rms_px": rec.rms_px}))
            source = f"the day's displacement from station {prev_id}"
    T, Cp = compose(*tr.pose_in(prev_id, sp.frame), Z, C)
    me = StationRecord(id=sid, workspace=ctx.ws.root.resolve(), station=ctx.station.root.resolve(), frame=sp.frame,
                       telemetry=UncertainPose.of(tr.frames[0].name, T_tel, C_tel), pose=UncertainPose.of(sp.frame, T, Cp),
                       source=source)
    return (tr.model_copy(update={"stations": [*tr.stations[:j + 1], me], "edges": [*tr.edges, *edges]}), sid, j + 1)


class TraverseHandoffStep:
    """The traverse's hand-offs to one station's day, run by its aim stage (wired by :mod:`pipeline.app.day` when
    the day is given ``--traverse DIR``): every earlier station's out-of-range target not commanded since and in
    reach of this station, handed over by :func:`handoff_target` -- the code ``mastaim traverse-handoff`` runs --
    commanded or refused (the reason naming the chain).  Keys: the traverse's records the hand-off reads (site
    frames, links, stations, edges) and the earlier stations' products (sheet, picks, DEM, features)."""

    def __init__(self, traverse_dir: str | Path, reid: ReidSettings | None = DEFAULT_REID,
                 register_radius_m: float = 8.0):
        self.dir = Path(traverse_dir)
        self.reid = reid
        self.register_radius_m = register_radius_m

    def code(self) -> dict[str, str]:
        from pipeline.run.codehash import module_closure

        return module_closure(__name__)

    def params(self, ctx) -> dict:
        from dataclasses import asdict

        return {"reid": asdict(self.reid) if self.reid is not None else None,
                "register_radius_m": self.register_radius_m}

    def inputs(self, ctx) -> dict:
        import hashlib

        from pipeline.run.runner import Digest
        from pipeline.run.workspace import Workspace

        tr = Traverse.load(self.dir, "--traverse")
        # the records, not where they are kept: a replayed traverse (its workspaces elsewhere) keys the same
        recs = tr.model_dump(mode="json", include={"frames", "links", "stations", "edges"},
                             exclude={"stations": {"__all__": {"workspace", "station"}}})
        for e in recs["edges"]:
            e["detail"] = {k: v for k, v in e["detail"].items() if k != "workspace"}
        out = {"traverse:records": Digest(hashlib.sha256(json.dumps(recs, sort_keys=True).encode()).hexdigest())}
        ids = [s.id for s in tr.stations]
        if ctx.station.id in ids:
            earlier = tr.stations[:ids.index(ctx.station.id)]
        else:
            prev = tr.pose_of_workspace(ctx.previous.ws.root, tr.frames[0].name)[0]
            earlier = tr.stations[:ids.index(prev) + 1]
        for s in earlier:  # their products by their stages' keys (the sheet's refusals, the picks, DEM/DOM, features)
            w = Workspace(s.workspace)
            for st in ("sheet", "pick", "dem", "features"):
                out[f"traverse:{s.id}:{st}"] = Digest((w.manifest(st) or {}).get("key", "missing"))
        return out

    def run(self, ctx, skip: set[str]) -> list[tuple[Command | Refusal, dict]]:
        """(command or refusal, detail) of every hand-off to the day's station; targets in ``skip`` (the day's
        own, those its displacement hands over) are left out."""
        tr, k, _ = _day_station(ctx, Traverse.load(self.dir, "--traverse"))
        todo, _ = _candidates(tr, k)
        out, seen = [], set(skip)
        for sid, pt in reversed(todo):  # a target picked again later: its latest pick
            if pt.id in seen:
                continue
            seen.add(pt.id)
            d = handoff_target(tr, pt, sid, k, built=ctx.built, reid=self.reid,
                               register_radius_m=self.register_radius_m, block=ctx.request.block)
            out.append((d.decision, d.summary()))
        return out[::-1]
