"""The terrain stages as small orchestration classes: stereo -> cloud -> dem."""

from __future__ import annotations

import json
import time
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from pipeline.atomic import atomic_write_bytes
from pipeline.geotiff import write_geotiff
from pipeline.rover_model import RoverModel
from pipeline.runner import Stage
from pipeline.settings import Settings
from pipeline.station import Station

from .cloud import clean_cloud, read_ply, write_ply
from .grid import dom_png, hillshade, make_grids
from .stereo import (Rectification, disparity, disparity_px, load_disparity16, pixel_rays, rectification, rectify_pair,
                     save_disparity16, sgbm, triangulate)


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


class StereoStage(Stage):
    """Rectify each pair from the rover model and match it with SGBM (left-right checked)."""

    name = "stereo"
    code = ("stages.terrain.stereo",)

    def params(self, ctx):
        return ctx.settings.terrain.stereo.model_dump(mode="json")

    def inputs(self, ctx):
        return _station_inputs(ctx, images=True)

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


def _load_rect(d: Path) -> Rectification:
    m = json.loads((d / "rectification.json").read_text())
    return Rectification(np.array(m["R1"]), m["f_px"], m["cx_px"], m["cy_px"], m["baseline_m"], None, None,
                         tuple(m["size"]), m["scale"])


class CloudStage(Stage):
    """Triangulate every pair, map it through the mast kinematics and the pose into site, merge, clean."""

    name = "cloud"
    depends = ("stereo",)
    code = ("stages.terrain.stereo", "stages.terrain.cloud")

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
        xyz, inten, sig = [], [], []
        pairs = ctx.station.navcam.pairs
        for k, p in enumerate(pairs):
            disp = disparity_px(load_disparity16(sd, p.id))
            lr = np.load(sd / f"rect_{p.id}_left.npy")
            pts, v, u, s = triangulate(rect, disp, rays, c.sigma_disparity_px, c.max_range_m, c.thin_near_m)
            T = T_site_rover @ ctx.model.T_rover(cam_frame, p.yaw_deg, p.pitch_deg)
            xyz.append((pts @ T[:3, :3].T.astype(np.float32) + T[:3, 3].astype(np.float32)))
            inten.append(lr[v, u])
            sig.append(s)
            progress(0.6 * (k + 1) / len(pairs), f"pair {p.id}")
        xyz = np.concatenate(xyz)
        inten = np.concatenate(inten)
        sig = np.concatenate(sig)
        progress(0.65, "voxel + outlier removal")
        fb = rect.f_px * rect.baseline_m
        bands = tuple(z * z * c.sigma_disparity_px / fb for z in c.sor_range_bands_m)
        p, i, s, fig = clean_cloud(xyz, inten, sig, c.voxel_m, c.sor_neighbors, c.sor_std_ratio, bands)
        write_ply(out / "cloud.ply", p, i, s)
        progress(1.0, "written")
        return fig


class DemStage(Stage):
    """Grid the cleaned cloud: DEM, DOM, counts, hole mask, sigma_z; GeoTIFFs and quicklooks."""

    name = "dem"
    depends = ("cloud",)
    code = ("stages.terrain.grid", "pipeline.geotiff")

    def params(self, ctx):
        return ctx.settings.terrain.grid.model_dump(mode="json")

    def inputs(self, ctx):
        return {"station.yaml": ctx.station.root / "station.yaml"}

    def run(self, ctx, out: Path, progress):
        gs = ctx.settings.terrain.grid
        xyz, inten, sig = read_ply(ctx.ws.path("cloud", "cloud.ply"))
        rover_ne = ctx.station.T_site_rover()[:2, 3]
        g = make_grids(xyz, inten, sig, gs, rover_ne)
        progress(0.5, "gridded")
        tags = {"station": ctx.station.id, "site_frame": ctx.station.info.site_frame}
        write_geotiff(out / "dem.tif", g.dem, g.grid, nodata=float("nan"), tags={**tags, "value": "height_up_m"})
        write_geotiff(out / "dom.tif", g.dom, g.grid, nodata=float("nan"), tags={**tags, "value": "reflectance_0_1"})
        write_geotiff(out / "count.tif", g.count, g.grid, tags={**tags, "value": "points_per_cell"})
        write_geotiff(out / "filled.tif", g.filled, g.grid, tags={**tags, "value": "1_where_hole_filled"})
        write_geotiff(out / "sigma_z.tif", g.sigma_z, g.grid, nodata=float("nan"), tags={**tags, "value": "expected_sigma_z_m"})
        _png(out / "hillshade.png", hillshade(g.dem, g.grid.cell_m))
        _png(out / "dom.png", dom_png(g.dom))
        progress(1.0, "written")
        valid = np.isfinite(g.dem)
        return {"cells": int(g.dem.size), "valid_cells": int(valid.sum()), "filled_cells": int(g.filled.sum())}


TERRAIN_STAGES = (StereoStage, CloudStage, DemStage)
