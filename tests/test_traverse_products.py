"""The traverse's products (issue 30, deliverable 6): the mosaic on hand-made rasters (the lower sigma wins, a
station moved by a known transform lands where hand-computed), the 3-sigma ellipse of a hand-made covariance, the
pose sigma of a point, and on the mini chain (A, B, C) the products as build_traverse writes them."""

from __future__ import annotations

import json

import numpy as np
import pytest

from pipeline.formats.geotiff import GridSpec
from pipeline.traverse.products import (
    StationRaster,
    build_mosaic,
    ellipse_axes,
    point_cov_from_pose,
)
from tests.test_traverse_chain import _truth, chain_build, chain_runs  # noqa: F401  (the chain's fixtures)


def _station(sid, grid, dem, sigma, dom=None, M=None, cov6=None):
    dom = np.zeros_like(dem) if dom is None else dom
    M = np.eye(4) if M is None else M
    cov6 = np.zeros((6, 6)) if cov6 is None else cov6
    return StationRaster(sid, grid, dem.astype(np.float32), np.asarray(sigma, np.float32) * np.ones_like(dem),
                         dom.astype(np.float32), M, M.copy(), cov6)


def test_where_stations_overlap_the_mosaic_keeps_the_lower_sigma():
    g = GridSpec(0.0, 0.0, 0.1, 6, 6)
    sig_a = np.full((6, 6), 0.05)
    sig_a[:, 3:] = 0.2  # A is sure on its west half only
    a = _station("A", g, np.full((6, 6), 1.0), sig_a)
    b = _station("B", g, np.full((6, 6), 2.0), 0.1)
    m = build_mosaic([a, b], g)
    assert np.all(m.station[:, :3] == 0) and np.all(m.station[:, 3:] == 1)
    assert np.allclose(m.dem[:, :3], 1.0) and np.allclose(m.dem[:, 3:], 2.0)
    assert np.allclose(m.sigma_z[:, :3], 0.05) and np.allclose(m.sigma_z[:, 3:], 0.1)
    # where A has no height, B fills in whatever A's sigma says
    a.dem[0, 0] = np.nan
    assert build_mosaic([a, b], g).station[0, 0] == 1


def test_a_station_moved_by_a_known_transform_lands_where_hand_computed():
    """Heading +90 deg (north -> east) and (10, 5, -1) m NED: station (n, e, up h) lands at
    (N, E) = (10 - e, 5 + n), up h + 1 = 0.1 (E - 5) + 1.2.  The station's height is 0.1 n + 0.2 (bilinear exactly), one bright DOM
    node at station (n, e) = (1.0, 0.4) -> (N, E) = (9.6, 6.0)."""
    g = GridSpec(-1.0, -1.0, 0.1, 31, 31)
    n = np.meshgrid(g.north, g.east, indexing="ij")[0]
    dom = np.zeros((31, 31))
    dom[20, 14] = 1.0  # n = 1.0, e = 0.4
    M = np.eye(4)
    M[:3, :3] = [[0, -1, 0], [1, 0, 0], [0, 0, 1]]
    M[:3, 3] = [10.0, 5.0, -1.0]
    s = _station("A", g, 0.1 * n + 0.2, 0.01, dom, M)
    out = GridSpec(8.0, 3.0, 0.1, 31, 31)
    m = build_mosaic([s], out)
    E = np.meshgrid(out.north, out.east, indexing="ij")[1]
    ok = np.isfinite(m.dem)
    assert ok.sum() > 0.9 * 31 * 21  # the station covers N 8 to 11 and E 4 to 7: 21 of the output's 31 columns
    err = np.abs(m.dem[ok] - (0.1 * (E[ok] - 5.0) + 1.2))  # n = E - 5
    assert 0 <= err.max() < 1e-5
    i, j = np.unravel_index(np.nanargmax(m.dom), m.dom.shape)
    assert (round(out.north[i], 6), round(out.east[j], 6)) == (9.6, 6.0) and m.dom[i, j] == pytest.approx(1.0)


def test_a_tilted_move_puts_each_station_point_on_the_mosaic_surface():
    """A 2 deg tilt and a heading: the backward resampling (an iteration on the height) finds, at each station
    node's forward image M p, the height -Z of M p (to float precision on a sloped plane)."""
    from scipy.spatial.transform import Rotation

    g = GridSpec(-2.0, -2.0, 0.05, 81, 81)
    n, e = np.meshgrid(g.north, g.east, indexing="ij")
    h = 0.2 * n - 0.1 * e + 0.5
    M = np.eye(4)
    M[:3, :3] = Rotation.from_euler("zyx", [30, 2, -1.5], degrees=True).as_matrix()
    M[:3, 3] = [1.0, 2.0, 0.3]
    m = build_mosaic([_station("A", g, h, 0.01, M=M)])
    k = np.random.default_rng(0).integers(10, 70, size=(50, 2))
    p = np.stack([n[k[:, 0], k[:, 1]], e[k[:, 0], k[:, 1]], -h[k[:, 0], k[:, 1]], np.ones(50)])
    q = (M @ p)[:3].T
    i, j = m.grid.ij_of(q[:, 0], q[:, 1])  # the mosaic is a plane too: bilinear between its nodes is exact
    i0, j0 = np.floor(i).astype(int), np.floor(j).astype(int)
    fi, fj = i - i0, j - j0
    D = m.dem.astype(float)
    at = (D[i0, j0] * (1 - fj) + D[i0, j0 + 1] * fj) * (1 - fi) + (D[i0 + 1, j0] * (1 - fj) + D[i0 + 1, j0 + 1] * fj) * fi
    err = np.abs(at - (-q[:, 2]))
    assert 0 <= err.max() < 1e-5, err.max()


def test_the_3_sigma_ellipse_of_a_hand_made_covariance():
    """sigma 2 m along azimuth 30 deg (N 30 E), 1 m across: 3-sigma semi-axes 6 and 3 m, azimuth 30 deg."""
    u = np.radians(30.0)
    R = np.array([[np.cos(u), -np.sin(u)], [np.sin(u), np.cos(u)]])  # columns: the axes in (north, east)
    a, b, az = ellipse_axes(R @ np.diag([4.0, 1.0]) @ R.T)
    assert a == pytest.approx(6.0, abs=1e-12) and b == pytest.approx(3.0, abs=1e-12)
    assert az == pytest.approx(30.0, abs=1e-9)
    assert ellipse_axes(np.diag([0.01, 0.04]), k=1.0) == pytest.approx((0.2, 0.1, 90.0))


def test_a_heading_sigma_moves_a_far_point_across_its_line():
    """A pose with only a heading sigma of 1 mrad (about down) and 1 cm in north: a point 10 m north of the rover
    gets 1 cm east (10 m x 1 mrad) and 1 cm north; one at the rover only the north cm."""
    C = np.zeros((6, 6))
    C[2, 2] = 1e-6
    C[3, 3] = 1e-4
    P = point_cov_from_pose(np.array([[10.0, 0, 0], [0, 0, 0]]), C)
    assert np.allclose(np.diag(P[0]), [1e-4, 1e-4, 0]) and np.allclose(np.diag(P[1]), [1e-4, 0, 0])


@pytest.mark.slow
def test_the_products_of_the_mini_chain(chain_build, chain_runs, tmp_path):  # noqa: F811
    """build_traverse writes the mosaic (COGs in the site frame's local CRS), the station raster, the path with
    its ellipses and the targets by status; the mosaic's heights where C's DEM is taken match the true terrain
    far better than C's DEM in its telemetry frame does (the graph's pose moves it)."""
    from pipeline.app.traverse import build_traverse
    from pipeline.formats.geotiff import cog_layout_errors, read_geotiff
    from pipeline.products.terrain import TerrainProducts

    tr = build_traverse([chain_runs[s].workspace for s in "ABC"], tmp_path, loop_closures=False)
    P = tmp_path / "products"
    summary = json.loads((P / "products.json").read_text())
    assert summary["frame"] == "site_mini" and summary["seconds"] < 60
    for f in ("dem.tif", "dom.tif", "sigma_z.tif", "station.tif", "pose_sigma.tif"):
        assert cog_layout_errors(P / f) == [], f
    dem, g, tags = read_geotiff(P / "dem.tif")
    st, _, _ = read_geotiff(P / "station.tif")
    ps, _, _ = read_geotiff(P / "pose_sigma.tif")
    assert tags["site_frame"] == "site_mini" and tags["traverse_stations"] == "0=A,1=B,2=C"
    assert {0, 1, 2} <= set(np.unique(st).tolist())
    assert np.all(ps[0][st == 0] < 1e-3) and 0.002 < np.nanmedian(ps[0][st == 2]) < 0.1  # A fixes the frame
    truth, tg, _ = read_geotiff(chain_build / "A" / "truth" / "dem.tif")

    def miss(h, grid, where):
        N, E = np.meshgrid(grid.north, grid.east, indexing="ij")
        i, j = (np.round(x).astype(int) for x in tg.ij_of(N, E))
        ok = where & (i >= 0) & (j >= 0) & (i < tg.n_north) & (j < tg.n_east) & np.isfinite(h)
        return float(np.median(np.abs(h[ok] - truth[i[ok], j[ok]])))

    tp = TerrainProducts.load(chain_runs["C"].workspace)
    raw, mos = miss(tp.dem, tp.grid, tp.measured), miss(dem, g, st == 2)
    assert 0 < mos < 0.02 and mos < 0.5 * raw, (mos, raw)  # measured: 13 mm against 59 mm
    gj = json.loads((P / "path.geojson").read_text())
    assert "site_mini" in gj["crs"]["properties"]["name"]
    pts = {f["properties"]["id"]: f for f in gj["features"] if f["properties"]["kind"] == "station"}
    for sid in "ABC":
        T, C = tr.pose_in(sid, "site_mini")
        assert np.allclose(pts[sid]["geometry"]["coordinates"], [T[1, 3], T[0, 3]], atol=1e-12)
        assert pts[sid]["properties"]["ellipse_3sigma_m"]["semi_major"] == pytest.approx(
            3 * np.sqrt(np.linalg.eigvalsh(C[3:5, 3:5])[1]))
        assert "site_mini" in pts[sid]["properties"]["crs"]
    marks = {(f["properties"]["station"], f["properties"]["id"]): f["properties"]["status"]
             for f in gj["features"] if f["properties"]["kind"] == "target"}
    assert marks == {("A", "rock_near"): "commanded", ("A", "soil_far"): "refused", ("B", "rock_b"): "commanded",
                     ("B", "soil_far"): "handed over", ("B", "rock_bc"): "refused", ("C", "rock_bc"): "handed over"}
    # a target handed over lands where it was catalogued: soil_far from A's pick and from B's command, within cm
    where = {k: f["geometry"]["coordinates"] for f in gj["features"] if f["properties"]["kind"] == "target"
             for k in [(f["properties"]["station"], f["properties"]["id"])]}
    assert 0 < np.linalg.norm(np.subtract(where[("A", "soil_far")], where[("B", "soil_far")])) < 0.08
    assert (P / "path.png").stat().st_size > 20_000
