"""A picked spot's height from the stereo points (stages/pick/stereo_height.py): the rule, and rocks' tops
against the truth on the mini stations A and B (the sample and the dunes scene: benchmarks/bench_terrain.py,
which prints both heights against the truth)."""

from __future__ import annotations

import numpy as np
import pytest

from pipeline.errors import TargetRefused
from pipeline.geometry.frames import invert_T, transform_points
from pipeline.inputs.settings import PickSettings
from pipeline.inputs.station import Station
from pipeline.inputs.targets import Target
from pipeline.products.terrain import TerrainProducts
from pipeline.rover.model import RoverModel
from pipeline.run.workspace import Workspace
from pipeline.tools.simulator.truth import StationTruth
from stages.pick import stereo_height as sh
from stages.pick.picking import pick


class _WS:
    """A workspace whose stereo stage is there (the points come from the patched search)."""

    class _P:
        def exists(self):
            return True

    def path(self, stage, name):
        return self._P()


def _with_points(monkeypatch, pts, ids=None):
    pts = np.asarray(pts, float)
    ids = np.array(ids if ids is not None else ["000"] * len(pts), dtype=object)

    def near(ws, station, model, n, e, h, radius, margin_px=2):
        k = np.hypot(pts[:, 0] - n, pts[:, 1] - e) <= radius
        return pts[k], ids[k]

    monkeypatch.setattr(sh, "stereo_points_near", near)


def test_median_of_the_points_within_the_radius(monkeypatch):
    # nine points within 1 cm (heights up 0.10 .. 0.18 m: median 0.14) and one far higher point 3 cm away
    pts = [[0.005 * np.cos(a), 0.005 * np.sin(a), -(0.10 + 0.01 * k)] for k, a in enumerate(np.linspace(0, 6, 9))]
    pts.append([0.03, 0.0, -0.50])
    _with_points(monkeypatch, pts, ["001"] * 5 + ["003"] * 5)
    r = sh.stereo_height(_WS(), object(), object(), 0.0, 0.0, 0.12, 0.01, 8, 0.04)
    assert 0.14 - 1e-9 < r.height_m < 0.14 + 1e-9 and r.count == 9 and r.radius_m == 0.01
    assert r.pairs == ("001", "003")
    assert 0.01 < r.spread_m < 0.06  # 1.4826 x MAD of 0.10 .. 0.18


def test_too_few_within_the_radius_takes_the_nearest_min_points(monkeypatch):
    # 3 points within 1 cm, 5 more between 1.5 and 3.5 cm: the nearest 8 are all of them; radius = the farthest
    d = [0.002, 0.004, 0.006, 0.015, 0.02, 0.025, 0.03, 0.035]
    h = [0.30, 0.31, 0.32, 0.20, 0.21, 0.22, 0.23, 0.24]
    _with_points(monkeypatch, [[x, 0.0, -z] for x, z in zip(d, h)] + [[0.039, 0.0, -0.9]])
    r = sh.stereo_height(_WS(), object(), object(), 0.0, 0.0, 0.2, 0.01, 8, 0.04)
    assert r.count == 8 and abs(r.radius_m - 0.035) < 1e-12
    assert abs(r.height_m - np.median(h)) < 1e-12
    assert sh.stereo_height(_WS(), object(), object(), 0.0, 0.0, 0.2, 0.01, 10, 0.04) is None  # 9 within 4 cm


def test_no_stereo_no_height():
    assert sh.stereo_height(None, None, None, 0.0, 0.0, 0.0, 0.01, 8) is None


# --- a spot at a crest: the crest's ray (stages/pick/stereo_height.py: crest_band_row, crest_height) ----------

def _column(far=30.0, near=36.0, band=(20, 24), h=60):
    """A rectified disparity column: ``far`` above a dropped band of rows ``band`` (inclusive), ``near`` below."""
    col = np.full(h, np.nan)
    col[:band[0]], col[band[1] + 1:] = far, near
    return col


def test_the_crest_band_a_spot_lies_at():
    col = _column()  # band 20..24: its middle row 22 is where the far surface gives way to the near one
    assert sh.crest_band_row(col, 23.0, 3.0, 5.0) == (22.0, 36.0)  # in the band's near half; the near match's d
    assert sh.crest_band_row(col, 22.0, 3.0, 5.0) == (22.0, 36.0)  # on its middle row
    assert sh.crest_band_row(col, 29.0, 3.0, 5.0) == (22.0, 36.0)  # 5 rows below its last row: still within reach
    assert sh.crest_band_row(col, 29.5, 3.0, 5.0) is None  # beyond the reach
    assert sh.crest_band_row(col, 21.9, 3.0, 5.0) is None  # the far half: the ground behind, not the crest
    assert sh.crest_band_row(col, 10.0, 3.0, 5.0) is None  # on the far surface, no band below it counts
    assert sh.crest_band_row(_column(far=34.0), 23.0, 3.0, 5.0) is None  # a 2-px step: no occlusion edge
    assert sh.crest_band_row(_column(far=33.0), 23.0, 3.0, 5.0) is None  # exactly the jump: not more than it
    assert sh.crest_band_row(_column(far=32.9), 23.0, 3.0, 5.0) == (22.0, 36.0)
    assert sh.crest_band_row(_column(far=36.0, near=30.0), 23.0, 3.0, 5.0) is None  # the near surface above
    top = _column(band=(0, 24))
    top[-1] = 30.0  # (a far value at the column's other end must not stand in for the row above row 0)
    assert sh.crest_band_row(top, 23.0, 3.0, 5.0) is None  # nothing matched above the band
    assert sh.crest_band_row(_column(band=(50, 59)), 56.0, 3.0, 5.0) is None  # nothing matched below it
    assert sh.crest_band_row(_column(band=(20, 21)), 24.0, 3.0, 5.0) == (20.5, 36.0)  # a short band, half rows
    face = _column()
    face[25:] = 36.0 + 0.5 * np.arange(35)  # the rock's face nears the camera row by row
    assert sh.crest_band_row(face, 23.0, 3.0, 5.0) == (22.0, 36.0)  # the band's first near match
    assert sh.crest_band_row(_column(), -1.0, 3.0, 5.0) is None and sh.crest_band_row(_column(), 60.0, 3.0, 5.0) is None


class _CrestPair:
    def __init__(self, pid="000"):
        self.id, self.yaw_deg, self.pitch_deg = pid, 0.0, -20.0


class _Pairs:
    """A station whose rover frame (x up, z forward) stands at the site origin facing north, its pairs all taken
    at the same angles."""

    def __init__(self, ids=("000",)):
        self.navcam = type("N", (), {"camera_left": "navcam_left", "pairs": [_CrestPair(i) for i in ids]})

    def T_site_rover(self):
        T = np.eye(4)
        T[:3, :3] = [[0.0, 0.0, 1.0], [0.0, 1.0, 0.0], [-1.0, 0.0, 0.0]]  # rover x -> up, y -> east, z -> north
        return T


@pytest.fixture(scope="module")
def crest_scene():
    """The rectified pair of the nominal navcams, a pair's rectified frame in site, and a crest point C on the ray
    of rectified pixel (u0, v0) at 6 m depth."""
    from pipeline.stereo.rectify import rectification

    model = RoverModel.load("zhurong-nominal")
    rect = rectification(model, "navcam_left", "navcam_right", 1)
    w, h = rect.size
    u0, v0 = w // 2 + 37, h // 2 + 91
    T = sh.T_site_rect(_Pairs(), model, model.camera("navcam_left").frame, rect, _CrestPair())
    ray = T[:3, :3] @ np.array([(u0 - rect.cx_px) / rect.f_px, (v0 - rect.cy_px) / rect.f_px, 1.0])
    return model, rect, T, u0, v0, ray, T[:3, 3] + 6.0 * ray


def _band_image(rect, T, spot, mid_row, depth_near_m, far_px=8.0, half_width=0):
    """A stored disparity whose column under ``spot`` (site point; and ``half_width`` columns either side) has a
    dropped band of 5 rows around ``mid_row``, the ground's disparity above and the rock's (at ``depth_near_m``)
    below; every other column is the rock everywhere (no band)."""
    w, h = rect.size
    x = T[:3, :3].T @ (spot - T[:3, 3])
    c = int(np.rint(rect.f_px * x[0] / x[2] + rect.cx_px))
    d_rock = rect.f_px * rect.baseline_m / depth_near_m
    d = np.full((h, w), d_rock)
    cs = slice(c - half_width, c + half_width + 1)
    d[:, cs] = np.nan
    d[:mid_row - 2, cs], d[mid_row + 3:, cs] = d_rock - far_px, d_rock
    return np.where(np.isfinite(d), np.rint(d * 16) + 1, 0).astype(np.uint16)


def _ray_up_over(T, rect, u, v, n, e):
    """Height up of the ray of rectified pixel (u, v) where it passes over (n, e) (NED site)."""
    r = T[:3, :3] @ np.array([(u - rect.cx_px) / rect.f_px, (v - rect.cy_px) / rect.f_px, 1.0])
    s = (np.array([n, e]) - T[:3, 3][:2]) @ r[:2] / (r[:2] @ r[:2])
    return -(T[:3, 3][2] + s * r[2])


def test_a_spot_at_a_crest_takes_the_height_of_the_crests_ray(monkeypatch, crest_scene):
    """Hand-built: the band's middle row is v0, so its ray grazes C; the rock's face below the band is 2 cm nearer
    than C.  A spot at C's (N, E) whose points sit 8 mm lower (2.9 rows down) takes C's height; 2 cm nearer the
    camera along the ray's ground track, the ray is 2 cm x tan(its depression) higher there."""
    model, rect, T, u0, v0, ray, C = crest_scene
    low = C + np.array([0.0, 0.0, 0.008])
    d16 = _band_image(rect, T, low, v0, 5.98, half_width=3)
    monkeypatch.setattr(sh, "load_disparity16", lambda ws, pair: d16)
    monkeypatch.setattr(sh, "load_rectification", lambda ws: rect)
    up, pairs = sh.crest_height(None, _Pairs(), model, C[0], C[1], -low[2], 3.0, 5.0)
    assert abs(up - (-C[2])) < 1e-5 and pairs == ("000",)  # (the ray of the spot's own column: microns off C)
    g = -ray[:2] / np.linalg.norm(ray[:2])  # toward the camera, horizontally
    tan_dep = ray[2] / np.linalg.norm(ray[:2])  # NED: the ray descends (down > 0)
    assert np.tan(np.radians(15)) < tan_dep < np.tan(np.radians(30))  # the camera looks 20 deg down
    n2, e2, ray_up = C[0] + 0.02 * g[0], C[1] + 0.02 * g[1], -C[2] + 0.02 * tan_dep
    d16 = _band_image(rect, T, np.array([n2, e2, -(ray_up - 0.008)]), v0, 5.96, half_width=3)
    up2, _ = sh.crest_height(None, _Pairs(), model, n2, e2, ray_up - 0.008, 3.0, 5.0)
    assert abs(up2 - ray_up) < 1e-5
    # points 25 mm below the ray image the spot 9 rows below the middle row (f 2375 px, 6 m), beyond the band's
    # last row + 5: not at the crest (even with no cap on the raise)
    assert sh.crest_height(None, _Pairs(), model, n2, e2, ray_up - 0.025, 3.0, 5.0, max_raise_m=1.0) is None
    # 15 mm below (5.5 rows: within the reach of 7 rows here): more than the 12 mm the stereo loses at a crest
    assert sh.crest_height(None, _Pairs(), model, n2, e2, ray_up - 0.015, 3.0, 7.0) is None
    up3, _ = sh.crest_height(None, _Pairs(), model, n2, e2, ray_up - 0.015, 3.0, 7.0, max_raise_m=0.02)
    assert abs(up3 - ray_up) < 1e-5
    # the spot's points as high as the crest (its image on the band's far half): no crest
    assert sh.crest_height(None, _Pairs(), model, C[0], C[1], -C[2] + 0.03, 3.0, 5.0) is None


def test_the_crest_is_the_spots_own_column_and_its_rock(monkeypatch, crest_scene):
    model, rect, T, u0, v0, ray, C = crest_scene
    low = C + np.array([0.0, 0.0, 0.008])
    monkeypatch.setattr(sh, "load_rectification", lambda ws: rect)
    # the band one column aside of the spot's: no crest (the spot's own column is all rock)
    x = T[:3, :3].T @ (low - T[:3, 3])
    side = low + T[:3, 0] * (1.0 / rect.f_px) * x[2]  # one rectified column to the right
    d16 = _band_image(rect, T, side, v0, 5.98)
    monkeypatch.setattr(sh, "load_disparity16", lambda ws, pair: d16)
    assert sh.crest_height(None, _Pairs(), model, C[0], C[1], -low[2], 3.0, 5.0) is None
    # the spot's column is the nearest one to its image: a quarter pixel past a column and three quarters
    for frac in (0.25, 0.75):
        u = x[0] * rect.f_px / x[2] + rect.cx_px
        spot = low + T[:3, 0] * ((np.floor(u) + frac - u) / rect.f_px) * x[2]
        d16 = _band_image(rect, T, spot, v0, 5.98)
        monkeypatch.setattr(sh, "load_disparity16", lambda ws, pair, d16=d16: d16)
        assert sh.crest_height(None, _Pairs(), model, spot[0], spot[1], -spot[2], 3.0, 5.0) is not None, frac
    # the band's first near match 5 cm in front of the ray's point over the spot: the same rock's face below its
    # top; 7 cm: the spot is not on it (ground behind a fold, or the rock's shadow); 1 or 3 cm behind the spot: the
    # spot is ground in front of a ridge, no crest
    for depth, found in ((5.95, True), (5.99, True), (5.93, False), (6.01, False), (6.03, False)):
        d16 = _band_image(rect, T, low, v0, depth)
        monkeypatch.setattr(sh, "load_disparity16", lambda ws, pair, d16=d16: d16)
        got = sh.crest_height(None, _Pairs(), model, C[0], C[1], -low[2], 3.0, 5.0, max_depth_m=0.06)
        assert (got is not None) == found, depth
    # three pairs with their bands' middle rows at v0 - 1, v0, v0 + 2: the median of their rays' heights
    rows = {"000": v0 - 1, "001": v0, "002": v0 + 2}
    imgs = {pid: _band_image(rect, T, low, r, 5.98) for pid, r in rows.items()}
    monkeypatch.setattr(sh, "load_disparity16", lambda ws, pair: imgs[pair])
    up, pairs = sh.crest_height(None, _Pairs(("000", "001", "002")), model, C[0], C[1], -low[2], 3.0, 5.0)
    ups = sorted(_ray_up_over(T, rect, x[0] * rect.f_px / x[2] + rect.cx_px, r, C[0], C[1]) for r in rows.values())
    assert pairs == ("000", "001", "002") and abs(up - ups[1]) < 1e-9 and ups[2] - ups[0] > 0.005
    assert abs(up - np.mean(ups)) > 0.0005


def test_the_crest_replaces_only_the_nearest_points_fallback(monkeypatch):
    # 3 points within 1 cm (too few), 5 more lower down: with a crest, its ray's height; the points' median kept
    d = [0.002, 0.004, 0.006, 0.015, 0.02, 0.025, 0.03, 0.035]
    z = [0.30, 0.31, 0.32, 0.20, 0.21, 0.22, 0.23, 0.24]
    _with_points(monkeypatch, [[x, 0.0, -q] for x, q in zip(d, z)])
    seen = []
    monkeypatch.setattr(sh, "crest_height", lambda *a: seen.append(a[5]) or (0.333, ("002",)))
    r = sh.stereo_height(_WS(), object(), object(), 0.0, 0.0, 0.2, 0.01, 8, 0.04, crest_jump_px=3.0)
    assert r.height_m == 0.333 and r.crest_m == 0.333 and r.pairs == ("002",) and r.count == 8
    assert abs(r.points_m - np.median(z)) < 1e-12 and seen == [r.points_m]  # asked at the points' height
    # no crest there: the nearest points' median, as before; and without crest_jump_px it is never asked
    monkeypatch.setattr(sh, "crest_height", lambda *a: None)
    r = sh.stereo_height(_WS(), object(), object(), 0.0, 0.0, 0.2, 0.01, 8, 0.04, crest_jump_px=3.0)
    assert abs(r.height_m - np.median(z)) < 1e-12 and r.crest_m is None
    monkeypatch.setattr(sh, "crest_height", lambda *a: pytest.fail("asked"))
    assert sh.stereo_height(_WS(), object(), object(), 0.0, 0.0, 0.2, 0.01, 8, 0.04).crest_m is None
    # enough points within the radius: the crest is not asked either
    assert sh.stereo_height(_WS(), object(), object(), 0.0, 0.0, 0.2, 0.01, 3, 0.04, crest_jump_px=3.0).count == 3
    # fewer than min_points within the whole support: the crest, asked at the height given (the DEM's), or none
    _with_points(monkeypatch, [[0.02, 0.0, -0.21], [0.03, 0.0, -0.23]])
    seen.clear()
    monkeypatch.setattr(sh, "crest_height", lambda *a: seen.append(a[5]) or (0.29, ("004",)))
    r = sh.stereo_height(_WS(), object(), object(), 0.0, 0.0, 0.25, 0.01, 8, 0.04, crest_jump_px=3.0)
    assert r.height_m == 0.29 and r.count == 2 and seen == [0.25] and abs(r.points_m - 0.22) < 1e-12
    assert np.isnan(r.spread_m) and r.radius_m == 0.04
    monkeypatch.setattr(sh, "crest_height", lambda *a: None)
    assert sh.stereo_height(_WS(), object(), object(), 0.0, 0.0, 0.25, 0.01, 8, 0.04, crest_jump_px=3.0) is None


def _target_errors(build, root, sid):
    """(kind, height error as picked, as the DEM alone gives it) for the truth targets of station ``sid``, m."""
    st = Station.open(build / sid)
    model = RoverModel.load(st.rover_ref())
    truth = StationTruth.of(build / sid)
    ws = Workspace(root / sid)
    terrain = TerrainProducts.load(ws.root)
    T = st.T_site_rover() @ invert_T(truth.T_site_rover)
    out = []
    for tid, t in truth.targets.items():
        if t["station"] != sid or t["occluded_from_station"] == sid:
            continue
        p = transform_points(T, np.array(t["site_ned_m"], float))
        tg = Target(id=tid, site_ned_m=tuple(float(x) for x in p), range_m=(1.0, 20.0))
        try:
            a = pick(tg, st, ws, model, terrain, settings=PickSettings())
            b = pick(tg, st, ws, model, terrain, settings=PickSettings(stereo_height=False))
            c = pick(tg, st, ws, model, terrain, settings=PickSettings(crest_reach_px=0))  # no crest rule
        except TargetRefused:
            continue
        pts = a.detail.get("stereo_points_height_m")
        out.append((t["kind"], p[2] - a.site_ned_m[2], p[2] - b.site_ned_m[2], a.detail["height_from"], a.sigma_m,
                    None if pts is None else p[2] + pts, p[2] - c.site_ned_m[2], c.detail["height_from"]))
    return out


def test_rock_tops_nearer_the_truth_than_the_dem(mini_runs):
    rows = [r for sid in ("A", "B") for r in _target_errors(mini_runs["build"], mini_runs["root"], sid)]
    rock = np.array([(a, b) for k, a, b, *_ in rows if k == "rock"])  # picked - true height (m): stereo, DEM alone
    soil = np.array([(a, s) for k, a, _, _, s, *_ in rows if k == "soil"])  # ... and the pick's sigma
    assert len(rock) >= 3 and len(soil) >= 2
    assert all(f.startswith(("stereo points", "the crest's ray")) for _, _, _, f, *_ in rows)
    # a rock's top: the DEM's kernel rounds it off by a centimetre or more; the stereo points come nearer on
    # every rock, and are never high (what is left is the stereo's own rounding at the crest)
    assert np.all(np.abs(rock[:, 0]) <= np.abs(rock[:, 1]) + 0.0005) and np.all(rock[:, 0] < 0.005)
    med, med_dem = np.median(np.abs(rock), axis=0)
    assert 0.0005 < med < 0.015 and med < med_dem - 0.001
    # a top at a crest of the navcams' view (too few points of its own): the crest's ray (the mini's B rock), nearer
    # the truth than the median of the nearest points it replaced (3.0 against 3.8 mm low), and only with the rule
    crest = [(a, pts, c, fc) for _, a, _, f, _, pts, c, fc in rows if f.startswith("the crest's ray")]
    assert len(crest) >= 1
    for a, pts, c, fc in crest:
        assert abs(a) < 0.006 and abs(a) < abs(pts) and abs(c - pts) < 1e-4 and fc.startswith("stereo points")
    # soils: within 3 sigma of the pick's own height sigma
    assert np.all(np.abs(soil[:, 0]) <= 3 * soil[:, 1]) and 0.0 < np.median(np.abs(soil[:, 0])) < 0.015


# --- navcam picks at a crest (stages/pick/picking.py: navcam_point) ---------------------------------------------

class _Pair:
    yaw_deg, pitch_deg = 0.0, -20.0


class _Station:
    class navcam:
        camera_left = "navcam_left"

    def pair(self, pid):
        return _Pair()

    def T_site_rover(self):
        return np.eye(4)


@pytest.fixture(scope="module")
def crest_rect():
    from pipeline.stereo.rectify import rectification

    model = RoverModel.load("zhurong-nominal")
    return model, rectification(model, "navcam_left", "navcam_right", 1)


def _crest(monkeypatch, crest_rect, d_above, d_below, band=(-1, 3)):
    """A rectified disparity image (uint16 store) with ``d_above`` above a NaN band of rows around the clicked
    pixel's row, ``d_below`` below it; returns the click (original pixel) and its rectified row."""
    import stages.pick.picking as pk
    from pipeline.stereo.rectify import rectify_points

    model, rect = crest_rect
    cam = model.camera("navcam_left").scaled(rect.scale)
    w, h = rect.size
    click = np.array([w / 2 + 10.3, h / 2 + 5.6])
    ru = rectify_points(rect, cam, "left", click[None])[0]
    row = int(np.rint(ru[1]))
    d = np.full((h, w), np.nan)
    d[:row + band[0]] = d_above
    d[row + band[1] + 1:] = d_below
    d16 = np.where(np.isfinite(d), np.rint(d * 16) + 1, 0).astype(np.uint16)
    monkeypatch.setattr(pk, "load_disparity16", lambda ws, pair: d16)
    monkeypatch.setattr(pk, "load_rectification", lambda ws: rect)
    # the click in full-resolution pixels of the unscaled camera
    return (click + 0.5) * rect.scale - 0.5, ru, model, rect, cam


def _range_on_click_ray(p_site, model, rect, cam, ru):
    """The rectified depth of a site point (station at the site origin) and its rectified pixel."""
    T = model.T_rover(cam.frame, _Pair.yaw_deg, _Pair.pitch_deg)
    p_left = (p_site - T[:3, 3]) @ T[:3, :3]
    pr = rect.R1 @ (p_left - np.asarray(rect.origin_left_m, float))
    return pr[2], np.array([rect.f_px * pr[0] / pr[2] + rect.cx_px, rect.f_px * pr[1] / pr[2] + rect.cy_px])


def test_a_click_on_a_crest_takes_the_rock_on_its_own_ray(monkeypatch, crest_rect):
    from stages.pick.picking import navcam_point

    # background (far, 30 px) 2 rows above the click, the rock (near, 36 px) 4 rows below: the nearest valid
    # pixel is the background, the click means the rock
    uv, ru, model, rect, cam = _crest(monkeypatch, crest_rect, 30.0, 36.0)
    p, sig, moved = navcam_point(None, _Station(), model, "000", *uv, snap_px=6.0, edge_jump_px=3.0)
    z, pix = _range_on_click_ray(p, model, rect, cam, ru)
    assert abs(z - rect.f_px * rect.baseline_m / 36.0) < 1e-6  # the rock's range ...
    assert np.allclose(pix, ru, atol=1e-6)  # ... on the clicked pixel's own ray
    assert 2.5 < moved < 4.5 and sig > 0
    moved_rock = moved
    # without the edge rule (a jump no disparity reaches), the nearest valid pixel: the ground behind
    p, _, moved = navcam_point(None, _Station(), model, "000", *uv, snap_px=6.0, edge_jump_px=1e6)
    z, pix = _range_on_click_ray(p, model, rect, cam, ru)
    assert abs(z - rect.f_px * rect.baseline_m / 30.0) < 1e-6 and np.allclose(pix, ru, atol=1e-6)
    assert 0.5 < moved < moved_rock


def test_one_surface_snaps_to_the_nearest_and_a_valid_click_keeps_its_own(monkeypatch, crest_rect):
    from stages.pick.picking import navcam_point

    # one surface either side of the band (36.5 above, 36 below: no edge): the nearest, 2 rows above
    uv, ru, model, rect, cam = _crest(monkeypatch, crest_rect, 36.5, 36.0)
    p, _, moved = navcam_point(None, _Station(), model, "000", *uv, snap_px=6.0, edge_jump_px=3.0)
    z, _ = _range_on_click_ray(p, model, rect, cam, ru)
    assert abs(z - rect.f_px * rect.baseline_m / 36.5) < 1e-6 and 0.5 < moved < 2.5
    # the clicked pixel has its own disparity (no band): it is used, nothing snapped
    uv, ru, model, rect, cam = _crest(monkeypatch, crest_rect, 30.0, 36.0, band=(1, 0))
    p, _, moved = navcam_point(None, _Station(), model, "000", *uv, snap_px=6.0, edge_jump_px=3.0)
    z, _ = _range_on_click_ray(p, model, rect, cam, ru)
    assert moved == 0.0 and abs(z - rect.f_px * rect.baseline_m / 30.0) < 1e-6
    # nothing within the snap radius: none
    uv, *_ = _crest(monkeypatch, crest_rect, 30.0, 36.0, band=(-20, 20))
    assert navcam_point(None, _Station(), model, "000", *uv, snap_px=6.0, edge_jump_px=3.0) == (None, None, None)


# --- the pick's wiring of the rule (stages/pick/picking.py) ------------------------------------------------------

def test_the_pick_passes_the_crest_settings_and_reports_the_crest(monkeypatch):
    import stages.pick.picking as pk
    from pipeline.formats.geotiff import GridSpec
    from pipeline.products.terrain import TerrainProducts

    dem = np.full((201, 201), 0.3, np.float32)
    g = GridSpec(-2.0, -2.0, 0.02, 201, 201)
    terrain = TerrainProducts(g, dem, np.full(dem.shape, 0.005, np.float32), np.zeros(dem.shape, np.uint8),
                              np.full(dem.shape, 0.5, np.float32), None)
    calls = []

    def fake(ws, station, model, n, e, h, radius, min_points, max_radius, **kw):
        calls.append(kw)
        return sh.StereoHeight(0.33, 2, 0.04, float("nan"), ("003",), crest_m=0.33, points_m=0.31)

    monkeypatch.setattr(pk, "stereo_height", fake)
    t = Target(id="t", site_ned_m=(0.0, 0.0, 0.0), range_m=(1.0, 10.0))
    pt = pick(t, None, None, None, terrain, settings=PickSettings(crest_reach_px=4.0, crest_depth_m=0.05,
                                                                  crest_raise_m=0.01))
    assert calls[-1] == {"crest_jump_px": 3.0, "crest_reach_px": 4.0, "crest_depth_m": 0.05, "crest_raise_m": 0.01}
    assert abs(-pt.site_ned_m[2] - 0.33) < 1e-9 and pt.detail["height_from"].startswith("the crest's ray")
    assert pt.detail["stereo_points_height_m"] == 0.31 and "stereo_spread_m" not in pt.detail  # no NaN written
    pick(t, None, None, None, terrain, settings=PickSettings(crest_reach_px=0))
    assert calls[-1]["crest_jump_px"] is None  # 0: no crest rule
