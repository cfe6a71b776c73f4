"""The stereo stage: rectify each navcam pair from the rover model and match it with SGBM (two passes,
left-right checked), refine the sub-pixel part (``subpixel``: SGBM's own locks to whole pixels), drop
matches without information (featureless, noise matched to noise, image borders, occlusion
edges); pairs side by side on the cores."""

from __future__ import annotations

import json
import threading
import time
from concurrent.futures import ThreadPoolExecutor, as_completed
from pathlib import Path

import cv2
import numpy as np

from pipeline.files.hashing import text_sha256
from pipeline.products.artifacts import save_disparity, save_rect_left, save_rectification
from pipeline.rover.parts import stereo_part
from pipeline.run.runner import Digest, Stage
from pipeline.stereo.rectify import Rectification, rectification, rectify_pair

from .epipolar import align_pair
from .stereo import SUBPIXEL_ROUNDING_PX, clean_disparity, combine_passes, sgbm, sgbm_pass
from .subpixel import refine
from .threads import pair_threads


class _Matcher(threading.local):
    """One SGBM matcher per thread (a matcher keeps its work buffers between calls)."""

    def __init__(self, s):
        self.m = sgbm(s, s.downscale)


class _Pair:
    """One pair's work, shared by its SGBM passes (two with ``flip_pass``), which run as separate tasks
    so that an odd number of pairs still keeps both cores busy: the images are read and rectified once,
    by the first pass to start; the last pass to finish combines, cleans and writes."""

    def __init__(self, pair_id: str, passes: int):
        self.id, self.passes = pair_id, passes
        self.lock = threading.Lock()
        self.images: tuple[np.ndarray, np.ndarray] | None = None
        self.done: dict[bool, np.ndarray] = {}
        self.sgbm_s = 0.0
        self.epipolar: dict | None = None
        self.row_model_px = (0.0, 0.0, 0.0)  # the residual row offset left after the epipolar step

    def rectified(self, ctx, rect: Rectification) -> tuple[np.ndarray, np.ndarray]:
        with self.lock:
            if self.images is None:
                st = ctx.station
                raw_right = st.read_image(self.id, "right", raw=True)
                lr, rr = rectify_pair(rect, st.read_image(self.id, "left", raw=True), raw_right)
                rr, al = align_pair(rect, lr, rr, raw_right)  # residual row offset measured, corrected > 0.2 px
                self.images, self.epipolar = (lr, rr), al.as_dict()
                # measured but not corrected (below the threshold): the sub-pixel refinement follows it
                self.row_model_px = (0.0, 0.0, 0.0) if al.corrected else al.model_px
            return self.images


def _run_pass(ctx, rect: Rectification, matcher: _Matcher, pair: _Pair, flipped: bool, out: Path) -> dict | None:
    """One SGBM pass of ``pair``; the pair's last pass also combines, cleans and writes its disparity and
    rectified left image into ``out`` and returns the pair's figures (None from the other pass)."""
    s = ctx.settings.terrain.stereo
    lr, rr = pair.rectified(ctx, rect)
    t0 = time.perf_counter()
    d = sgbm_pass(matcher.m, lr, rr, flipped)
    dt = time.perf_counter() - t0
    with pair.lock:
        pair.done[flipped] = d
        pair.sgbm_s += dt
        if len(pair.done) < pair.passes:
            return None
    d = combine_passes(pair.done[False], pair.done[True], s) if pair.passes == 2 else pair.done[False]
    t0 = time.perf_counter()
    d, sub = refine(d, lr, rr, s.subpixel_window_px, pair.row_model_px,
                    matcher.m.getMinDisparity() - SUBPIXEL_ROUNDING_PX)
    sub_s = time.perf_counter() - t0
    removed = clean_disparity(d, lr, rr, s)
    save_disparity(out, pair.id, d)
    save_rect_left(out, pair.id, lr)
    pair.images, pair.done = None, {}
    return {"sgbm_s": pair.sgbm_s, "subpixel_s": sub_s, "subpixel": sub.as_dict(),
            "valid": float(np.isfinite(d).mean()), "epipolar": pair.epipolar, **removed}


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
        npass = 2 if s.flip_pass else 1
        n = max(1, min(pair_threads(s.workers), len(ids) * npass))
        pairs = [_Pair(pid, npass) for pid in ids]
        # the passes in groups of n pairs: every pair's first pass, then their second passes (each pair's
        # images read once, by one thread, while the others read theirs)
        order = [(p, f) for k in range(0, len(pairs), n) for f in (False, True)[:npass] for p in pairs[k:k + n]]
        threads = cv2.getNumThreads()
        if n > 1:
            cv2.setNumThreads(1)  # one core per pass: cheaper than OpenCV splitting each pass over both
        try:
            with ThreadPoolExecutor(n) as ex:
                futs = {ex.submit(_run_pass, ctx, rect, matcher, p, f, out): p.id for p, f in order}
                res = {}
                for f in as_completed(futs):
                    r = f.result()
                    if r is not None:
                        res[futs[f]] = r
                        progress(len(res) / len(ids), f"pair {futs[f]}")
        finally:
            cv2.setNumThreads(threads)
        res = [res[pid] for pid in ids]
        save_rectification(out, rect)
        return {"sgbm_s": round(sum(r["sgbm_s"] for r in res), 3), "workers": n,
                "subpixel_s": round(sum(r["subpixel_s"] for r in res), 3), "subpixel": [r["subpixel"] for r in res],
                "valid_fraction": [round(r["valid"], 4) for r in res],
                "removed_featureless": [r["featureless"] for r in res], "removed_border": [r["border"] for r in res],
                "removed_edge": [r["edge"] for r in res],
                "removed_uncorrelated": [r["uncorrelated"] for r in res],
                "epipolar_rms_px": None if rect.residual is None else rect.residual.rms_px,
                "epipolar_alignment": [r["epipolar"] for r in res]}
