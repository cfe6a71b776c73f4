"""A picked spot's height from the stereo points (stages/pick/stereo_height.py): the rule, and rocks' tops
against the truth on the mini stations A and B (the sample and the dunes scene: benchmarks/bench_terrain.py,
which prints both heights against the truth)."""

from __future__ import annotations

import numpy as np
import pytest

from pipeline.errors import TargetRefused
from pipeline.frames import invert_T, transform_points
from pipeline.rover_model import RoverModel
from pipeline.settings import PickSettings
from pipeline.station import Station
from pipeline.targets import Target
from pipeline.terrain_products import TerrainProducts
from pipeline.workspace import Workspace
from stages.pick import stereo_height as sh
from stages.pick.picking import pick
from stages.simulator.truth import StationTruth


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
        except TargetRefused:
            continue
        out.append((t["kind"], p[2] - a.site_ned_m[2], p[2] - b.site_ned_m[2], a.detail["height_from"], a.sigma_m))
    return out


def test_rock_tops_nearer_the_truth_than_the_dem(mini_runs):
    rows = [r for sid in ("A", "B") for r in _target_errors(mini_runs["build"], mini_runs["root"], sid)]
    rock = np.array([(a, b) for k, a, b, *_ in rows if k == "rock"])  # picked - true height (m): stereo, DEM alone
    soil = np.array([(a, s) for k, a, _, _, s in rows if k == "soil"])  # ... and the pick's sigma
    assert len(rock) >= 3 and len(soil) >= 2
    assert all(f.startswith("stereo points") for _, _, _, f, _ in rows)
    # a rock's top: the DEM's kernel rounds it off by a centimetre or more; the stereo points come nearer on
    # every rock, and are never high (what is left is the stereo's own rounding at the crest)
    assert np.all(np.abs(rock[:, 0]) <= np.abs(rock[:, 1]) + 0.0005) and np.all(rock[:, 0] < 0.005)
    med, med_dem = np.median(np.abs(rock), axis=0)
    assert 0.0005 < med < 0.015 and med < med_dem - 0.001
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
    from stages.terrain.stereo import rectification

    model = RoverModel.load("zhurong-nominal")
    return model, rectification(model, "navcam_left", "navcam_right", 1)


def _crest(monkeypatch, crest_rect, d_above, d_below, band=(-1, 3)):
    """A rectified disparity image (uint16 store) with ``d_above`` above a NaN band of rows around the clicked
    pixel's row, ``d_below`` below it; returns the click (original pixel) and its rectified row."""
    import stages.pick.picking as pk
    from pipeline.rectify import rectify_points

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
