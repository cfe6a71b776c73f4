"""GeoTIFF rasters on a local site-frame grid (rasterio).

Grids in memory are indexed ``[i, j]`` with i along site north (ascending) and
j along site east (ascending); node (i, j) is at north = north0 + i*cell,
east = east0 + j*cell.  On disk the raster is north-up (row 0 = northmost) with
x = east and y = north in metres of the local ``site`` frame; node centres are
pixel centres.  No planetary CRS is attached; the frame is named in the tags.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
import rasterio
from rasterio.transform import Affine

from .atomic import atomic_path
from .errors import BadInput


@dataclass(frozen=True)
class GridSpec:
    """A regular site grid: origin node (north0, east0), cell size, shape (n_north, n_east)."""

    north0_m: float
    east0_m: float
    cell_m: float
    n_north: int
    n_east: int

    @property
    def north(self) -> np.ndarray:
        return self.north0_m + self.cell_m * np.arange(self.n_north)

    @property
    def east(self) -> np.ndarray:
        return self.east0_m + self.cell_m * np.arange(self.n_east)

    def transform(self) -> Affine:
        top = self.north0_m + self.cell_m * (self.n_north - 1)
        return Affine(self.cell_m, 0.0, self.east0_m - self.cell_m / 2, 0.0, -self.cell_m, top + self.cell_m / 2)

    def ij_of(self, north, east):
        """Fractional (i, j) grid coordinates of site points."""
        return (np.asarray(north) - self.north0_m) / self.cell_m, (np.asarray(east) - self.east0_m) / self.cell_m


def write_geotiff(path: str | Path, data: np.ndarray, grid: GridSpec, *, nodata: float | None = None,
                  frame: str = "site", tags: dict | None = None) -> Path:
    """Write one band (or (bands, n_north, n_east)) atomically as a tiled, deflated GeoTIFF."""
    arr = np.asarray(data)
    if arr.ndim == 2:
        arr = arr[None]
    arr = arr[:, ::-1, :]  # north-up on disk
    profile = dict(driver="GTiff", width=grid.n_east, height=grid.n_north, count=arr.shape[0], dtype=arr.dtype.name,
                   transform=grid.transform(), compress="deflate", zlevel=1, tiled=True, blockxsize=256, blockysize=256)
    if arr.dtype.kind == "f":
        profile["predictor"] = 3
    if nodata is not None:
        profile["nodata"] = nodata
    with atomic_path(path) as tmp:
        with rasterio.open(tmp, "w", **profile) as ds:
            ds.write(arr)
            ds.update_tags(frame=frame, x_axis="east_m", y_axis="north_m", **{k: str(v) for k, v in (tags or {}).items()})
    return Path(path)


def read_geotiff(path: str | Path) -> tuple[np.ndarray, GridSpec, dict]:
    """Read back (array [i_north, j_east] or [band, ...], grid, tags)."""
    try:
        with rasterio.open(path) as ds:
            arr = ds.read()
            T = ds.transform
            tags = ds.tags()
            nodata = ds.nodata
    except rasterio.errors.RasterioIOError as exc:
        raise BadInput(f"cannot read GeoTIFF: {exc}", file=str(path)) from None
    cell = T.a
    n_north, n_east = arr.shape[1], arr.shape[2]
    top = T.f - cell / 2
    grid = GridSpec(top - cell * (n_north - 1), T.c + cell / 2, cell, n_north, n_east)
    arr = arr[:, ::-1, :]
    if nodata is not None:
        tags["nodata"] = nodata
    return (arr[0] if arr.shape[0] == 1 else arr), grid, tags
