"""The dem stage: grid the cleaned cloud into DEM, DOM, counts, hole mask, sigma_z; GeoTIFFs and quicklooks."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np

from pipeline.atomic import atomic_write_bytes
from pipeline.geotiff import write_geotiff
from pipeline.runner import Stage

from .cloud import read_ply
from .grid import dom_png, hillshade, make_grids


def _png(path: Path, img: np.ndarray) -> None:
    ok, buf = cv2.imencode(".png", img, [cv2.IMWRITE_PNG_COMPRESSION, 1])
    atomic_write_bytes(path, buf.tobytes())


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
