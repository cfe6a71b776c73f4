"""GeoTIFF products: a local engineering CRS in metres, band descriptions/units/nodata, COG layout."""

from __future__ import annotations

import numpy as np
import pytest
import rasterio
from rasterio.crs import CRS

from pipeline.formats.geotiff import GridSpec, cog_layout_errors, default_nodata, read_geotiff, site_crs, write_geotiff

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


def _crs_ok(crs: CRS, site: str):
    assert crs is not None
    again = CRS.from_wkt(crs.to_wkt())  # GDAL's srs parser accepts it back
    assert again == crs
    assert crs.units_factor == ("metre", 1.0)
    wkt = crs.to_wkt()
    assert wkt.startswith(f'LOCAL_CS["{site}"') and 'AXIS["Easting",EAST]' in wkt and 'AXIS["Northing",NORTH]' in wkt


def test_every_layer_has_crs_units_nodata_and_is_a_cog(tmp_path):
    rng = np.random.default_rng(1)
    for name, (data, kw) in _layers(rng).items():
        p = write_geotiff(tmp_path / f"{name}.tif", data, GRID, tags={"site_frame": "site_sample", **kw.pop("tags", {})}, **kw)
        with rasterio.open(p) as ds:
            _crs_ok(ds.crs, "site_sample")
            assert all(v is not None for v in ds.nodatavals), name
            assert all(ds.descriptions) and all(ds.units), (name, ds.descriptions, ds.units)
            assert ds.overviews(1) and ds.block_shapes[0] == (256, 256)
            tags = ds.tags()
            assert tags["site_frame"] == "site_sample" and "X north, Y east, Z down" in tags["site_frame_definition"]
        assert cog_layout_errors(p) == [], name
        back, g, tags = read_geotiff(p)
        assert g == GRID and np.array_equal(back, data, equal_nan=True)
    with rasterio.open(tmp_path / "dem.tif") as ds:
        assert ds.units == ("m",) and ds.descriptions == ("height_up_m",)
    with rasterio.open(tmp_path / "filled.tif") as ds:
        assert ds.nodata == 255  # default nodata of an unsigned layer


def test_crs_is_named_after_the_site_frame():
    _crs_ok(site_crs("site_B_corrected"), "site_B_corrected")


def test_cog_check_rejects_plain_geotiffs(tmp_path):
    """A tiled GeoTIFF without overviews, and one whose overviews were appended after the data, are not COGs."""
    d = np.zeros((1, 600, 700), np.float32)
    p = tmp_path / "plain.tif"
    with rasterio.open(p, "w", driver="GTiff", width=700, height=600, count=1, dtype="float32", tiled=True,
                       blockxsize=256, blockysize=256, crs=site_crs(), transform=GRID.transform()) as ds:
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
            _crs_ok(ds.crs, site)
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
