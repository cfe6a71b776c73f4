"""The aim stage: for every picked target the flow, the visibility over the DEM, the mast solution and its error.

Same-station flow when the MSCam-to-target distance is inside the target's
allowed range; outside it the target is refused with advice on where to drive
(the cross-station flow), and the next station hands it over.  On a
cross-station day the previous station's out-of-range targets are re-aimed
through the pose the displacement stage measured; if it failed its gates, they
are refused with the failed gate as the reason.  The decision for each of the
day's own targets is :func:`.judge.judge`, the one the picking page makes too.
"""

from __future__ import annotations

from pathlib import Path

from pipeline.errors import TargetRefused
from pipeline.geometry.frames import invert_T, transform_points
from pipeline.products.artifacts import (
    load_displacement,
    load_picks,
    save_aim,
    sheet_path,
)
from pipeline.products.results import AimResult, Command, HandoffInfo, Refusal
from pipeline.rover.parts import body_part, calibration_part, chain_part
from pipeline.run.runner import Digest, Stage

from .handoff import handoff_command
from .judge import judge, with_run_block

__all__ = ["AimStage"]


class AimStage(Stage):
    name = "aim"

    def __init__(self, cross_station: bool = False, traverse=None):
        """``traverse``: the day's traverse hand-off step (wired by the day when it is given a traverse): an object
        with ``code()``, ``params(ctx)``, ``inputs(ctx)`` and ``run(ctx, skip)`` -> [(Command | Refusal, detail)]
        -- every earlier station's target within reach of this one, commanded or refused naming its chain."""
        self.cross_station = cross_station
        self.traverse = traverse
        self.depends = ("dem", "pick", "displacement") if cross_station else ("dem", "pick")

    def code(self) -> dict[str, str]:
        return {**super().code(), **(self.traverse.code() if self.traverse is not None else {})}

    def params(self, ctx):
        s = ctx.settings
        p = {"solver": s.solver.model_dump(mode="json"), "errors": s.errors.model_dump(mode="json"),
             "displacement": s.displacement.model_dump(mode="json"),
             "handoff": list(ctx.previous.handoff) if self.cross_station else [],
             "block": list(ctx.request.block) if ctx.request.block else None}
        if self.traverse is not None:
            p["traverse"] = self.traverse.params(ctx)
        return p

    def inputs(self, ctx):
        st = ctx.station
        d = {"rover:mscam": chain_part(ctx.model, ctx.model.mscam.name), "rover:body": body_part(ctx.model),
             "rover:calibration": calibration_part(ctx.model),
             "station.yaml": st.root / "station.yaml", "navcam.yaml": st.root / "navcam.yaml"}
        if self.cross_station:
            d["previous:sheet"] = sheet_path(ctx.previous.ws)
            d["previous:pick"] = Digest(ctx.previous.stage_keys.get("pick", "missing"))
            d["previous:pose"] = Digest(ctx.previous.pose_key)  # its corrected pose: the sheet's or a traverse graph's
        if self.traverse is not None:
            d.update(self.traverse.inputs(ctx))
        return d

    def run(self, ctx, out: Path, progress):
        built = ctx.built
        picks = load_picks(ctx.ws)
        res = AimResult(station=built.station.id)
        refused_at_pick = {r.target_id: r for r in picks.refused}
        n = len(ctx.targets) + (len(ctx.previous.handoff) if self.cross_station else 0)
        for k, t in enumerate(ctx.targets):  # the day's targets in their order: each a command or a refusal
            pt = picks.get(t.id)
            if pt is None:
                res.refused.append(refused_at_pick[t.id])
                continue
            decision = judge(built, pt, ctx.request.block)  # the one aim decision (the picking page's too)
            (res.commands if isinstance(decision, Command) else res.refused).append(decision)
            progress((k + 1) / max(n, 1), pt.id)
        handed: set[str] = set()
        if self.traverse is not None:  # every earlier station's target in reach (the previous one's too), through
            for decision, detail in self.traverse.run(ctx, {t.id for t in ctx.targets}):  # the traverse
                handed.add(decision.target_id)
                if isinstance(decision, Command):
                    res.commands.append(decision)
                    res.handed_over.append(decision.target_id)
                    res.relocalised[decision.target_id] = detail
                else:
                    res.refused.append(decision)
        if self.cross_station:  # the previous station's other targets (out of reach: refused, with where to drive)
            self._handoff(ctx, res, skip=handed)
        frame = ctx.station.info.site_frame  # the sheet restates every site point in the station's site frame
        res.commands = [c.model_copy(update={"frame": frame}) for c in res.commands]
        save_aim(out, res)
        return {"commands": len(res.commands), "refused": len(res.refused), "handed_over": len(res.handed_over)}

    def _handoff(self, ctx, res: AimResult, skip: set[str] = frozenset()) -> None:
        prev = ctx.previous
        rec = load_displacement(ctx.ws)
        # the previous station arrives at its corrected pose (its sheet's, or a traverse graph's) with its picks
        # moved there (PreviousStation.of): both are in the frame the displacement used, so T_prev is the identity
        T_prev = prev.T_site_rover @ invert_T(prev.station.T_site_rover())
        for tid in [t for t in prev.handoff if t not in skip]:
            pt = with_run_block(prev.picks.get(tid), ctx.request.block)
            if pt is None:
                res.refused.append(Refusal(target_id=tid, check="catalogue", reason=f"station {prev.station.id} has no pick "
                                           f"of {tid!r} to hand over (picked: {[p.id for p in prev.picks.picked]})"))
                continue
            if not rec.passed:
                res.refused.append(Refusal(target_id=tid, check=f"displacement:{rec.failed_gates[0]}", reason=rec.reason,
                                           advice="no command: the cross-station displacement failed its gates"))
                continue
            try:
                cmd, loc = handoff_command(ctx.built, pt, transform_points(T_prev, pt.p_site), rec.T_site_rover, rec.cov)
                res.commands.append(cmd.model_copy(update={"handoff": HandoffInfo(
                    via="displacement", from_station=prev.station.id,
                    chain=f"{prev.station.id} -[registration]-> {ctx.station.id} (the day's displacement)")}))
                res.handed_over.append(tid)
                res.relocalised[tid] = loc.detail
            except TargetRefused as exc:
                res.refused.append(Refusal.of(exc))
