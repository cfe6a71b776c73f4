"""The stereo stage: rectify each navcam pair from the rover model and match it with SGBM (left-right checked)."""

from __future__ import annotations

import json
import time
from pathlib import Path

import numpy as np

from pipeline.hashing import text_sha256
from pipeline.rover_parts import stereo_part
from pipeline.runner import Digest, Stage

from .stereo import disparity, rectification, rectify_pair, save_disparity16, sgbm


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
            save_disparity16(out, p.id, d)
            np.save(out / f"rect_{p.id}_left.npy", lr)
            valid.append(float(np.isfinite(d).mean()))
            progress((k + 1) / len(nav.pairs), f"pair {p.id}")
        meta = {"f_px": rect.f_px, "cx_px": rect.cx_px, "cy_px": rect.cy_px, "baseline_m": rect.baseline_m,
                "R1": rect.R1.tolist(), "size": list(rect.size), "scale": rect.scale}
        (out / "rectification.json").write_text(json.dumps(meta, indent=2))
        return {"sgbm_s": round(t_match, 3), "valid_fraction": valid}
