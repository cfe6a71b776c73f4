"""Terrain library pieces by hand-made cases: rectification, triangulation, gridding, GeoTIFF."""

import numpy as np
import pytest

from pipeline.geotiff import GridSpec, read_geotiff, write_geotiff
from pipeline.settings import GridSettings
from stages.terrain.grid import make_grids
from pipeline.rectify import rectify_points
from pipeline.stereo_geometry import pixel_rays, triangulate
from stages.terrain.stereo import rectification


def test_rectified_rows_agree_and_disparity_gives_depth(model):
    rect = rectification(model, "navcam_left", "navcam_right")
    cl, cr = model.camera("navcam_left"), model.camera("navcam_right")
    T_r_l = model.T(cr.frame, cl.frame)
    rng = np.random.default_rng(0)
    P = np.column_stack([rng.uniform(-2, 2, 50), rng.uniform(-1, 2, 50), rng.uniform(2, 15, 50)])
    ul = cl.project(P)
    ur = cr.project(P @ T_r_l[:3, :3].T + T_r_l[:3, 3])
    rl = rectify_points(rect, cl, "left", ul)
    rr = rectify_points(rect, cr, "right", ur)
    assert np.abs(rl[:, 1] - rr[:, 1]).max() < 1e-6  # same row
    d = rl[:, 0] - rr[:, 0]
    z_rect = (P @ rect.R1.T)[:, 2]
    assert np.allclose(rect.f_px * rect.baseline_m / d, z_rect, rtol=1e-6)
    # triangulation inverts it: points built on exact rectified pixels come back to 1e-6 m
    rng2 = np.random.default_rng(2)
    uu, vv = rng2.integers(0, rect.size[0], 40), rng2.integers(0, rect.size[1], 40)
    Z = rng2.uniform(2, 15, 40)
    p_rect = np.column_stack([(uu - rect.cx_px) / rect.f_px * Z, (vv - rect.cy_px) / rect.f_px * Z, Z])
    p_left = p_rect @ rect.R1  # R1^T
    disp = np.full((rect.size[1], rect.size[0]), np.nan, np.float32)
    disp[vv, uu] = rect.f_px * rect.baseline_m / Z
    pts, v, u, sig = triangulate(rect, disp, pixel_rays(rect), 0.25, 50.0)
    order = {(a, b): k for k, (a, b) in enumerate(zip(vv, uu))}
    ref = np.array([p_left[order[(a, b)]] for a, b in zip(v, u)])
    assert len(pts) == 40 and np.abs(pts - ref).max() < 1e-4
    zz = np.array([Z[order[(a, b)]] for a, b in zip(v, u)])
    assert np.allclose(sig, zz**2 * 0.25 / (rect.f_px * rect.baseline_m), rtol=1e-4)


def test_grid_of_a_plane_holes_and_range():
    gs = GridSettings(cell_m=0.1, half_extent_m=3.0, max_range_m=2.5, fill_holes_cells=1)
    rng = np.random.default_rng(1)
    n, e = rng.uniform(-3, 3, 200000), rng.uniform(-3, 3, 200000)
    keep = ~((np.abs(n - 1.0) < 0.05) & (np.abs(e - 1.0) < 0.05))  # one missing cell: a small hole
    n, e = n[keep], e[keep]
    up = 0.1 * n - 0.05 * e + 0.3
    xyz = np.column_stack([n, e, -up]).astype(np.float32)
    g = make_grids(xyz, np.full(len(n), 128, np.uint8), np.full(len(n), 0.01, np.float32), gs, np.array([0.0, 0.0]))
    nn, ee = np.meshgrid(g.grid.north, g.grid.east, indexing="ij")
    ok = np.isfinite(g.dem)
    assert np.abs(g.dem[ok] - (0.1 * nn - 0.05 * ee + 0.3)[ok]).max() < 0.01
    i, j = int(round((1.0 - g.grid.north0_m) / 0.1)), int(round((1.0 - g.grid.east0_m) / 0.1))
    assert g.filled[i, j] == 1 and np.isfinite(g.dem[i, j]) and g.count[i, j] == 0
    assert not np.any(ok & (np.hypot(nn, ee) > 2.5))  # beyond the range: nodata
    assert np.allclose(g.sigma_z[ok], 0.01, atol=1e-6) and np.allclose(g.dom[ok], 128 / 255, atol=1e-6)


def test_geotiff_round_trip_and_georeference(tmp_path):
    import rasterio

    grid = GridSpec(-1.0, 2.0, 0.5, 3, 4)  # nodes north -1, -0.5, 0; east 2 .. 3.5
    data = np.arange(12, dtype=np.float32).reshape(3, 4)
    p = write_geotiff(tmp_path / "x.tif", data, grid, nodata=float("nan"), tags={"value": "test"})
    back, g2, tags = read_geotiff(p)
    assert np.array_equal(back, data) and g2 == grid and tags["frame"] == "site"
    with rasterio.open(p) as ds:
        # row 0 on disk is the northmost node row; pixel centre of (0, 0) at east 2.0, north 0.0
        x, y = ds.xy(0, 0)
        assert (x, y) == (2.0, 0.0) and ds.read(1)[0, 0] == data[2, 0]


@pytest.mark.parametrize("deep", [False, True])
def test_workspace_commit_replaces_atomically(tmp_path, deep):
    from pipeline.workspace import Workspace

    ws = Workspace(tmp_path)
    with ws.staging("s") as t:
        (t / "a.bin").write_bytes(b"1")
        ws.commit("s", t, {"key": "k1"})
    with ws.staging("s") as t:
        (t / "a.bin").write_bytes(b"2")
        ws.commit("s", t, {"key": "k2"})
    assert ws.path("s", "a.bin").read_bytes() == b"2" and ws.manifest("s")["key"] == "k2"
    assert ws.outputs_intact("s", deep=deep)[0]
    assert sorted(p.name for p in ws.stages_dir.iterdir()) == ["s"]
