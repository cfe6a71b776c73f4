"""A picked spot's height from the stereo points (stages/pick/stereo_height.py): the rule, and rocks' tops
against the truth on two seeded scenes (the sample and the mini stations)."""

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


@pytest.mark.parametrize("scene", ["sample", "mini"])
def test_rock_tops_nearer_the_truth_than_the_dem(scene, sample_runs, mini_runs):
    runs = sample_runs if scene == "sample" else mini_runs
    rows = [r for sid in ("A", "B") for r in _target_errors(runs["build"], runs["root"], sid)]
    rock = np.array([(a, b) for k, a, b, *_ in rows if k == "rock"])  # picked - true height (m): stereo, DEM alone
    soil = np.array([(a, s) for k, a, _, _, s in rows if k == "soil"])  # ... and the pick's sigma
    assert len(rock) >= 3 and len(soil) >= 2
    assert all(f.startswith("stereo points") for _, _, _, f, _ in rows)
    # a rock's top: the DEM's kernel rounds it off by a centimetre or more; the stereo points come nearer on
    # every rock, and are never high (what is left is the stereo's own rounding at the crest)
    assert np.all(np.abs(rock[:, 0]) <= np.abs(rock[:, 1]) + 0.0005) and np.all(rock[:, 0] < 0.005)
    med, med_dem = np.median(np.abs(rock), axis=0)
    assert 0.0005 < med < 0.012 and med < med_dem - 0.001
    # soils: within 3 sigma of the pick's own height sigma
    assert np.all(np.abs(soil[:, 0]) <= 3 * soil[:, 1]) and 0.0 < np.median(np.abs(soil[:, 0])) < 0.010
