"""The cloud stage: triangulate every pair, map it through the mast kinematics and the pose into site,
voxel means per pair (on the pair threads), merge, optional outlier removal."""

from __future__ import annotations

from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import numpy as np

from pipeline.products.artifacts import load_disparity16, load_rect_left, load_rectification
from pipeline.rover.parts import capture_part
from pipeline.run.runner import Stage
from pipeline.stereo.points import disparity_px, triangulate

from .cloud import Cloud, remove_outliers, voxel_mean, write_ply
from .threads import pair_threads

#: site NED -> the cloud's axes (east, north, up)
NED_TO_ENU = np.array([[0.0, 1, 0], [1, 0, 0], [0, 0, -1]])


class CloudStage(Stage):
    """The merged, cleaned stereo cloud of the station in ``site`` (x east, y north, z up)."""

    name = "cloud"
    depends = ("stereo",)

    def params(self, ctx):
        return ctx.settings.terrain.cloud.model_dump(mode="json")

    def inputs(self, ctx):
        st = ctx.station
        return {"rover:navcam_chain": capture_part(ctx.model, st.navcam.camera_left),
                "navcam.yaml": st.root / "navcam.yaml", "station.yaml": st.root / "station.yaml"}

    def run(self, ctx, out: Path, progress):
        c = ctx.settings.terrain.cloud
        rect = load_rectification(ctx.ws)
        T_site_rover = ctx.station.T_site_rover()
        cam_frame = ctx.model.camera(ctx.station.navcam.camera_left).frame
        thin = (c.voxel_m, c.thin_samples_per_cell) if c.thin_samples_per_cell > 0 else None

        def pair_cloud(p):
            disp = disparity_px(load_disparity16(ctx.ws, p.id))
            pts, v, u, s = triangulate(rect, disp, None, c.sigma_disparity_px, c.max_range_m, thin=thin)
            T = T_site_rover @ ctx.model.T_rover(cam_frame, p.yaw_deg, p.pitch_deg)
            R, t = (NED_TO_ENU @ T[:3, :3]).astype(np.float32), (NED_TO_ENU @ T[:3, 3]).astype(np.float32)
            grey = load_rect_left(ctx.ws, p.id)[v, u]
            raw = Cloud(pts @ R.T + t, grey, s)
            return len(raw), voxel_mean(raw, c.voxel_m)

        # per pair, side by side: triangulation, into site, voxel means (on the site's voxel grid; a
        # voxel two pairs share keeps one mean of each)
        pairs = ctx.station.navcam.pairs
        with ThreadPoolExecutor(pair_threads(ctx.settings.terrain.stereo.workers)) as ex:
            parts = list(ex.map(pair_cloud, pairs))
        progress(0.6, "merge + outlier removal")
        cloud = Cloud(np.concatenate([q.xyz for _, q in parts]), np.concatenate([q.grey for _, q in parts]),
                      np.concatenate([q.sigma_z for _, q in parts]))
        n_raw = sum(k for k, _ in parts)
        del parts
        fb = rect.f_px * rect.baseline_m
        bands = tuple(z * z * c.sigma_disparity_px / fb for z in c.sor_range_bands_m)
        cleaned, _ = remove_outliers(cloud, c.sor_neighbors, c.sor_std_ratio, bands)
        write_ply(out / "cloud.ply", cleaned, ctx.station.info.site_frame)
        progress(1.0, "written")
        return {"points_in": n_raw, "voxels": len(cloud), "points_out": len(cleaned)}
