"""The features stage: every navcam pair's SIFT keypoints with their 3-D points, once per station."""

from __future__ import annotations

import time
from pathlib import Path

from pipeline.products.artifacts import save_features
from pipeline.products.features import FeatureMaker, compute_pairs, params_of, product_inputs
from pipeline.run.cpu import workers
from pipeline.run.runner import Stage


class FeaturesStage(Stage):
    """Left images and the committed stereo -> ``features_<pair>.npz`` per pair and ``features.json``."""

    name = "features"
    depends = ("stereo",)

    def params(self, ctx):
        return params_of(ctx.settings.displacement).as_dict()

    def inputs(self, ctx):
        return product_inputs(ctx.station, ctx.model)  # the images are the stereo stage's (upstream)

    def run(self, ctx, out: Path, progress):
        t0 = time.perf_counter()
        maker = FeatureMaker(ctx.station, ctx.ws, ctx.model, params_of(ctx.settings.displacement))
        jobs = [(maker, p.id) for p in ctx.station.navcam.pairs]
        done, on_worker = compute_pairs(jobs, workers("MASTAIM_DISPLACEMENT_WORKERS"))
        pairs = [done[j] for j in jobs]
        save_features(out, maker.params, maker.rect.size, pairs)
        progress(1.0, f"{len(pairs)} pairs")
        return {"pairs": len(pairs), "keypoints": sum(len(p) for p in pairs),
                "with_point": sum(int(p.valid.sum()) for p in pairs), "on_second_process": on_worker,
                "seconds": round(time.perf_counter() - t0, 2)}
