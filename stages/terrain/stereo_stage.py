"""The stereo stage: rectify each navcam pair from the rover model and match it with SGBM (two passes,
left-right checked), drop matches without information (sky, image borders, occlusion edges); pairs side
by side on the cores."""

from __future__ import annotations

import json
import threading
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import cv2
import numpy as np

from pipeline.hashing import text_sha256
from pipeline.products import save_disparity, save_rect_left, save_rectification
from pipeline.rectify import Rectification
from pipeline.rover_parts import stereo_part
from pipeline.runner import Digest, Stage

from .stereo import clean_disparity, match, rectification, rectify_pair, sgbm
from .threads import workers


class _Matcher(threading.local):
    """One SGBM matcher per thread (a matcher keeps its work buffers between calls)."""

    def __init__(self, s):
        self.m = sgbm(s, s.downscale)


def _match_pair(ctx, rect: Rectification, matcher: _Matcher, pair_id: str, out: Path) -> dict:
    """Rectify and match one pair; writes its disparity and rectified left image into ``out``."""
    s = ctx.settings.terrain.stereo
    left = ctx.station.read_image(pair_id, "left", raw=True)
    right = ctx.station.read_image(pair_id, "right", raw=True)
    lr, rr = rectify_pair(rect, left, right)
    t0 = time.perf_counter()
    d = match(matcher.m, lr, rr, s)
    t_match = time.perf_counter() - t0
    removed = clean_disparity(d, lr, rr, s)
    save_disparity(out, pair_id, d)
    save_rect_left(out, pair_id, lr)
    return {"sgbm_s": t_match, "valid": float(np.isfinite(d).mean()), **removed}


class StereoStage(Stage):
    """Rectified left images and disparities of every pair, plus the rectification."""

    name = "stereo"

    def params(self, ctx):
        return ctx.settings.terrain.stereo.model_dump(mode="json", exclude={"workers"})

    def inputs(self, ctx):
        st = ctx.station
        nav = st.navcam
        d = {"rover:navcam_stereo": stereo_part(ctx.model, nav.camera_left, nav.camera_right),
             "navcam.yaml:pairs": Digest(text_sha256(json.dumps([nav.camera_left, nav.camera_right,
                                                                   [p.id for p in nav.pairs]])))}
        for p in nav.pairs:
            for side in ("left", "right"):
                d[f"navcam/{p.id}_{side}.png"] = st.image_path(p.id, side)
        return d

    def run(self, ctx, out: Path, progress):
        s = ctx.settings.terrain.stereo
        nav = ctx.station.navcam
        rect = rectification(ctx.model, nav.camera_left, nav.camera_right, s.downscale)
        matcher = _Matcher(s)
        ids = [p.id for p in nav.pairs]
        n = max(1, min(workers(s.workers), len(ids)))
        threads = cv2.getNumThreads()
        if n > 1:
            cv2.setNumThreads(1)  # one core per pair: cheaper than OpenCV splitting each pair over both
        try:
            with ThreadPoolExecutor(n) as ex:
                futs = [ex.submit(_match_pair, ctx, rect, matcher, pid, out) for pid in ids]
                res = []
                for k, f in enumerate(futs):
                    res.append(f.result())
                    progress((k + 1) / len(ids), f"pair {ids[k]}")
        finally:
            cv2.setNumThreads(threads)
        save_rectification(out, rect)
        return {"sgbm_s": round(sum(r["sgbm_s"] for r in res), 3), "workers": n,
                "valid_fraction": [round(r["valid"], 4) for r in res],
                "removed_featureless": [r["featureless"] for r in res], "removed_border": [r["border"] for r in res],
                "removed_edge": [r["edge"] for r in res],
                "epipolar_rms_px": None if rect.residual is None else rect.residual.rms_px}
