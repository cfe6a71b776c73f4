"""Cloud-Optimized GeoTIFF rasters on a local site-frame grid (rasterio, GDAL's COG driver).

Grids in memory are indexed ``[i, j]`` with i along site north (ascending) and
j along site east (ascending); node (i, j) is at north = north0 + i*cell,
east = east0 + j*cell.  On disk the raster is north-up (row 0 = northmost) with
x = east and y = north in metres of the local ``site`` frame; node centres are
pixel centres.  Every file is a COG (tiled, internal overviews, IFDs before the
data) with band descriptions, units and nodata, and the site frame in its tags
(``site_frame``, ``site_frame_definition``, ``x_axis`` = east_m, ``y_axis`` =
north_m, ``xy_units`` = metre).

The CRS: when the site's areographic location is known, a transverse Mercator
projection on the IAU 2015 Mars sphere (IAU_2015:49900, planetocentric, east
longitude) with its natural origin at the site-frame origin and no false
easting/northing, so raster x/y stay site east/north metres and GDAL, rasterio and
QGIS place the raster on Mars.  Without a location the file has no CRS: the site
frame is tied to nothing a CRS can name (an engineering CRS, WKT ``LOCAL_CS``,
only restates "metres east/north of some point"), and such a CRS breaks the
field's commonest command: rasterio's ``rio info`` converts the centre of every
CRS'd raster to Earth longitude/latitude (``DatasetBase.lnglat``, rasterio 1.4.4
and 1.5.2), which PROJ cannot do from a local frame, and stops in a traceback.
Without a CRS ``rio info``, ``rio bounds --projected``, ``gdalinfo`` and GDAL's
tools read the metres, and QGIS opens the layer as one of unknown CRS; the tags
say which frame the metres are in.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
import rasterio
from rasterio.crs import CRS
from rasterio.transform import Affine

from pipeline.errors import BadInput
from pipeline.files.atomic import atomic_path

BLOCK_PX = 256
SITE_FRAME_DEFINITION = ("local site frame (mastaim README, Conventions): X north, Y east, Z down (NED), metres, "
                         "origin a chosen surface point; raster x = east_m, y = north_m, north-up; heights are up = -Z")
_UNIT_SUFFIX = {"_m": "m", "_deg": "deg", "_px": "px", "_m2": "m2", "_s": "s"}


#: The IAU 2015 Mars sphere (IAU_2015:49900): planetocentric latitude, east longitude, radius 3396190 m.
MARS_2015_SPHERE = "IAU_2015:49900"


def site_crs(frame: str = "site", location_deg: tuple[float, float] | None = None) -> CRS | None:
    """CRS of the site frame's east/north metres: ``None`` without ``location_deg`` (see the module's
    docstring: the frame is in the file's tags); with ``location_deg`` = (planetocentric latitude, east
    longitude) of the site-frame origin in degrees (IAU Mars 2015), a transverse Mercator on the IAU 2015
    Mars sphere centred there (scale 1, no false origin), whose base geographic CRS is IAU_2015:49900.
    """
    if location_deg is None:
        return None
    name = str(frame).replace('"', "'")
    lat, lon = (float(v) for v in location_deg)
    base = CRS.from_string(MARS_2015_SPHERE).to_wkt(version="WKT2_2019")
    return CRS.from_wkt(
        f'PROJCRS["{name} (mastaim site frame; transverse Mercator at {lat:.6f} N {lon:.6f} E, Mars 2015 sphere)",'
        f'{base.replace("GEOGCRS[", "BASEGEOGCRS[", 1)},'
        'CONVERSION["site-frame origin",METHOD["Transverse Mercator",ID["EPSG",9807]],'
        f'PARAMETER["Latitude of natural origin",{lat!r},ANGLEUNIT["degree",0.0174532925199433]],'
        f'PARAMETER["Longitude of natural origin",{lon!r},ANGLEUNIT["degree",0.0174532925199433]],'
        'PARAMETER["Scale factor at natural origin",1,SCALEUNIT["unity",1]],'
        'PARAMETER["False easting",0,LENGTHUNIT["metre",1]],PARAMETER["False northing",0,LENGTHUNIT["metre",1]]],'
        'CS[Cartesian,2],AXIS["easting (E)",east,ORDER[1],LENGTHUNIT["metre",1]],'
        'AXIS["northing (N)",north,ORDER[2],LENGTHUNIT["metre",1]]]')


def _per_band(value, n: int, what: str) -> list:
    if value is None or isinstance(value, str):
        return [value] * n
    vals = list(value)
    if len(vals) != n:
        raise ValueError(f"{len(vals)} {what} for {n} bands")
    return vals


def _unit_of(description: str | None) -> str:
    """Unit from a unit-suffixed name (``height_up_m`` -> ``m``); ``1`` (dimensionless) otherwise."""
    for suf, unit in _UNIT_SUFFIX.items():
        if description and description.endswith(suf):
            return unit
    return "1"


def default_nodata(dtype) -> float | int:
    """NaN for floats, the largest value for unsigned and the smallest for signed integers."""
    dt = np.dtype(dtype)
    if dt.kind == "f":
        return float("nan")
    if dt.kind in "ub":
        return int(np.iinfo(np.uint8 if dt.kind == "b" else dt).max)
    return int(np.iinfo(dt).min)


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
                  frame: str = "site", tags: dict | None = None, description=None, units=None,
                  location_deg: tuple[float, float] | None = None) -> Path:
    """Write one band (or (bands, n_north, n_east)) atomically as a Cloud-Optimized GeoTIFF.

    ``frame`` names the site frame (the CRS; ``tags['site_frame']`` wins over the
    default ``site``); ``nodata`` defaults to :func:`default_nodata` of the dtype;
    ``description`` and ``units`` (one, or one per band) default to ``tags['value']``
    and the unit its suffix names (``_m`` -> m, ...); ``location_deg`` (planetocentric
    latitude, east longitude of the site-frame origin, IAU Mars 2015) gives the file a
    CRS, a Mars projection (:func:`site_crs`); without it the file has none.
    """
    arr = np.asarray(data)
    if arr.ndim == 2:
        arr = arr[None]
    if arr.dtype == bool:
        arr = arr.astype(np.uint8)
    arr = np.ascontiguousarray(arr[:, ::-1, :])  # north-up on disk
    tags = {k: str(v) for k, v in (tags or {}).items()}
    site = tags.get("site_frame", frame) if frame == "site" else frame
    nodata = default_nodata(arr.dtype) if nodata is None else nodata
    n = arr.shape[0]
    desc = _per_band(description if description is not None else tags.get("value"), n, "descriptions")
    unit = _per_band(units, n, "units")
    unit = [u if u is not None else _unit_of(d) for u, d in zip(unit, desc)]
    profile = dict(driver="COG", width=grid.n_east, height=grid.n_north, count=n, dtype=arr.dtype.name,
                   crs=site_crs(site, location_deg), transform=grid.transform(), nodata=nodata, compress="deflate", level=1,
                   blocksize=BLOCK_PX, predictor="YES",
                   overview_resampling="average" if arr.dtype.kind == "f" else "nearest")
    with atomic_path(path) as tmp:
        with rasterio.open(tmp, "w", **profile) as ds:
            ds.write(arr)
            for b in range(n):
                if desc[b]:
                    ds.set_band_description(b + 1, desc[b])
                ds.set_band_unit(b + 1, unit[b])
            ds.update_tags(**{"frame": frame, "site_frame": site, "site_frame_definition": SITE_FRAME_DEFINITION,
                              "x_axis": "east_m", "y_axis": "north_m", "xy_units": "metre", **tags})
            if location_deg is not None:
                ds.update_tags(site_origin_areographic_deg=f"{float(location_deg[0])!r} N {float(location_deg[1])!r} E "
                                                           "(planetocentric, IAU Mars 2015)")
    return Path(path)


def read_geotiff(path: str | Path) -> tuple[np.ndarray, GridSpec, dict]:
    """Read back (array [i_north, j_east] or [band, ...], grid, tags)."""
    try:
        with rasterio.open(path) as ds:
            arr = ds.read()
            T = ds.transform
            tags = ds.tags()
            nodata = ds.nodata
            descriptions, units = ds.descriptions, ds.units
    except rasterio.errors.RasterioIOError as exc:
        raise BadInput(f"cannot read GeoTIFF: {exc}", file=str(path)) from None
    cell = T.a
    n_north, n_east = arr.shape[1], arr.shape[2]
    top = T.f - cell / 2
    grid = GridSpec(top - cell * (n_north - 1), T.c + cell / 2, cell, n_north, n_east)
    arr = arr[:, ::-1, :]
    if nodata is not None:
        tags["nodata"] = nodata
    tags["descriptions"], tags["units"] = list(descriptions), list(units)
    return (arr[0] if arr.shape[0] == 1 else arr), grid, tags


def cog_layout_errors(path: str | Path) -> list[str]:
    """What keeps ``path`` from being a Cloud-Optimized GeoTIFF; [] when it is one.

    The checks of GDAL's ``validate_cloud_optimized_geotiff.py``: a GeoTIFF with
    internal overviews (required here whenever the raster exceeds one block),
    the main image and every overview tiled, the ghost header announcing
    ``LAYOUT=IFDS_BEFORE_DATA``, the main IFD within the first 300 bytes and the
    overview IFDs after it in order, every IFD before the image data, and the data
    of each level after that of the next smaller overview (the main image last).
    """
    errors: list[str] = []
    with open(path, "rb") as fh:
        head = fh.read(400)
    if b"LAYOUT=IFDS_BEFORE_DATA" not in head:
        errors.append("no GDAL ghost header with LAYOUT=IFDS_BEFORE_DATA at the start of the file")
    with rasterio.open(path) as ds:
        if ds.driver != "GTiff":
            return errors + [f"driver {ds.driver}, not a GeoTIFF"]
        if any(str(f).endswith(".ovr") for f in ds.files):
            errors.append("overviews in an external .ovr file; they must be internal")
        ovr = ds.overviews(1)
        by, bx = ds.block_shapes[0]
        if (bx, by) != (BLOCK_PX, BLOCK_PX) and max(ds.width, ds.height) > BLOCK_PX:
            errors.append(f"main image is not tiled in {BLOCK_PX}-px blocks (blocks {bx}x{by})")
        if max(ds.width, ds.height) > BLOCK_PX and not ovr:
            errors.append(f"{ds.width}x{ds.height} px is larger than one block but has no internal overviews")
        if ovr != sorted(ovr) or any(d <= 1 for d in ovr):
            errors.append(f"overview decimations {ovr} are not increasing and > 1")

        def item(key, k):
            v = ds.get_tag_item(key, "TIFF", bidx=1, ovr=k) if k is not None else ds.get_tag_item(key, "TIFF", bidx=1)
            return int(v) if v else 0

        levels = [None, *range(len(ovr))]
        ifd = [item("IFD_OFFSET", k) for k in levels]
        data = [item("BLOCK_OFFSET_0_0", k) for k in levels]
    if ifd[0] > 300:
        errors.append(f"the main IFD is at byte {ifd[0]}, not within the first 300 bytes")
    for k in range(1, len(ifd)):
        if ifd[k] < ifd[k - 1]:
            errors.append(f"the IFD of overview {k - 1} (byte {ifd[k]}) comes before that of the previous level ({ifd[k - 1]})")
    if min(data) < max(ifd):
        errors.append(f"image data starts at byte {min(data)}, before the last IFD at byte {max(ifd)}")
    for k in range(len(data) - 1):
        if data[k] < data[k + 1]:
            lvl = "main image" if k == 0 else f"overview {k - 1}"
            errors.append(f"the data of the {lvl} (byte {data[k]}) comes before that of overview {k} ({data[k + 1]})")
    for k in range(len(ovr)):
        with rasterio.open(path, OVERVIEW_LEVEL=k) as o:
            oy, ox = o.block_shapes[0]
            if max(o.width, o.height) > BLOCK_PX and (ox, oy) != (BLOCK_PX, BLOCK_PX):
                errors.append(f"overview {k} is not tiled")
    return errors
