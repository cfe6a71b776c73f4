"""Terrain library pieces by hand-made cases: rectification, triangulation, gridding, GeoTIFF."""

import numpy as np
import pytest

from pipeline.formats.geotiff import GridSpec, read_geotiff, write_geotiff
from pipeline.inputs.settings import GridSettings
from pipeline.stereo.points import pixel_rays, triangulate
from pipeline.stereo.rectify import rectification, rectify_points
from stages.terrain.grid import make_grids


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


def _plane_points(rng, n, holes=(), extent=3.0):
    ne = rng.uniform(-extent, extent, (n, 2))
    for (hn, he), r in holes:
        ne = ne[np.hypot(ne[:, 0] - hn, ne[:, 1] - he) > r]
    up = 0.1 * ne[:, 0] - 0.05 * ne[:, 1] + 0.3
    return ne[:, 0], ne[:, 1], up


def test_grid_of_a_plane_gaps_holes_and_range():
    gs = GridSettings(cell_m=0.02, half_extent_m=1.0, max_range_m=0.9)
    rng = np.random.default_rng(1)
    # about one point per cell, a 20-cm hole at (0.4, 0.4), a 30-cm one at (-0.4, -0.4); one empty cell at (-0.3, 0.2)
    n, e, up = _plane_points(rng, 20000, holes=(((0.4, 0.4), 0.1), ((-0.4, -0.4), 0.15)), extent=1.0)
    keep = ~((np.abs(n + 0.3) < 0.011) & (np.abs(e - 0.2) < 0.011))
    n, e, up = n[keep], e[keep], up[keep]
    g = make_grids(n, e, up, np.full(len(n), 128, np.uint8), np.full(len(n), 0.004, np.float32), gs, np.zeros(2))
    nn, ee = np.meshgrid(g.grid.north, g.grid.east, indexing="ij")
    ok = np.isfinite(g.dem)
    truth = 0.1 * nn - 0.05 * ee + 0.3
    err = np.abs(g.dem - truth)[ok]
    assert 0 < np.max(err) < 0.002  # local plane fits: exact on a plane, to float rounding and the prior
    ij = lambda a, b: (int(round((a - g.grid.north0_m) / 0.02)), int(round((b - g.grid.east0_m) / 0.02)))  # noqa: E731
    # the empty cell is measured by its neighbours (no flag); the holes are filled up to 10 cm
    # from the data, flagged, with a sigma growing with the distance; the 30-cm hole's centre stays nodata
    i, j = ij(-0.3, 0.2)
    assert g.count[i, j] == 0 and np.isfinite(g.dem[i, j]) and g.filled[i, j] == 0
    i, j = ij(0.4, 0.4)
    assert g.filled[i, j] == 1 and 0.04 < g.sigma_z[i, j] < 0.06
    i, j = ij(-0.4, -0.4)
    assert not np.isfinite(g.dem[i, j])
    d = np.hypot(nn - 0.4, ee - 0.4)
    rim = (g.filled == 1) & (d < 0.2)
    assert rim.any() and np.all(d[rim] < 0.11) and np.all(g.sigma_z[rim] > 0.004)
    inner, outer = rim & (d < 0.07), rim & (d > 0.085)
    assert np.median(g.sigma_z[inner]) > np.median(g.sigma_z[outer])
    assert not np.any(ok & (np.hypot(nn, ee) > 0.9))  # beyond the range: nodata
    meas = ok & (g.filled == 0)
    assert np.allclose(g.sigma_z[meas], 0.004, atol=5e-4) and np.allclose(g.dom[ok], 128 / 255, atol=1e-5)


def test_far_field_gridding_follows_the_footprint():
    """Rows of points 12 cm apart: near the rover (2 cm pixel footprint) the kernels stay 2 cm
    wide and leave the cells between the rows unmeasured; at 12 m, where a pixel covers 3 cm
    of ground along the line of sight, wider kernels measure every cell."""
    from stages.terrain.grid import Viewpoint

    gs = GridSettings(cell_m=0.02, half_extent_m=13.0, max_range_m=13.0)
    rng = np.random.default_rng(2)
    rows = np.arange(-12.9, 12.9, 0.12)
    n = np.repeat(rows, 400) + rng.normal(0, 0.002, rows.size * 400)
    e = np.tile(np.linspace(-1.0, 1.0, 400), rows.size)
    up = 0.05 * n
    view = Viewpoint((0.0, 0.0, 1.9), 2400.0)
    g = make_grids(n, e, up, np.full(n.size, 100, np.uint8), np.full(n.size, 0.01, np.float32), gs, np.zeros(2), view)
    i_far = np.abs(g.grid.north - 12.0) < 0.5
    i_near = np.abs(g.grid.north - 2.0) < 0.5
    j = np.abs(g.grid.east) < 0.8
    meas = np.isfinite(g.dem) & (g.filled == 0)
    assert meas[np.ix_(i_far, j)].mean() > 0.99
    assert 0.1 < meas[np.ix_(i_near, j)].mean() < 0.5
    assert np.nanmax(g.kernel_m[np.ix_(i_near, j)]) == np.float32(0.02)
    assert np.nanmedian(g.kernel_m[np.ix_(i_far, j)]) >= np.float32(0.04)  # on the rows themselves, 2 cm
    err = np.abs(g.dem - 0.05 * g.grid.north[:, None])[np.ix_(i_far, j)][meas[np.ix_(i_far, j)]]
    assert 0 < err.max() < 0.003


def _step_points(step_m: float):
    """A 2-cm lattice of points east and west of a 12-cm gap along the north axis (|east| < 6 cm: the
    shadow behind a rock's occluding edge); west of it the ground at height 0, east of it ``step_m``
    higher (the rock's top).  Heights carry 2 mm of noise; the points' sigma is 5 mm."""
    rng = np.random.default_rng(4)
    n, e = (a.ravel() for a in np.meshgrid(np.arange(-0.5, 0.5, 0.02), np.arange(-0.5, 0.5, 0.02), indexing="ij"))
    keep = np.abs(e) > 0.06
    n, e = n[keep], e[keep]
    up = np.where(e > 0, step_m, 0.0) + rng.normal(0, 0.002, n.size)
    return n, e, up


def test_wide_kernel_does_not_carry_a_step_over_the_gap_behind_it():
    """In the gap beside a 30-cm step only the widest kernels reach data, from both levels; their
    plane would put the gap at a height between the two (a spike over the ground behind the rock).
    Such a fit leaves far more residual than the points' sigma: refused, the gap stays nodata.  The
    same gap in one flat surface is measured by the wide kernels."""
    from stages.terrain.grid import Viewpoint

    gs = GridSettings(cell_m=0.02, half_extent_m=0.5, max_range_m=0.5)
    view = Viewpoint((8.0, 0.0, 2.5), 500.0)  # far enough for a 5-cm pixel footprint: every kernel allowed
    for step in (0.0, 0.3):
        n, e, up = _step_points(step)
        g = make_grids(n, e, up, np.full(n.size, 100, np.uint8), np.full(n.size, 0.005, np.float32), gs,
                       np.zeros(2), view)
        ee = np.broadcast_to(g.grid.east[None, :], g.dem.shape)
        inner = (np.abs(g.grid.north) < 0.3)[:, None] & np.ones_like(ee, bool)
        gap = inner & (np.abs(ee) < 0.05)
        ok = np.isfinite(g.dem)
        if step == 0.0:
            meas = ok & (g.filled == 0)
            assert meas[gap].all() and np.nanmax(g.kernel_m[gap]) >= np.float32(0.04)
            assert 0 < np.abs(g.dem[gap]).max() < 0.01
        else:
            # every height held is one of the two levels (within 2 cm), none between them
            off = np.minimum(np.abs(g.dem - 0.0), np.abs(g.dem - step))[inner & ok]
            assert off.size > 0.8 * (inner & ~gap).sum() and 0 < off.max() < 0.02
            assert not ok[inner & (np.abs(ee) < 0.03)].any()  # the gap's middle: nodata


def test_a_step_bridged_or_refused_by_the_plane_misfit_in_sigma_units():
    """The misfit is the fit's weighted RMS residual over the points' sigma (5 mm here), refused above
    ``max_misfit`` = 2: a 10-cm step beside the gap still has wide kernels fitting it within 2 sigma on
    part of the gap; a 15-cm step none.  The finest kernel is never refused by its misfit: ground rougher
    than its points' sigma (15 mm of noise on 5-mm points) is still measured everywhere."""
    from stages.terrain.grid import Viewpoint

    gs = GridSettings(cell_m=0.02, half_extent_m=0.5, max_range_m=0.5)
    view = Viewpoint((8.0, 0.0, 2.5), 500.0)

    def measured(n, e, up):
        g = make_grids(n, e, up, np.full(n.size, 100, np.uint8), np.full(n.size, 0.005, np.float32), gs,
                       np.zeros(2), view)
        ee = np.broadcast_to(g.grid.east[None, :], g.dem.shape)
        inner = (np.abs(g.grid.north) < 0.3)[:, None] & np.ones_like(ee, bool)
        meas = np.isfinite(g.dem) & (g.filled == 0)
        return meas[inner & (np.abs(ee) < 0.05)].mean(), meas[inner & (np.abs(ee) < 0.3)].mean()

    gap10, _ = measured(*_step_points(0.10))
    gap15, _ = measured(*_step_points(0.15))
    assert 0.2 < gap10 < 0.6 and gap15 == 0.0
    rng = np.random.default_rng(5)
    n, e = (a.ravel() for a in np.meshgrid(np.arange(-0.5, 0.5, 0.02), np.arange(-0.5, 0.5, 0.02), indexing="ij"))
    _, rough = measured(n, e, rng.normal(0, 0.015, n.size))
    assert rough > 0.99  # refusing the finest fits by misfit too: 7 % measured


def test_cloud_ply_through_open3d_keeps_axes_and_sigma(tmp_path):
    from stages.terrain.cloud import Cloud, read_ply, voxel_mean, write_ply

    ned = np.array([[1.0, 2.0, -0.5], [1.001, 2.001, -0.502], [-3.0, 4.0, 0.25]])
    c = Cloud.from_ned(ned, np.array([10, 30, 200], np.uint8), np.array([0.01, 0.03, 0.05], np.float32))
    assert np.allclose(c.xyz[0], [2.0, 1.0, 0.5])  # x east, y north, z up
    v = voxel_mean(c, 0.02)
    assert len(v) == 2
    k = int(np.argmin(np.abs(v.xyz[:, 0] - 2.0)))
    assert np.allclose(v.xyz[k], [2.0005, 1.0005, 0.501], atol=1e-6) and v.grey[k] == 20 and np.isclose(v.sigma_z[k], 0.02)
    write_ply(tmp_path / "c.ply", c, "site_test")
    head = (tmp_path / "c.ply").read_bytes()[:600].decode("ascii", "replace")
    assert "x east, y north, z up" in head and "site_test" in head and "property float sigma_z" in head
    assert "Open3D" not in head.split("end_header")[0]
    b = read_ply(tmp_path / "c.ply")
    assert np.allclose(b.xyz, c.xyz) and np.array_equal(b.grey, c.grey) and np.allclose(b.sigma_z, c.sigma_z)


def test_voxel_means_are_open3ds():
    """The cloud's voxel means against open3d's ``voxel_down_sample(reduction="mean")`` on 200 000 points, half of
    them sharing a voxel with another, negative coordinates and voxel edges included: the same voxels, positions
    within 2e-6 m, the same grey (rounded mean) and sigma_z; a hand-computed voxel; an empty cloud stays empty."""
    import open3d as o3d

    from stages.terrain.cloud import Cloud, voxel_mean

    rng = np.random.default_rng(8)
    n = 200_000
    xyz = np.column_stack([rng.uniform(-3, 3, n), rng.uniform(-3, 3, n), rng.normal(0, 0.05, n)]).astype(np.float32)
    xyz[: n // 2] = xyz[n // 2:] + rng.normal(0, 0.004, (n - n // 2, 3)).astype(np.float32)
    xyz[:50] = np.round(xyz[:50] / 0.02) * 0.02  # on voxel edges
    c = Cloud(xyz, rng.integers(0, 256, n).astype(np.uint8), rng.uniform(0.001, 0.05, n).astype(np.float32))
    ref = Cloud.of_tensor(_o3d_voxels(o3d, c, 0.02))
    got = voxel_mean(c, 0.02)

    def by_voxel(v):
        q = np.floor(v.xyz / np.float32(0.02)).astype(np.int64)
        o = np.lexsort(q.T[::-1])
        return q[o], v.xyz[o], v.grey[o], v.sigma_z[o]

    (qa, xa, ga, sa), (qb, xb, gb, sb) = by_voxel(ref), by_voxel(got)
    assert len(got) == len(ref) and np.array_equal(qa, qb)
    assert np.abs(xa - xb).max() < 2e-6 and np.array_equal(ga, gb) and np.abs(sa - sb).max() < 1e-7
    one = voxel_mean(Cloud(np.array([[0.001, 0.001, 0.001], [0.019, 0.005, 0.011]], np.float32),
                           np.array([10, 21], np.uint8), np.array([0.01, 0.02], np.float32)), 0.02)
    assert len(one) == 1 and np.allclose(one.xyz[0], [0.01, 0.003, 0.006]) and one.grey[0] == 16
    assert np.isclose(one.sigma_z[0], 0.015)
    assert len(voxel_mean(Cloud(np.zeros((0, 3), np.float32), np.zeros(0, np.uint8), np.zeros(0, np.float32)), 0.02)) == 0


def _o3d_voxels(o3d, c, voxel_m):
    pc = c.tensor()
    pc.point.colors = pc.point.colors.to(o3d.core.float32)
    return pc.voxel_down_sample(voxel_m, reduction="mean")


def test_flip_pass_removes_the_top_down_path_bias():
    """A slanted surface whose disparity grows downward (the ground): one SGBM pass reads it
    low by ~0.1-0.3 px; the mean of the upright and the upside-down pass does not."""
    import cv2

    from pipeline.inputs.settings import StereoSettings
    from stages.terrain.stereo import disparity, match, sgbm

    rng = np.random.default_rng(5)
    h, w = 600, 900
    tex = cv2.GaussianBlur(rng.uniform(0, 255, (h, w + 200)).astype(np.float32), (0, 0), 1.2)
    tex = (tex - tex.mean()) / tex.std() * 40 + 120
    d_true = 20.0 + 0.06 * np.arange(h, dtype=np.float32)[:, None] + np.zeros((1, w), np.float32)
    xs = np.arange(w, dtype=np.float32)[None, :] + 100
    left = cv2.remap(tex, xs + np.zeros((h, 1), np.float32), np.arange(h, dtype=np.float32)[:, None] + 0 * xs, cv2.INTER_CUBIC)
    right = cv2.remap(tex, xs + d_true, np.arange(h, dtype=np.float32)[:, None] + 0 * xs, cv2.INTER_CUBIC)
    noise = lambda a: np.clip(np.rint(a + rng.normal(0, 1.0, a.shape)), 0, 255).astype(np.uint8)  # noqa: E731
    # a point at column x of the left image is at x - d in the right one
    left, right = noise(left), noise(right)
    for mode, lo, hi in (("sgbm", -0.4, -0.08), ("3way", -0.3, -0.04)):
        s = StereoSettings(mode=mode, num_disparities_px=64, min_disparity_px=0)
        m = sgbm(s, 1)
        one = np.nanmedian((disparity(m, left, right) - d_true)[20:-20, 120:-20])
        two = np.nanmedian((match(m, left, right, s) - d_true)[20:-20, 120:-20])
        assert lo < one < hi, (mode, one)
        assert abs(two) < 0.03, (mode, two)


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
    from pipeline.run.workspace import Workspace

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


def test_clean_disparity_drops_sky_borders_and_occlusion_edges():
    """Featureless windows (the sky), windows at the images' edges and the band SGBM fattens
    around a near object (left of it, beyond the left-right check's hole; right of it, at the jump)."""
    from pipeline.inputs.settings import StereoSettings
    from stages.terrain.stereo import clean_disparity

    rng = np.random.default_rng(4)
    h, w = 120, 200
    left = np.clip(rng.normal(120, 30, (h, w)), 1, 255).astype(np.uint8)
    left[:30] = np.clip(rng.normal(50, 0.8, (30, w)), 1, 255).astype(np.uint8)  # a dark featureless sky band
    right = left.copy()
    d = np.full((h, w), 20.0, np.float32)
    d[60:90, 80:83] = np.nan  # the half-occluded strip left of a near object
    d[60:90, 83:120] = 40.0  # the near object
    s = StereoSettings(min_match_ncc=-1.0)  # the disparity is made up: the images do not match at it (test_stereo_noise)
    out = clean_disparity(d, left, right, s)
    assert out["featureless"] > 0 and np.isnan(d[:25]).all()
    assert np.isnan(d[:, :5]).all() and np.isnan(d[:, -5:]).all()  # image edges
    assert np.isnan(d[70, 83:86]).all() and np.isfinite(d[70, 90:110]).all()  # fattened band left, object kept
    assert np.isnan(d[70, 117:123]).all() and np.isfinite(d[70, 130:190]).all()  # the jump on the right
    assert np.isfinite(d[40:55, 30:180]).all()  # textured ground away from the edges (and matched inside the right image)
