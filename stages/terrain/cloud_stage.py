"""The cloud stage: triangulate every pair, map it through the mast kinematics and the pose into site, merge, clean."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from pipeline.products import disparity_px, load_disparity16, load_rect_left, load_rectification
from pipeline.rover_parts import chain_part
from pipeline.runner import Stage
from pipeline.stereo_geometry import pixel_rays, triangulate

from .cloud import clean_cloud, write_ply


class CloudStage(Stage):
    """The merged, cleaned stereo cloud of the station in ``site``."""

    name = "cloud"
    depends = ("stereo",)

    def params(self, ctx):
        return ctx.settings.terrain.cloud.model_dump(mode="json")

    def inputs(self, ctx):
        st = ctx.station
        return {"rover:navcam_chain": chain_part(ctx.model, st.navcam.camera_left),
                "navcam.yaml": st.root / "navcam.yaml", "station.yaml": st.root / "station.yaml"}

    def run(self, ctx, out: Path, progress):
        c = ctx.settings.terrain.cloud
        rect = load_rectification(ctx.ws)
        rays = pixel_rays(rect)
        T_site_rover = ctx.station.T_site_rover()
        cam_frame = ctx.model.camera(ctx.station.navcam.camera_left).frame
        xyz, inten, sig = [], [], []
        pairs = ctx.station.navcam.pairs
        for k, p in enumerate(pairs):
            disp = disparity_px(load_disparity16(ctx.ws, p.id))
            lr = load_rect_left(ctx.ws, p.id)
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
