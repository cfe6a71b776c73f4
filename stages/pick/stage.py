"""The pick stage: every target of the day resolved to a site point with its sigma, or refused."""

from __future__ import annotations

from pathlib import Path

from pipeline.errors import TargetRefused
from pipeline.products.artifacts import save_picks
from pipeline.products.results import PickResult, Refusal
from pipeline.rover.parts import capture_part
from pipeline.run.runner import Digest, Stage

from .picking import pick


class PickStage(Stage):
    """Targets of the targets file -> ``picks.json`` (points in the station's telemetry site frame)."""

    name = "pick"
    depends = ("stereo", "dem")

    def params(self, ctx):
        return {"force": ctx.request.force, "pick": ctx.settings.pick.model_dump(mode="json")}

    def inputs(self, ctx):
        st = ctx.station
        d = {"rover:navcam_chain": capture_part(ctx.model, st.navcam.camera_left),
             "station.yaml": st.root / "station.yaml", "navcam.yaml": st.root / "navcam.yaml"}
        d["targets"] = ctx.targets_path if ctx.targets_path is not None else Digest("none")
        return d

    def run(self, ctx, out: Path, progress):
        terrain = ctx.terrain()
        res = PickResult(station=ctx.station.id)
        for k, t in enumerate(ctx.targets):
            try:
                res.picked.append(pick(t, ctx.station, ctx.ws, ctx.model, terrain, force=ctx.request.force,
                                         settings=ctx.settings.pick))
            except TargetRefused as exc:
                res.refused.append(Refusal.of(exc))
            progress((k + 1) / max(len(ctx.targets), 1), t.id)
        save_picks(out, res)
        return {"picked": len(res.picked), "refused": len(res.refused)}
