"""GeoTIFF products: site-frame metres with the frame in the tags and no CRS (a Mars projection when the
station gives its areographic location), band descriptions/units/nodata, COG layout; opened with rasterio,
its CLI (`rio info`, `rio bounds`) and GDAL's `gdalinfo`."""

from __future__ import annotations

import json
import math
import os
import shutil
import subprocess
import sys
from pathlib import Path

import cv2
import numpy as np
import pytest
import rasterio
import yaml
from rasterio.warp import transform, transform_bounds

from pipeline.errors import BadInput
from pipeline.formats.geotiff import GridSpec, cog_layout_errors, default_nodata, read_geotiff, site_crs, write_geotiff
from pipeline.inputs.station import Station

GRID = GridSpec(-9.0, -11.0, 0.04, 610, 730)  # bigger than one 256-px block: overviews expected


def _layers(rng):
    n, e = GRID.n_north, GRID.n_east
    dem = rng.normal(0, 0.2, (n, e)).astype(np.float32)
    dem[:40, :] = np.nan
    return {
        "dem": (dem, {"nodata": float("nan"), "tags": {"value": "height_up_m"}}),
        "count": (rng.integers(0, 40, (n, e)).astype(np.uint16), {"tags": {"value": "points_per_cell"},
                                                                   "units": "count"}),
        "filled": ((rng.random((n, e)) < 0.1).astype(np.uint8), {"tags": {"value": "1_where_hole_filled"}}),
        "rgb": (rng.random((3, n, e)).astype(np.float32), {"description": ["r", "g", "b"], "units": "1"}),
    }


def _frame_ok(ds, site: str):
    """A local-frame file: no CRS (nothing ties the site frame to Mars; see pipeline/formats/geotiff.py), the
    frame, its axes and their unit in the tags."""
    assert ds.crs is None, ds.crs
    tags = ds.tags()
    assert tags["site_frame"] == site and "X north, Y east, Z down" in tags["site_frame_definition"]
    assert (tags["x_axis"], tags["y_axis"], tags["xy_units"]) == ("east_m", "north_m", "metre")


def test_every_layer_has_crs_units_nodata_and_is_a_cog(tmp_path):
    rng = np.random.default_rng(1)
    for name, (data, kw) in _layers(rng).items():
        p = write_geotiff(tmp_path / f"{name}.tif", data, GRID, tags={"site_frame": "site_sample", **kw.pop("tags", {})}, **kw)
        with rasterio.open(p) as ds:
            _frame_ok(ds, "site_sample")
            assert all(v is not None for v in ds.nodatavals), name
            assert all(ds.descriptions) and all(ds.units), (name, ds.descriptions, ds.units)
            assert ds.overviews(1) and ds.block_shapes[0] == (256, 256)
        assert cog_layout_errors(p) == [], name
        back, g, tags = read_geotiff(p)
        assert g == GRID and np.array_equal(back, data, equal_nan=True)
    with rasterio.open(tmp_path / "dem.tif") as ds:
        assert ds.units == ("m",) and ds.descriptions == ("height_up_m",)
    with rasterio.open(tmp_path / "filled.tif") as ds:
        assert ds.nodata == 255  # default nodata of an unsigned layer


def test_a_local_frame_has_no_crs_and_a_located_one_is_named_after_the_site_frame():
    assert site_crs("site_B_corrected") is None
    crs = site_crs("site_B_corrected", (18.0, 77.0))
    assert crs.is_projected and crs.to_wkt().startswith('PROJCS["site_B_corrected (mastaim site frame;')


def test_cog_check_rejects_plain_geotiffs(tmp_path):
    """A tiled GeoTIFF without overviews, and one whose overviews were appended after the data, are not COGs."""
    d = np.zeros((1, 600, 700), np.float32)
    p = tmp_path / "plain.tif"
    with rasterio.open(p, "w", driver="GTiff", width=700, height=600, count=1, dtype="float32", tiled=True,
                       blockxsize=256, blockysize=256, transform=GRID.transform()) as ds:
        ds.write(d)
    errs = cog_layout_errors(p)
    assert any("no internal overviews" in e for e in errs) and any("LAYOUT=IFDS_BEFORE_DATA" in e for e in errs)
    with rasterio.open(p, "r+") as ds:
        ds.build_overviews([2, 4])
    errs = cog_layout_errors(p)
    assert any("before the last IFD" in e for e in errs) and any("comes before that of overview 0" in e for e in errs)


def test_small_rasters_need_no_overviews(tmp_path):
    g = GridSpec(0.0, 0.0, 0.5, 3, 4)
    p = write_geotiff(tmp_path / "s.tif", np.ones((3, 4), np.float32), g)
    assert cog_layout_errors(p) == []
    with pytest.raises(ValueError, match="2 descriptions for 1 bands"):
        write_geotiff(tmp_path / "t.tif", np.ones((3, 4), np.float32), g, description=["a", "b"])


def test_terrain_products_of_the_day(mini_runs):
    """Every GeoTIFF the daily run wrote (DEM, DOM, sigma_z, count, filled) passes the same checks."""
    tifs = sorted((mini_runs["root"] / "A" / "stages" / "dem").glob("*.tif"))
    assert len(tifs) >= 5
    site = None
    for p in tifs:
        with rasterio.open(p) as ds:
            site = site or ds.tags()["site_frame"]
            _frame_ok(ds, site)
            assert all(v is not None for v in ds.nodatavals), p.name
            assert all(ds.descriptions) and all(ds.units), p.name
        assert cog_layout_errors(p) == [], p.name


def test_grid_coordinates_of_a_grid_whose_north_and_east_origins_differ():
    g = GridSpec(10.0, 0.0, 1.0, 5, 5)  # node (0, 0) at N 10, E 0
    assert tuple(map(float, g.ij_of(10.0, 0.0))) == (0.0, 0.0)
    assert tuple(map(float, g.ij_of(12.5, 3.0))) == (2.5, 3.0)
    assert g.north[0] == 10.0 and g.east[0] == 0.0


def test_default_nodata_per_dtype():
    """NaN for floats; the largest value for unsigned integers (and for booleans, stored as uint8: 255); the
    smallest for signed ones."""
    assert np.isnan(default_nodata(np.float32)) and np.isnan(default_nodata("float64"))
    assert default_nodata(np.uint8) == 255 and default_nodata(np.uint16) == 65535
    assert default_nodata(bool) == 255 and isinstance(default_nodata(bool), int)
    assert default_nodata(np.int16) == -32768 and default_nodata(np.int32) == -(2**31)


# ------------------------------------------------------------------ the field's tools on the day's GeoTIFFs
RIO = Path(sys.executable).parent / "rio"
MARS_R_M = 3396190.0  # IAU 2015 Mars sphere
LAT0, LON0 = 18.85, 77.52  # a made-up site origin (planetocentric, east)
UNITS = {"dem.tif": "m", "sigma_z.tif": "m", "kernel_m.tif": "m", "dom.tif": "1", "count.tif": "1", "filled.tif": "1"}


def _rio(*args, env=None) -> dict:
    r = subprocess.run([str(RIO), *args], capture_output=True, text=True, timeout=60,
                       env={**os.environ, **(env or {})})
    assert r.returncode == 0 and "Traceback" not in r.stderr, (args, r.stderr[-800:])
    return json.loads(r.stdout)


def _located_day(mini_runs, tmp_path) -> Path:
    """Station A of the mini day with an areographic location, its workspace rerun from the cloud to the dem."""
    from pipeline.app.day import make_request, run_day

    from .conftest import MINI_SETTINGS

    st = shutil.copytree(mini_runs["build"] / "A", tmp_path / "A")
    info = yaml.safe_load((st / "station.yaml").read_text())
    info["location"] = {"latitude_deg": LAT0, "longitude_deg": LON0}
    (st / "station.yaml").write_text(yaml.safe_dump(info, sort_keys=False))
    ws = shutil.copytree(mini_runs["root"] / "A", tmp_path / "ws", ignore=shutil.ignore_patterns(".lock"))
    run_day(make_request(st, settings_file=MINI_SETTINGS, until="dem"), ws)
    return ws / "stages" / "dem"


def test_the_days_geotiffs_declare_units_per_band_and_nodata(mini_runs):
    """kernel_m.tif is in metres (it declared "1"); every layer states nodata; `rio info` (a traceback while the
    files carried a local engineering CRS: it converts any CRS's centre to EPSG:4326) and `rio bounds
    --projected` read the site metres of each file, `rio info --tags` its frame."""
    d = mini_runs["root"] / "A" / "stages" / "dem"
    for name, unit in UNITS.items():
        with rasterio.open(d / name) as ds:
            assert ds.units == (unit,), (name, ds.units)
            dt = np.dtype(ds.dtypes[0])
            assert ds.nodata is not None and (np.isnan(ds.nodata) if dt.kind == "f" else
                                              ds.nodata == np.iinfo(dt).max), (name, ds.nodata)
            b, site = tuple(ds.bounds), ds.tags()["site_frame"]
        got = _rio("bounds", "--projected", "--bbox", str(d / name))
        assert np.allclose(got, b, atol=1e-6), (name, got, b)
        info = _rio("info", str(d / name))
        assert info["crs"] is None and np.allclose(info["bounds"], b) and info["units"] == [unit], (name, info)
        tags = _rio("info", "--tags", str(d / name))
        assert tags["site_frame"] == site and tags["xy_units"] == "metre", (name, tags)


def test_quicklooks_mark_nodata_with_an_alpha_channel(mini_runs):
    """dom.png and hillshade.png: grey + alpha, transparent exactly where the GeoTIFF has no data, so the
    darkest ground (grey 1, or a hillshade's full shadow 0) stays ground."""
    d = mini_runs["root"] / "A" / "stages" / "dem"
    for png, tif in (("dom.png", "dom.tif"), ("hillshade.png", "dem.tif")):
        img = cv2.imread(str(d / png), cv2.IMREAD_UNCHANGED)
        with rasterio.open(d / tif) as ds:
            valid = np.isfinite(ds.read(1))  # north-up, as the PNG
        assert img.ndim == 3 and img.shape[2] == 4, (png, img.shape)
        assert np.array_equal(img[..., 3] == 255, valid) and np.array_equal(img[..., 3] == 0, ~valid), png
        assert 0 < valid.mean() < 1, png


def test_a_located_station_places_every_geotiff_on_mars(mini_runs, tmp_path):
    """With station.yaml's location the CRS is a transverse Mercator on the IAU 2015 Mars sphere centred at
    the site-frame origin: site (N, E) = (0, 0) is (LAT0, LON0) and 100 m east/north is the sphere's arc;
    `rio info` and `rio bounds` (PROJ_IGNORE_CELESTIAL_BODY=YES: PROJ refuses Mars -> EPSG:4326 otherwise)
    give the same lon/lat."""
    d = _located_day(mini_runs, tmp_path)
    for name, unit in UNITS.items():
        with rasterio.open(d / name) as ds:
            assert ds.crs.is_projected and "Mars (2015) - Sphere" in ds.crs.to_wkt(), name
            assert ds.units == (unit,) and ds.tags()["site_frame"]
            lon, lat = transform(ds.crs, "IAU_2015:49900", [0.0, 100.0, 0.0], [0.0, 0.0, 100.0])
            bounds = tuple(ds.bounds)
            geo = transform_bounds(ds.crs, "IAU_2015:49900", *ds.bounds)
        assert abs(lon[0] - LON0) < 1e-9 and abs(lat[0] - LAT0) < 1e-9, name
        dlon = math.degrees(100.0 / (MARS_R_M * math.cos(math.radians(LAT0))))
        dlat = math.degrees(100.0 / MARS_R_M)
        assert abs(lon[1] - LON0 - dlon) < 1e-6 * dlon, (name, lon[1] - LON0, dlon)
        assert abs(lat[2] - LAT0 - dlat) < 1e-6 * dlat, (name, lat[2] - LAT0, dlat)
        env = {"PROJ_IGNORE_CELESTIAL_BODY": "YES"}
        info = _rio("info", str(d / name), env=env)
        assert info["units"] == [unit] and np.allclose(info["bounds"], bounds)
        lon_c, lat_c = transform(info["crs"], "IAU_2015:49900", [(bounds[0] + bounds[2]) / 2],
                                 [(bounds[1] + bounds[3]) / 2])
        assert abs(info["lnglat"][0] - lon_c[0]) < 1e-9 and abs(info["lnglat"][1] - lat_c[0]) < 1e-9
        assert np.allclose(_rio("bounds", "--bbox", str(d / name), env=env), geo, atol=1e-9), name


def _gdalinfo(path: Path) -> dict:
    r = subprocess.run(["gdalinfo", "-json", str(path)], capture_output=True, text=True, timeout=60)
    assert r.returncode == 0 and "ERROR" not in r.stderr, (path.name, r.stderr[-800:])
    return json.loads(r.stdout)


NO_GDAL = pytest.mark.skipif(shutil.which("gdalinfo") is None,
                             reason="GDAL's gdalinfo is not installed (.ci/ensure-system-deps installs gdal-bin)")


@NO_GDAL
def test_gdalinfo_reads_every_geotiff(mini_runs):
    """GDAL's own reader: no CRS, the corners in site metres, the frame in the metadata, units and nodata."""
    d = mini_runs["root"] / "A" / "stages" / "dem"
    for name, unit in UNITS.items():
        info = _gdalinfo(d / name)
        with rasterio.open(d / name) as ds:
            left, bottom, right, top = ds.bounds
            site = ds.tags()["site_frame"]
        assert not (info.get("coordinateSystem") or {}).get("wkt"), (name, info.get("coordinateSystem"))
        assert np.allclose(info["cornerCoordinates"]["upperLeft"], [left, top]), name
        assert np.allclose(info["cornerCoordinates"]["lowerRight"], [right, bottom]), name
        assert info["metadata"][""]["site_frame"] == site and info["metadata"][""]["xy_units"] == "metre", name
        band = info["bands"][0]
        assert band.get("unit", "1") == unit and "noDataValue" in band, (name, band)


@NO_GDAL
def test_gdalinfo_places_a_located_geotiff_on_mars(mini_runs, tmp_path):
    d = _located_day(mini_runs, tmp_path)
    info = _gdalinfo(d / "dem.tif")
    wkt = info["coordinateSystem"]["wkt"]
    assert "Mars (2015) - Sphere" in wkt and "Transverse Mercator" in wkt, wkt[:300]
    assert info["metadata"][""]["site_origin_areographic_deg"].startswith(f"{LAT0!r} N {LON0!r} E")


@pytest.mark.parametrize("loc, field", [({"latitude_deg": 95.0, "longitude_deg": 10.0}, "location.latitude_deg"),
                                        ({"latitude_deg": 10.0, "longitude_deg": 400.0}, "location.longitude_deg"),
                                        ({"latitude_deg": 10.0}, "location.longitude_deg"),
                                        ({"latitude_deg": 10.0, "longitude_deg": 1.0, "height_m": 2}, "location")])
def test_station_location_is_checked(mini_build, tmp_path, loc, field):
    st = shutil.copytree(mini_build / "A", tmp_path / "A")
    info = yaml.safe_load((st / "station.yaml").read_text())
    info["location"] = loc
    (st / "station.yaml").write_text(yaml.safe_dump(info, sort_keys=False))
    with pytest.raises(BadInput) as e:
        Station.open(st)
    assert e.value.file and e.value.file.endswith("station.yaml") and (e.value.field or "").startswith(field), \
        (e.value.field, str(e.value))
