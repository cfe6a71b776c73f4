"""Simulator: determinism, rendering geometry against the camera model, stereo against truth depth."""

import cv2
import numpy as np
import pytest

from pipeline.cameras.pinhole import PinholeCamera
from pipeline.geometry.frames import invert_T, make_T, transform_points
from pipeline.rover.model import RoverModel
from pipeline.tools.simulator.placement import place_rover
from pipeline.tools.simulator.render import Lighting, radiance, render_image
from pipeline.tools.simulator.scene import Scene
from pipeline.tools.simulator.terrain import PatchSpec, SyntheticTerrain, TerrainParams

SMALL = TerrainParams(seed=3, north_range_m=(-2.0, 14.0), east_range_m=(-8.0, 8.0), n_craters=2)
CAM = PinholeCamera("test", "test_optical", 320, 240, 300.0, 300.0, 159.5, 119.5, (-0.05, 0.01, 0.0005, -0.0005, 0.0))
LIGHT = Lighting.from_az_el(120.0, 40.0)


def _look(origin_ned, target_ned):
    """T_site_cam for a camera at origin looking at target, image x to the right."""
    z = np.asarray(target_ned, float) - origin_ned
    z /= np.linalg.norm(z)
    x = np.cross([0, 0, 1.0], z)  # right = down x forward
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    return make_T(np.column_stack([x, y, z]), origin_ned)


@pytest.fixture(scope="module")
def small_scene():
    return Scene(SyntheticTerrain(SMALL))


def test_terrain_is_deterministic_and_site_origin_on_surface():
    a, b = SyntheticTerrain(SMALL), SyntheticTerrain(SMALL)
    assert np.array_equal(a.h, b.h) and np.array_equal(a.albedo_ground, b.albedo_ground)
    assert len(a.rocks) == len(b.rocks) > 20
    assert abs(a.height_at(np.array([0.0]), np.array([0.0]))[0]) < 1e-6
    c = SyntheticTerrain(SMALL.model_copy(update={"seed": 4}))
    assert not np.array_equal(a.h, c.h)


def test_same_seed_byte_identical_images(small_scene):
    T = _look(np.array([0.0, 0.0, -1.6]), [4.0, 0.5, 0.0])
    png = [cv2.imencode(".png", render_image(small_scene, CAM, T, LIGHT, seed=5))[1].tobytes() for _ in range(2)]
    assert png[0] == png[1]
    other = cv2.imencode(".png", render_image(small_scene, CAM, T, LIGHT, seed=6))[1].tobytes()
    assert other != png[0]


def test_pixel_rays_project_back_to_their_pixels(small_scene):
    T = _look(np.array([0.0, 0.0, -1.6]), [4.0, 0.5, 0.0])
    _, t = radiance(small_scene, CAM, T, LIGHT)
    from pipeline.tools.simulator.render import _pixel_rays

    rays = _pixel_rays(CAM)
    hit = np.isfinite(t.ravel())
    P_cam = rays[hit] * t.ravel()[hit, None]
    uv = CAM.project(P_cam.astype(float))
    u, v = np.meshgrid(np.arange(CAM.width_px), np.arange(CAM.height_px))
    ref = np.column_stack([u.ravel(), v.ravel()])[hit]
    assert np.abs(uv - ref).max() < 1e-3


def test_rendered_point_lands_where_the_camera_model_projects_it():
    # a small bright disc on flat, untextured ground, seen obliquely through a distorting lens
    centre = (2.1, 0.7)
    params = TerrainParams(seed=1, north_range_m=(-1.0, 5.0), east_range_m=(-3.0, 3.0), slope_deg=0.0, relief_m=0.0,
                           n_craters=0, rock_density_per_m2=0.0, detail_contrast=0.0,
                           patches=[PatchSpec(north_m=centre[0], east_m=centre[1], radius_m=0.02, albedo_factor=6.0)])
    tr = SyntheticTerrain(params)
    tr.albedo_ground[:] = tr.albedo_ground.mean() * np.where(tr.albedo_ground > tr.albedo_ground.mean() * 2, 6.0, 1.0)
    scene = Scene(tr)
    cam = PinholeCamera("m", "m_optical", 800, 600, 800.0, 800.0, 399.5, 299.5, (-0.045, 0.018, 1e-4, -2e-4, 0.0))
    P = np.array([centre[0], centre[1], 0.0])
    for origin in ([0.0, 0.0, -1.5], [0.3, 1.2, -1.2]):
        T = _look(np.array(origin), P + [0.15, -0.1, 0.0])  # target off the image centre
        L, _ = radiance(scene, cam, T, Lighting.from_az_el(0.0, 89.0, ambient=0.0))
        uv = cam.project(transform_points(invert_T(T), P)[None])[0]
        u0, v0 = np.rint(uv).astype(int)
        win = L[v0 - 25:v0 + 26, u0 - 25:u0 + 26].astype(float)
        w = np.clip(win - np.median(win), 0, None)
        w[w < 0.3 * w.max()] = 0
        vv, uu = np.mgrid[v0 - 25:v0 + 26, u0 - 25:u0 + 26]
        c = np.array([(w * uu).sum() / w.sum(), (w * vv).sum() / w.sum()])
        assert np.hypot(*(c - uv)) < 0.5


def test_stereo_disparity_agrees_with_truth_depth(small_scene):
    model = RoverModel.load("zhurong-nominal")
    half = {}
    for side in ("left", "right"):
        c = model.camera(f"navcam_{side}")
        half[side] = PinholeCamera(side, c.frame, 1024, 1024, c.fx_px / 2, c.fy_px / 2, (c.cx_px + 0.5) / 2 - 0.5,
                                   (c.cy_px + 0.5) / 2 - 0.5, c.distortion)
    T_site_rover, _, _ = place_rover(small_scene.terrain, 0.0, 0.0, 0.0)
    imgs, T = {}, {}
    for side in ("left", "right"):
        T[side] = T_site_rover @ model.T_rover(half[side].frame, 0.0, -28.0)
        imgs[side] = render_image(small_scene, half[side], T[side], LIGHT, seed=1).astype(np.float32)
    _, t = radiance(small_scene, half["left"], T["left"], LIGHT)
    from pipeline.tools.simulator.render import _pixel_rays

    rng = np.random.default_rng(0)
    errs = []
    rays = _pixel_rays(half["left"]).reshape(1024, 1024, 3)
    while len(errs) < 150:
        u, v = rng.integers(60, 964, 2)
        if not np.isfinite(t[v, u]) or t[v, u] > 8.0:
            continue
        P_site = transform_points(T["left"], rays[v, u] * t[v, u])
        pr = transform_points(invert_T(T["right"]), P_site)
        ur, vr = half["right"].project(pr[None])[0]
        tpl = imgs["left"][v - 7:v + 8, u - 7:u + 8]
        u0, v0 = int(round(ur)), int(round(vr))
        if not (20 < u0 < 1004 and 20 < v0 < 1004):
            continue
        srch = imgs["right"][v0 - 12:v0 + 13, u0 - 12:u0 + 13]
        r = cv2.matchTemplate(srch, tpl, cv2.TM_CCOEFF_NORMED)
        iy, ix = np.unravel_index(np.argmax(r), r.shape)
        if r[iy, ix] < 0.8 or not (0 < ix < r.shape[1] - 1 and 0 < iy < r.shape[0] - 1):
            continue
        dx = 0.5 * (r[iy, ix - 1] - r[iy, ix + 1]) / (r[iy, ix - 1] - 2 * r[iy, ix] + r[iy, ix + 1])
        dy = 0.5 * (r[iy - 1, ix] - r[iy + 1, ix]) / (r[iy - 1, ix] - 2 * r[iy, ix] + r[iy + 1, ix])
        found = np.array([u0 - 12 + 7 + ix + dx, v0 - 12 + 7 + iy + dy])
        errs.append(np.hypot(*(found - [ur, vr])))
    errs = np.array(errs)
    assert np.median(errs) < 0.25 and np.percentile(errs, 90) < 0.5


def test_far_field_to_the_horizon_and_a_featureless_sky(small_scene):
    """Looking level from the raster's edge: the terrain continues past the raster (the far field)
    to a horizon just below level, and above it the sky is a dark band with only sensor noise."""
    cam = PinholeCamera("h", "h_optical", 320, 240, 300.0, 300.0, 159.5, 119.5)
    # at the raster's north edge (N 14), 1.6 m up, looking north and level
    T = _look(np.array([13.0, 0.0, -1.6]), [60.0, 0.0, -1.6])
    L, t = radiance(small_scene, cam, T, LIGHT)
    rows_sky = np.flatnonzero(~np.isfinite(t).any(axis=1))
    rows_ground = np.flatnonzero(np.isfinite(t).all(axis=1))
    assert rows_sky.size and rows_ground.size and rows_sky.max() < rows_ground.min()
    horizon = rows_ground.min()
    assert 119.5 <= horizon <= 119.5 + 300 * np.tan(np.deg2rad(3.0))  # a little below level (the far field's edge)
    far = np.isfinite(t) & (t > 5.0)
    assert far.any() and np.nanmax(t) > 40.0  # beyond the raster: the far field
    img = render_image(small_scene, cam, T, LIGHT, seed=3).astype(float)
    sky = img[: max(rows_sky.max() - 2, 1)]
    ground = img[horizon + 20:]
    assert sky.std() < 2.0 and sky.mean() < 0.7 * ground.mean()
    assert ground.std() > 4 * sky.std()


def test_scenes_are_the_scenario_files():
    from pipeline.errors import BadInput
    from pipeline.tools.simulator.sample import BUILD, SAMPLE_DIR, ensure_scene, scene_names, scene_paths

    assert scene_paths("sample") == (SAMPLE_DIR / "scenario.yaml", BUILD)
    assert scene_paths("dunes") == (SAMPLE_DIR / "dunes.yaml", SAMPLE_DIR / "build_dunes")
    assert scene_names()[0] == "sample" and "dunes" in scene_names()
    with pytest.raises(BadInput):
        ensure_scene("no_such_scene")


def test_a_periodic_tiles_bilinear_lookup_by_hand():
    """Pixel (0, 0) at the origin, the tile repeating in both directions (sizes of 2^k and others)."""
    from pipeline.tools.simulator.terrain import _bilinear_wrap

    img = np.arange(16, dtype=np.float32).reshape(4, 4)  # img[row, col] = 4 row + col
    x = np.array([0.0, 0.5, 3.5, -0.5, 0.0, 1.25, 5.0])
    y = np.array([0.0, 0.0, 0.0, 0.0, -0.25, 2.5, -3.0])
    # (3.5, 0): cols 3 and 0 (wrapped), half each; (0, -0.25): rows 3 and 0 with 1/4 and 3/4;
    # (1.25, 2.5): rows 2 and 3, cols 1 and 2 -> 4 * 2.5 + 1.25; (5, -3): col 1, row 1
    assert np.allclose(_bilinear_wrap(img, x, y), [0, 0.5, 1.5, 1.5, 12 * 0.25, 11.25, 5], atol=1e-6)
    odd = np.arange(15, dtype=np.float32).reshape(3, 5)  # not a power of two: the modulo branch
    assert np.allclose(_bilinear_wrap(odd, np.array([4.5, -0.5, 0.0]), np.array([0.0, 0.0, 2.5])),
                       [2.0, 2.0, 0.5 * 10 + 0.5 * 0], atol=1e-6)


def test_tile_sampling_is_the_per_level_trilinear_blend_to_the_bit():
    """The grouped sampling gives the bytes of the plain form: every mip level weighted over every sample."""
    from pipeline.tools.simulator.terrain import DetailTile, _bilinear_wrap, _pyramid, _tile

    rng = np.random.default_rng(4)
    tile = DetailTile(_pyramid(_tile(rng, 64)), 0.02, np.deg2rad(31.0), (0.3, -1.1))
    n, e = rng.uniform(-9, 9, 20000), rng.uniform(-9, 9, 20000)
    fp = np.exp(rng.uniform(np.log(0.005), np.log(3.0), 20000))
    fp[:50] = 0.02 * 2.0 ** rng.integers(0, 5, 50)  # exactly on a level: weight 1 there, nothing from the next
    n, e, fp = n.astype(np.float32), e.astype(np.float32), fp.astype(np.float32)  # as the renderer passes them
    c, s = np.cos(tile.angle_rad), np.sin(tile.angle_rad)
    x = (c * (e - tile.offset_m[1]) - s * (n - tile.offset_m[0])) / tile.texel_m
    y = (s * (e - tile.offset_m[1]) + c * (n - tile.offset_m[0])) / tile.texel_m
    lev = np.clip(np.log2(np.maximum(fp / tile.texel_m, 1e-6)), 0, len(tile.levels) - 1.001)
    l0 = np.floor(lev).astype(int)
    frac = (lev - l0).astype(np.float32)

    def wrap(img, x, y):  # the plain lookup: two-dimensional indices, floor modulo
        h, w = img.shape
        x0, y0 = np.floor(x), np.floor(y)
        fx, fy = (x - x0).astype(np.float32), (y - y0).astype(np.float32)
        xi, yi = x0.astype(np.int64) % w, y0.astype(np.int64) % h
        xj, yj = (xi + 1) % w, (yi + 1) % h
        return (img[yi, xi] * (1 - fx) + img[yi, xj] * fx) * (1 - fy) + (img[yj, xi] * (1 - fx) + img[yj, xj] * fx) * fy

    assert np.array_equal(wrap(tile.levels[0], x, y), _bilinear_wrap(tile.levels[0], x, y))
    plain = np.zeros_like(x, dtype=np.float32)
    for li in range(len(tile.levels)):
        w = np.where(l0 == li, 1.0 - frac, 0.0) + np.where(l0 + 1 == li, frac, 0.0)
        sel = np.flatnonzero(w > 0)
        if sel.size:
            half = 0.5 * (2**li - 1)  # a level-li texel's centre in level-0 texels, past its first
            plain[sel] += w[sel].astype(np.float32) * wrap(tile.levels[li], (x[sel] - half) / 2**li, (y[sel] - half) / 2**li)
    got = tile.sample(n, e, fp)
    assert got.dtype == np.float32 and np.array_equal(got, plain)
    assert 0.5 < np.std(got) < 1.5  # a textured tile, not zeros


def test_a_coarse_mip_level_keeps_each_texel_where_it_is():
    """A texel's mark, sampled at mip level L, has its centroid on the texel, not (2^L - 1) / 2 texels off.

    A 64 x 64 tile (levels of 64, 32, 16 and 8 texels) holds one bright texel; over every position in an
    aligned 8 x 8 block (so every phase of the level-3 averaging), the centroid of the sampled image (on a
    1/8-texel grid) moves by nothing at levels 0-3.  Unshifted mip coordinates put it half a coarse texel less
    one half off: -0.5, -1.5, -3.5.
    """
    from pipeline.tools.simulator.terrain import DetailTile, _pyramid

    g = np.arange(-24.0, 40.0, 0.125)
    X, Y = np.meshgrid(g, g)  # angle 0, no offset, 1 m texels: x = east, y = north in texels
    for level in range(4):
        shift = []
        for i in range(8, 16):
            for j in range(8, 16):
                tile = np.zeros((64, 64), np.float32)
                tile[i, j] = 1.0
                t = DetailTile(_pyramid(tile), 1.0, 0.0, (0.0, 0.0))
                assert len(t.levels) == 4
                img = t.sample(Y.ravel(), X.ravel(), np.full(X.size, 2.0**level, np.float32)).reshape(X.shape)
                img = np.where((np.abs(X - j) < 20) & (np.abs(Y - i) < 20), img, 0.0)  # this copy of the periodic tile
                shift.append([(img * X).sum() / img.sum() - j, (img * Y).sum() / img.sum() - i])
        assert np.abs(np.mean(shift, axis=0)).max() < 1e-3, (level, np.mean(shift, axis=0))


def test_supersampled_render_integrates_the_pixel(small_scene):
    """s x s rays per pixel: the sub-pixel camera tiles each pixel (its sub-pixel centres average to the pixel's
    centre), and the image converges with s toward the pixel's area average -- 2 x 2 is nearer 4 x 4 than one
    ray per pixel is, and one ray per pixel is the default."""
    from pipeline.tools.simulator.render import supersampled

    c2 = supersampled(CAM, 2)
    sub = np.array([[2 * 10 + i, 2 * 7 + j] for i in (0, 1) for j in (0, 1)], float)
    rays = c2.unproject(sub)
    centre = CAM.unproject(np.array([[10.0, 7.0]]))[0]
    mean = rays.mean(axis=0) / np.linalg.norm(rays.mean(axis=0))
    assert np.degrees(np.arccos(np.clip(mean @ centre, -1, 1))) < 0.01
    assert not np.allclose(rays, centre)  # four distinct rays
    T = _look(np.array([0.0, 0.0, -1.6]), [4.0, 0.5, 0.0])
    quiet = __import__("pipeline.tools.simulator.render", fromlist=["Sensor"]).Sensor(read_noise_e=0.0, full_well_e=1e12)
    img = {s: render_image(small_scene, CAM, T, LIGHT, seed=5, sensor=quiet, supersample=s).astype(float) for s in (1, 2, 4)}
    d1, d2 = np.abs(img[1] - img[4]).mean(), np.abs(img[2] - img[4]).mean()
    assert 0 < d2 < 0.7 * d1
    assert np.array_equal(render_image(small_scene, CAM, T, LIGHT, seed=5),
                          render_image(small_scene, CAM, T, LIGHT, seed=5, supersample=1))
