"""The stereo stage: rectify each navcam pair from the rover model and match it with SGBM (left-right checked)."""

from __future__ import annotations

import json
import time
from pathlib import Path

import numpy as np

from pipeline.hashing import text_sha256
from pipeline.products import save_disparity, save_rect_left, save_rectification
from pipeline.rover_parts import stereo_part
from pipeline.runner import Digest, Stage

from .stereo import disparity, rectification, rectify_pair, sgbm


class StereoStage(Stage):
    """Rectified left images and disparities of every pair, plus the rectification."""

    name = "stereo"

    def params(self, ctx):
        return ctx.settings.terrain.stereo.model_dump(mode="json")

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
        matcher = sgbm(s, s.downscale)
        t_match = 0.0
        valid = []
        for k, p in enumerate(nav.pairs):
            left = ctx.station.read_image(p.id, "left", raw=True)
            right = ctx.station.read_image(p.id, "right", raw=True)
            lr, rr = rectify_pair(rect, left, right)
            t0 = time.perf_counter()
            d = disparity(matcher, lr, rr)
            t_match += time.perf_counter() - t0
            save_disparity(out, p.id, d)
            save_rect_left(out, p.id, lr)
            valid.append(float(np.isfinite(d).mean()))
            progress((k + 1) / len(nav.pairs), f"pair {p.id}")
        save_rectification(out, rect)
        return {"sgbm_s": round(t_match, 3), "valid_fraction": valid,
                "epipolar_rms_px": None if rect.residual is None else rect.residual.rms_px}
