"""Sub-pixel refinement of SGBM's disparity (stages/terrain/subpixel.py): no pixel-locking, no bias, on
synthetic rectified pairs of a slanted textured plane with a known sub-pixel disparity.

The texture is band-limited (a sum of sinusoids below 0.3 cycle/px) and evaluated where each camera sees
it, so neither image is interpolated: what is measured is the matcher, not the rendering.
"""

import numpy as np
import pytest

from pipeline.inputs.settings import StereoSettings
from stages.terrain.stereo import SUBPIXEL_ROUNDING_PX, match, sgbm
from stages.terrain.subpixel import locking_ratio, refine

H, W = 200, 360
CROP = (slice(10, -10), slice(90, -10))  # SGBM's search room on the left, the windows' margins


def _texture(x, y, seed, n=80, kmax=0.3, angles=(0.0, np.pi)):
    rng = np.random.default_rng(seed)
    out = np.zeros(x.shape)
    for _ in range(n):
        k = kmax * np.sqrt(rng.uniform(0.01, 1.0))
        th, ph = rng.uniform(*angles), rng.uniform(0, 2 * np.pi)
        out += np.cos(2 * np.pi * k * (np.cos(th) * x + np.sin(th) * y) + ph) / np.sqrt(k)
    return out


def _pair(seed=5, slope=0.06, d0=20.0, dy=0.0, angles=(0.0, np.pi), slope_x=0.011):
    """8-bit left and right images of a plane whose disparity grows downward by ``slope`` px per row (the
    ground) and across by ``slope_x`` per column (every fraction in every row), the right image's rows ``dy`` px
    off (left row y shows what right row y - dy shows), 1 DN noise."""
    y, x = np.mgrid[0:H, 0:W].astype(float)
    d_true = d0 + slope * y + slope_x * x
    left = _texture(x, y, seed, angles=angles)
    # left (x, y) is right (x - d(x, y), y - dy): right column x shows left column (x + d0 + slope y) / (1 - slope_x)
    right = _texture((x + d0 + slope * y) / (1.0 - slope_x), y + dy, seed, angles=angles)
    k, m = 40.0 / left.std(), left.mean()
    rng = np.random.default_rng(seed + 1)

    def u8(a):
        return np.clip(np.rint((a - m) * k + 120 + rng.normal(0, 1.0, a.shape)), 0, 255).astype(np.uint8)

    return u8(left), u8(right), d_true.astype(np.float32)


def _error_by_fraction(d, d_true, bins=8):
    """The mean error in each eighth of the true disparity's fractional part."""
    e, f = (d - d_true)[CROP], (d_true - np.floor(d_true))[CROP]
    ok = np.isfinite(e)
    k = np.minimum((f[ok] * bins).astype(int), bins - 1)
    return np.array([e[ok][k == i].mean() for i in range(bins)]), e[ok]


@pytest.mark.parametrize("seed, slope", [(5, 0.06), (9, 0.02), (13, 0.11)])
def test_refined_disparity_is_not_pixel_locked_and_unbiased(seed, slope):
    s = StereoSettings(num_disparities_px=64)
    left, right, d_true = _pair(seed, slope)
    d = match(sgbm(s, 1), left, right, s)
    # SGBM's own sub-pixel step, the problem: fractions piled at whole pixels, the error swinging with them
    swing, _ = _error_by_fraction(d, d_true)
    assert locking_ratio(d[CROP]) > 3.0 and swing.max() - swing.min() > 0.2
    ref, figs = refine(d, left, right, s.subpixel_window_px, min_disparity_px=-SUBPIXEL_ROUNDING_PX)
    assert np.array_equal(np.isfinite(ref), np.isfinite(d))  # refines, never invents or drops a match
    assert 0.95 < locking_ratio(d_true[CROP]) < 1.05
    assert 0.85 < locking_ratio(ref[CROP]) < 1.25  # the fractions spread (nearly) as evenly as the truth's
    assert figs.locking_before > 3.0 and 0.85 < figs.locking_after < 1.25 and figs.refined > 0.98
    by_frac, e = _error_by_fraction(ref, d_true)
    assert np.all(np.abs(by_frac) < 0.03), by_frac  # SGBM's: +-0.1 to 0.2 px
    assert abs(e.mean()) < 0.01 and 0.01 < np.sqrt(np.mean(e**2)) < 0.08  # noise remains (1 DN), no bias


def test_rows_off_by_a_fraction_are_followed_with_the_row_model():
    """Texture oriented at 45 degrees (x and y gradients correlated, like foreshortened ground) and right rows
    0.3 px off: a horizontal-only estimate reads the row offset as disparity; given the row model it does not."""
    s = StereoSettings(num_disparities_px=64)
    left, right, d_true = _pair(21, 0.05, dy=0.3, angles=(np.pi / 4 - 0.3, np.pi / 4 + 0.3))
    d = match(sgbm(s, 1), left, right, s)
    blind, _ = refine(d, left, right, 7)
    ref, _ = refine(d, left, right, 7, row_model_px=(0.3, 0.0, 0.0))
    assert abs(np.nanmean((blind - d_true)[CROP])) > 0.15
    assert abs(np.nanmean((ref - d_true)[CROP])) < 0.02


def test_off_flat_and_floor():
    rng = np.random.default_rng(0)
    left = rng.integers(0, 255, (40, 60)).astype(np.uint8)
    d = np.full((40, 60), 2.5, np.float32)
    d[:5] = np.nan
    same, figs = refine(d, left, left, 0)  # window 0: SGBM's as it is
    assert np.array_equal(same, d, equal_nan=True) and figs.refined == 0
    flat = np.full((40, 60), 100, np.uint8)  # no gradient anywhere: every match kept as SGBM gave it
    kept, figs = refine(d, flat, flat, 7)
    assert np.array_equal(kept, d, equal_nan=True) and figs.kept_flat == 1.0
    near0 = np.full((40, 60), 0.02, np.float32)  # SGBM near its floor, the truth below it
    xs = np.arange(60, dtype=float)

    def tex(x):
        return 120 + 40 * np.sin(0.9 * x) + 30 * np.cos(0.37 * x)

    l8 = np.tile(tex(xs), (40, 1)).astype(np.float32)
    r8 = np.tile(tex(xs - 0.3), (40, 1)).astype(np.float32)  # R(x) = L(x - 0.3): d = -0.3
    low, _ = refine(near0, l8, r8, 7, min_disparity_px=-SUBPIXEL_ROUNDING_PX)
    inner = low[8:-8, 8:-8]
    assert np.all(inner >= np.float32(-SUBPIXEL_ROUNDING_PX)) and np.all(inner < 0)  # not below the matcher's floor


def _true_disparity(station_dir, ctx, rect, pair_id):
    """The true rectified disparity of a simulated pair at every rectified left pixel (NaN: sky, or hidden from
    the right camera): the left pixel's ray of the true camera cast on the scene, the hit projected by the true
    right camera and rectified as the stage rectifies (the planning model)."""
    from pipeline.geometry.frames import invert_T, transform_points
    from pipeline.stereo.rectify import rectify_points
    from pipeline.tools.simulator.scene import Scene
    from pipeline.tools.simulator.truth import StationTruth

    truth = StationTruth.of(station_dir)
    nav = ctx.station.navcam
    yaw, pitch = truth.mast[pair_id]
    cam_l, cam_r = (truth.rover.camera(c).scaled(rect.scale) for c in (nav.camera_left, nav.camera_right))
    T_l, T_r = (truth.T_site_rover @ truth.rover.T_rover(c.frame, yaw, pitch) for c in (cam_l, cam_r))
    mx, my = rect.maps_left
    h, w = mx.shape
    uv = np.column_stack([mx.ravel(), my.ravel()]).astype(float)
    ok = np.flatnonzero((uv[:, 0] >= 0) & (uv[:, 1] >= 0))
    o = transform_points(T_l, cam_l.ray_origins(uv[ok]))
    dirs = cam_l.unproject(uv[ok]) @ T_l[:3, :3].T
    scene = Scene(truth.terrain)
    t, _, _ = scene.cast(o.astype(np.float32), dirs.astype(np.float32))
    hit = np.isfinite(t)
    P = o[hit] + dirs[hit] * t[hit, None]
    pc = transform_points(invert_T(T_r), P)
    uvr = np.full((len(P), 2), -1e9)
    front = cam_r.depth(pc) > 0.3
    uvr[front] = cam_r.project(pc[front])
    to = P - T_r[:3, 3]
    dist = np.linalg.norm(to, axis=1)
    tr, _, _ = scene.cast(np.broadcast_to(T_r[:3, 3], to.shape).astype(np.float32), (to / dist[:, None]).astype(np.float32))
    seen = front & cam_r.in_image(uvr, 2.0) & (tr > dist - 0.01)
    out = np.full(h * w, np.nan)
    idx = ok[hit][seen]
    u_right = rectify_points(rect, ctx.model.camera(nav.camera_right).scaled(rect.scale), "right", uvr[seen])[:, 0]
    out[idx] = idx % w - u_right
    return out.reshape(h, w)


def test_the_stereo_stage_stores_unlocked_disparities_on_a_mini_station(mini_build, tmp_path):
    """The stage as the day runs it, on the mini station A against its truth: SGBM's own disparities locked
    (figures), the stored ones not, and their error flat in the true disparity's fraction."""
    from pipeline.app.day import make_request, open_day, run_stages
    from pipeline.products.artifacts import load_disparity16
    from pipeline.stereo.points import disparity_px
    from pipeline.stereo.rectify import rectification
    from tests.conftest import MINI_SETTINGS

    request = make_request(mini_build / "A", settings_file=MINI_SETTINGS, until="stereo")
    _, log = run_stages(request, tmp_path / "ws")
    figs = next(s for s in log["stages"] if s["stage"] == "stereo")["figures"]["subpixel"]
    assert all(f["locking_before"] > 2.0 and 0.85 < f["locking_after"] < 1.2 and f["refined"] > 0.9 for f in figs)
    d = disparity_px(load_disparity16(tmp_path / "ws", "001"))
    ctx = open_day(request, tmp_path / "ws2")
    nav, s = ctx.station.navcam, ctx.settings.terrain.stereo
    rect = rectification(ctx.model, nav.camera_left, nav.camera_right, s.downscale)
    d_true = _true_disparity(mini_build / "A", ctx, rect, "001")
    ok = np.isfinite(d) & np.isfinite(d_true) & (np.abs(d - d_true) < 1.0)
    assert ok.sum() > 50_000 and 0.85 < locking_ratio(d[ok]) < 1.2
    e, f = (d - d_true)[ok], d_true[ok] % 1.0
    by_frac = np.array([e[(f >= k / 8) & (f < (k + 1) / 8)].mean() for k in range(8)])
    assert np.all(np.abs(by_frac - e.mean()) < 0.03), by_frac  # SGBM's own: +-0.1 px
    assert abs(e.mean()) < 0.05 and 0.02 < np.sqrt(np.mean(e**2)) < 0.3


def test_an_even_refinement_window_is_refused(tmp_path):
    """An even box has no centre pixel (cv2's anchor at k/2): the window would sit half a pixel aside and bias
    sloped ground by half a pixel times the slope; settings refuse it naming the field (exit 2)."""
    from pipeline.errors import BadInput
    from pipeline.inputs.settings import Settings

    p = tmp_path / "settings.yaml"
    for ok in (0, 7, 9):
        p.write_text(f"terrain:\n  stereo:\n    subpixel_window_px: {ok}\n")
        assert Settings.load(p).terrain.stereo.subpixel_window_px == ok
    p.write_text("terrain:\n  stereo:\n    subpixel_window_px: 8\n")
    with pytest.raises(BadInput, match=r"terrain\.stereo\.subpixel_window_px: an odd window .*not 8"):
        Settings.load(p)
