"""The displacement stage (cross-station days): station B's pose in the site frame from features shared with A.

Every attempt is recorded, passed or not (``displacement.json``, a
:class:`~pipeline.products.results.DisplacementResult`): the estimate where there is
one, every gate with its value and threshold, the pairs considered and used.
A refused attempt is a committed stage too: a rerun refuses again without
recomputing while its inputs are unchanged.

The features of both stations are their ``features`` stages' products (this
day's upstream, the previous workspace's keyed in the inputs); a previous
workspace without that product (made before it existed) or with other
extraction parameters has its features extracted here instead, the same
features, only slower (the manifest's figures say which: ``features``).
"""

from __future__ import annotations

from pathlib import Path

from pipeline.products.artifacts import save_displacement
from pipeline.rover.parts import chain_part
from pipeline.run.cpu import workers
from pipeline.run.runner import Digest, Stage

from .estimate import estimate
from .features3d import StationFeatures


class DisplacementStage(Stage):
    name = "displacement"
    depends = ("stereo", "features", "dem")

    def params(self, ctx):
        return ctx.settings.displacement.model_dump(mode="json")

    def inputs(self, ctx):
        prev = ctx.previous
        d = {"rover:navcam_chain": chain_part(ctx.model, ctx.station.navcam.camera_left),
             "station.yaml": ctx.station.root / "station.yaml",
             "previous:station.yaml": prev.station.root / "station.yaml",
             "previous:navcam.yaml": prev.station.root / "navcam.yaml"}
        for stage in ("stereo", "features", "dem"):
            d[f"previous:{stage}"] = Digest(prev.stage_keys.get(stage, "missing"))
        return d

    def run(self, ctx, out: Path, progress):
        s = ctx.settings.displacement
        prev = ctx.previous
        A, B = (StationFeatures(st, ws, ctx.model, s.max_features, s.feature_downscale, s.sigma_disp_px)
                for st, ws in ((prev.station, prev.ws), (ctx.station, ctx.ws)))
        res = estimate(A, B, s, workers=workers("MASTAIM_DISPLACEMENT_WORKERS"))
        save_displacement(out, res)
        return {"passed": res.passed, "failed_gates": res.failed_gates, "inliers": res.inliers,
                "summary": res.summary(), "features": {"previous": A.source, "this": B.source}}
