"""The terrain stages as small orchestration classes: stereo -> cloud -> dem."""

from __future__ import annotations

import json
import os
import threading
import time
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from pipeline.atomic import atomic_write_bytes
from pipeline.errors import BadInput
from pipeline.geotiff import write_geotiff
from pipeline.rover_model import RoverModel
from pipeline.runner import Stage
from pipeline.settings import Settings
from pipeline.station import Station

from .cloud import Cloud, read_ply, remove_outliers, voxel_mean, write_ply
from .grid import Viewpoint, dom_png, hillshade, make_grids
from .stereo import (Rectification, clean_disparity, disparity_px, load_disparity16, pixel_rays,
                     match, rectification, rectify_pair, save_disparity16, sgbm, triangulate)


@dataclass
class TerrainContext:
    """What the terrain stages read: the station, the planning rover, the settings."""

    station: Station
    model: RoverModel
    settings: Settings
    ws: "object" = None  # the Workspace (pipeline.workspace)

    def check_inputs(self) -> None:
        """Validate telemetry and every image before any stage runs (exit 2 on bad input)."""
        cam_l = self.model.camera(self.station.navcam.camera_left)
        cam_r = self.model.camera(self.station.navcam.camera_right)
        for p in self.station.navcam.pairs:
            for side, cam in (("left", cam_l), ("right", cam_r)):
                self.station.check_image(p.id, side, (cam.height_px, cam.width_px))


def _station_inputs(ctx: TerrainContext, images: bool) -> dict[str, Path]:
    """Input files of a terrain stage; stereo (images=True) does not depend on the rover pose."""
    st = ctx.station
    d = {"navcam.yaml": st.root / "navcam.yaml", "rover": ctx.model.path}
    if not images:
        d["station.yaml"] = st.root / "station.yaml"
    if images:
        for p in st.navcam.pairs:
            for side in ("left", "right"):
                d[f"navcam/{p.id}_{side}.png"] = st.image_path(p.id, side)
    return d


def _png(path: Path, img: np.ndarray) -> None:
    ok, buf = cv2.imencode(".png", img, [cv2.IMWRITE_PNG_COMPRESSION, 1])
    atomic_write_bytes(path, buf.tobytes())


def workers(n: int) -> int:
    """Threads for per-pair work: ``n``, or (0) the CPUs this process may use, at most 2."""
    return n if n > 0 else max(1, min(2, len(os.sched_getaffinity(0))))


class _Matcher(threading.local):
    """One SGBM matcher per thread (a matcher keeps its work buffers between calls)."""

    def __init__(self, s):
        self.m = sgbm(s, s.downscale)


def _match_pair(rect: Rectification, matcher: _Matcher, s, pair_id: str, left_png: Path, right_png: Path,
                out: Path) -> dict:
    """Rectify and match one pair; writes disp_<id>.npy and rect_<id>_left.npy into ``out``.

    OpenCV releases the GIL, so pairs run side by side on threads."""
    imgs = [cv2.imread(str(f), cv2.IMREAD_UNCHANGED) for f in (left_png, right_png)]
    for f, img in zip((left_png, right_png), imgs):
        if img is None:
            raise BadInput("not a readable PNG image", file=str(f))
    lr, rr = rectify_pair(rect, *imgs)
    t0 = time.perf_counter()
    d = match(matcher.m, lr, rr, s)
    t_match = time.perf_counter() - t0
    removed = clean_disparity(d, lr, rr, s)
    save_disparity16(out, pair_id, d)
    np.save(out / f"rect_{pair_id}_left.npy", lr)
    return {"pair": pair_id, "sgbm_s": t_match, "valid": float(np.isfinite(d).mean()), **removed}


class StereoStage(Stage):
    """Rectify each pair from the rover model and match it with SGBM (two passes, left-right checked),
    pairs side by side on both cores."""

    name = "stereo"
    code = ("stages.terrain.stereo", "stages.terrain.stages")

    def params(self, ctx):
        return ctx.settings.terrain.stereo.model_dump(mode="json", exclude={"workers"})

    def inputs(self, ctx):
        return _station_inputs(ctx, images=True)

    def run(self, ctx, out: Path, progress):
        s = ctx.settings.terrain.stereo
        nav = ctx.station.navcam
        rect = rectification(ctx.model, nav.camera_left, nav.camera_right, s.downscale)
        matcher = _Matcher(s)
        jobs = [(p.id, ctx.station.image_path(p.id, "left"), ctx.station.image_path(p.id, "right")) for p in nav.pairs]
        n = min(workers(s.workers), len(jobs))
        threads = cv2.getNumThreads()
        if n > 1:
            cv2.setNumThreads(1)  # one core per pair: cheaper than OpenCV splitting each pair over both
        try:
            with ThreadPoolExecutor(n) as ex:
                futs = [ex.submit(_match_pair, rect, matcher, s, *j, out) for j in jobs]
                res = []
                for k, f in enumerate(futs):
                    res.append(f.result())
                    progress((k + 1) / len(jobs), f"pair {jobs[k][0]}")
        finally:
            cv2.setNumThreads(threads)
        meta = {"f_px": rect.f_px, "cx_px": rect.cx_px, "cy_px": rect.cy_px, "baseline_m": rect.baseline_m,
                "R1": rect.R1.tolist(), "size": list(rect.size), "scale": rect.scale}
        (out / "rectification.json").write_text(json.dumps(meta, indent=2))
        return {"sgbm_s": round(sum(r["sgbm_s"] for r in res), 3), "workers": n,
                "valid_fraction": [round(r["valid"], 4) for r in res],
                "removed_featureless": [r["featureless"] for r in res], "removed_border": [r["border"] for r in res],
                "removed_edge": [r["edge"] for r in res]}


def _load_rect(d: Path) -> Rectification:
    m = json.loads((d / "rectification.json").read_text())
    return Rectification(np.array(m["R1"]), m["f_px"], m["cx_px"], m["cy_px"], m["baseline_m"], None, None,
                         tuple(m["size"]), m["scale"])


class CloudStage(Stage):
    """Triangulate every pair, map it through the mast kinematics and the pose into site, merge, clean."""

    name = "cloud"
    depends = ("stereo",)
    code = ("stages.terrain.stereo", "stages.terrain.cloud", "stages.terrain.stages")

    def params(self, ctx):
        return ctx.settings.terrain.cloud.model_dump(mode="json")

    def inputs(self, ctx):
        return _station_inputs(ctx, images=False)

    def run(self, ctx, out: Path, progress):
        c = ctx.settings.terrain.cloud
        sd = ctx.ws.stage_dir("stereo")
        rect = _load_rect(sd)
        rays = pixel_rays(rect)
        T_site_rover = ctx.station.T_site_rover()
        cam_frame = ctx.model.camera(ctx.station.navcam.camera_left).frame
        thin = (c.voxel_m, c.thin_samples_per_cell) if c.thin_samples_per_cell > 0 else None
        ENU = np.array([[0.0, 1, 0], [1, 0, 0], [0, 0, -1]])  # site NED -> the cloud's (east, north, up)

        def pair_cloud(p):
            disp = disparity_px(load_disparity16(sd, p.id))
            pts, v, u, s = triangulate(rect, disp, rays, c.sigma_disparity_px, c.max_range_m, thin=thin)
            T = T_site_rover @ ctx.model.T_rover(cam_frame, p.yaw_deg, p.pitch_deg)
            R, t = (ENU @ T[:3, :3]).astype(np.float32), (ENU @ T[:3, 3]).astype(np.float32)
            grey = np.load(sd / f"rect_{p.id}_left.npy", mmap_mode="r")[v, u]
            raw = Cloud(pts @ R.T + t, grey, s)
            return len(raw), voxel_mean(raw, c.voxel_m)

        # per pair, side by side: triangulation, into site, voxel means (on the site's voxel grid; a
        # voxel two pairs share keeps one mean of each)
        pairs = ctx.station.navcam.pairs
        with ThreadPoolExecutor(workers(ctx.settings.terrain.stereo.workers)) as ex:
            parts = list(ex.map(pair_cloud, pairs))
        progress(0.6, "merge + outlier removal")
        cloud = Cloud(np.concatenate([q.xyz for _, q in parts]), np.concatenate([q.grey for _, q in parts]),
                      np.concatenate([q.sigma_z for _, q in parts]))
        n_raw = sum(k for k, _ in parts)
        del parts
        fb = rect.f_px * rect.baseline_m
        bands = tuple(z * z * c.sigma_disparity_px / fb for z in c.sor_range_bands_m)
        cleaned, fig = remove_outliers(cloud, c.sor_neighbors, c.sor_std_ratio, bands)
        fig = {"points_in": n_raw, "voxels": len(cloud), "points_out": len(cleaned)}
        write_ply(out / "cloud.ply", cleaned, ctx.station.info.site_frame)
        progress(1.0, "written")
        return fig


class DemStage(Stage):
    """Grid the cleaned cloud: DEM, DOM, counts, filled mask, sigma_z; GeoTIFFs and quicklooks."""

    name = "dem"
    depends = ("cloud",)
    code = ("stages.terrain.grid", "stages.terrain.cloud", "pipeline.geotiff")

    def params(self, ctx):
        return ctx.settings.terrain.grid.model_dump(mode="json")

    def inputs(self, ctx):
        return {"station.yaml": ctx.station.root / "station.yaml"}

    def run(self, ctx, out: Path, progress):
        gs = ctx.settings.terrain.grid
        cl = read_ply(ctx.ws.path("cloud", "cloud.ply"))
        T = ctx.station.T_site_rover()
        rover_ne = T[:2, 3]
        head = T @ np.r_[ctx.model.T_rover("mast_pitch")[:3, 3], 1.0]
        cam = ctx.model.camera(ctx.station.navcam.camera_left)
        view = Viewpoint((float(head[0]), float(head[1]), float(-head[2])), cam.fx_px / ctx.settings.terrain.stereo.downscale)
        g = make_grids(cl.xyz[:, 1], cl.xyz[:, 0], cl.xyz[:, 2], cl.grey, cl.sigma_z, gs, rover_ne, view)
        progress(0.5, "gridded")
        tags = {"station": ctx.station.id, "site_frame": ctx.station.info.site_frame}
        nan = float("nan")
        layers = [("dem.tif", g.dem, nan, "height_up_m"), ("dom.tif", g.dom, nan, "reflectance_0_1"),
                  ("count.tif", g.count, None, "points_per_cell"),
                  ("filled.tif", g.filled, None, "1_where_filled_no_measured_support"),
                  ("sigma_z.tif", g.sigma_z, nan, "expected_sigma_z_m")]
        with ThreadPoolExecutor(workers(ctx.settings.terrain.stereo.workers)) as ex:  # GDAL and the disk, side by side
            jobs = [ex.submit(write_geotiff, out / f, a, g.grid, nodata=nd, tags={**tags, "value": v}) for f, a, nd, v in layers]
            jobs.append(ex.submit(lambda: _png(out / "hillshade.png", hillshade(g.dem, g.grid.cell_m))))
            jobs.append(ex.submit(lambda: _png(out / "dom.png", dom_png(g.dom))))
            for j in jobs:
                j.result()
        progress(1.0, "written")
        valid = np.isfinite(g.dem)
        return {"cells": int(g.dem.size), "valid_cells": int(valid.sum()), "filled_cells": int(g.filled.sum())}


TERRAIN_STAGES = (StereoStage, CloudStage, DemStage)
