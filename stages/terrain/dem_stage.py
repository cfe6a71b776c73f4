"""The dem stage: grid the cleaned cloud (range-adaptive local plane fits) into DEM, DOM, counts,
filled mask, sigma_z and the fit kernel of each measured node (the DEM's resolution there); GeoTIFFs
and quicklooks written side by side."""

from __future__ import annotations

from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import cv2
import numpy as np

from pipeline.files.atomic import atomic_write_bytes
from pipeline.formats.geotiff import write_geotiff
from pipeline.products.artifacts import load_rectification
from pipeline.run.runner import Stage

from .cloud import read_ply
from .grid import Viewpoint, dom_png, hillshade, lone_spikes, make_grids
from .threads import pair_threads


def _png(path: Path, img: np.ndarray) -> None:
    ok, buf = cv2.imencode(".png", img, [cv2.IMWRITE_PNG_COMPRESSION, 1])
    atomic_write_bytes(path, buf.tobytes())


def with_alpha(grey: np.ndarray, valid: np.ndarray) -> np.ndarray:
    """A grey 8-bit image as BGRA, opaque where ``valid`` and fully transparent elsewhere (nodata)."""
    img = cv2.cvtColor(grey, cv2.COLOR_GRAY2BGRA)
    img[..., 3] = np.where(valid, 255, 0).astype(np.uint8)
    return img


class DemStage(Stage):
    """DEM/DOM GeoTIFFs of the station on a site-frame grid, and their quicklooks."""

    name = "dem"
    depends = ("cloud",)

    def params(self, ctx):
        return ctx.settings.terrain.grid.model_dump(mode="json")

    def inputs(self, ctx):
        return {"station.yaml": ctx.station.root / "station.yaml"}

    def run(self, ctx, out: Path, progress):
        gs = ctx.settings.terrain.grid
        cl = read_ply(ctx.ws.path("cloud", "cloud.ply"))
        T = ctx.station.T_site_rover()
        rover_ne = T[:2, 3]
        # the navcams' viewpoint (the left camera at zero mast angles) and the matched images' focal length
        cam_frame = ctx.model.camera(ctx.station.navcam.camera_left).frame
        head = T @ np.r_[ctx.model.T_rover(cam_frame)[:3, 3], 1.0]
        view = Viewpoint((float(head[0]), float(head[1]), float(-head[2])), load_rectification(ctx.ws).f_px)
        g = make_grids(cl.xyz[:, 1], cl.xyz[:, 0], cl.xyz[:, 2], cl.grey, cl.sigma_z, gs, rover_ne, view,
                       workers=pair_threads(ctx.settings.terrain.stereo.workers))
        stray = lone_spikes(g.dem, g.sigma_z, g.grid.cell_m, gs)
        if stray.any():
            g.dem[stray] = g.dom[stray] = g.sigma_z[stray] = g.kernel_m[stray] = np.nan
            g.filled[stray] = 0
        progress(0.5, "gridded")
        # the viewpoint rides along in the tags: the pick judges a far-field gap against the pixel footprint
        tags = {"station": ctx.station.id, "site_frame": ctx.station.info.site_frame,
                "navcam_head_neu_m": ",".join(f"{x:.4f}" for x in view.head_neu_m), "navcam_f_px": f"{view.f_px:.3f}"}
        loc = ctx.station.info.location
        loc_deg = (loc.latitude_deg, loc.longitude_deg) if loc is not None else None
        nan = float("nan")
        # (file, grid, nodata, description, unit per band: UDUNITS names, "1" for dimensionless)
        layers = [("dem.tif", g.dem, nan, "height_up_m", "m"), ("dom.tif", g.dom, nan, "reflectance_0_1", "1"),
                  ("count.tif", g.count, None, "points_per_cell", "1"),
                  ("filled.tif", g.filled, None, "1_where_filled_no_measured_support", "1"),
                  ("sigma_z.tif", g.sigma_z, nan, "expected_sigma_z_m", "m"),
                  ("kernel_m.tif", g.kernel_m, nan, "fit_kernel_sigma_m_of_measured_nodes", "m")]
        with ThreadPoolExecutor(pair_threads(ctx.settings.terrain.stereo.workers)) as ex:  # GDAL and the disk, side by side
            jobs = [ex.submit(write_geotiff, out / f, a, g.grid, nodata=nd, tags={**tags, "value": v}, units=u,
                              location_deg=loc_deg) for f, a, nd, v, u in layers]
            # quicklooks: grey + alpha (alpha 0 where the DEM/DOM has no data; any grey level is ground)
            jobs.append(ex.submit(lambda: _png(out / "hillshade.png", with_alpha(hillshade(g.dem, g.grid.cell_m),
                                                                                 np.isfinite(g.dem)[::-1]))))
            jobs.append(ex.submit(lambda: _png(out / "dom.png", with_alpha(dom_png(g.dom), np.isfinite(g.dom)[::-1]))))
            for j in jobs:
                j.result()
        progress(1.0, "written")
        valid = np.isfinite(g.dem)
        return {"cells": int(g.dem.size), "valid_cells": int(valid.sum()), "filled_cells": int(g.filled.sum()),
                "lone_spikes_removed": int(stray.sum())}
