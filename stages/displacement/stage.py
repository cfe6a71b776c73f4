"""The displacement stage (cross-station days): station B's pose in the site frame from features shared with A.

Every attempt is recorded, passed or not: the estimate where there is one, the
gates with their values and thresholds, the pairs used (``displacement.json``).
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

from pipeline.errors import TargetRefused
from pipeline.products import save_displacement
from pipeline.rover_parts import chain_part
from pipeline.runner import Digest, Stage

from .estimate import DisplacementSettings, estimate
from .features3d import StationFeatures


class DisplacementStage(Stage):
    name = "displacement"
    depends = ("stereo", "dem")

    def params(self, ctx):
        return dataclasses.asdict(DisplacementSettings())

    def inputs(self, ctx):
        prev = ctx.previous
        d = {"rover:navcam_chain": chain_part(ctx.model, ctx.station.navcam.camera_left),
             "station.yaml": ctx.station.root / "station.yaml",
             "previous:station.yaml": prev.station.root / "station.yaml",
             "previous:navcam.yaml": prev.station.root / "navcam.yaml"}
        for stage in ("stereo", "dem"):
            d[f"previous:{stage}"] = Digest(prev.stage_keys.get(stage, "missing"))
        return d

    def run(self, ctx, out: Path, progress):
        prev = ctx.previous
        A = StationFeatures(prev.station, prev.ws, ctx.model)
        B = StationFeatures(ctx.station, ctx.ws, ctx.model)
        record = {"from_station": prev.station.id, "to_station": ctx.station.id}
        try:
            d = estimate(A, B, DisplacementSettings())
            record.update(passed=True, failed_gate=None, reason=None, **d.as_dict())
        except TargetRefused as exc:
            record.update(passed=False, failed_gate=exc.check, reason=exc.reason)
        save_displacement(out, record)
        return {"passed": record["passed"], "failed_gate": record["failed_gate"], "inliers": record.get("inliers")}
