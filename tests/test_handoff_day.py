"""The cross-station day on the mini stations (fast): the displacement against the truth, and a refused
attempt that is written, reaches the sheet with its gate and shows in ``mastaim status``."""

from __future__ import annotations

import json
import os
import shutil

import numpy as np
import yaml
from scipy.spatial.transform import Rotation
from scipy.stats import chi2

from pipeline.geometry.frames import hpr_deg_from_T_site_rover
from pipeline.inputs.station import Station
from pipeline.products.artifacts import load_displacement
from pipeline.tools.simulator.truth import StationTruth
from tests.conftest import MINI_SETTINGS


def test_mini_displacement_against_the_truth(mini_runs):
    rec = load_displacement(mini_runs["root"] / "B")
    build = mini_runs["build"]
    assert rec.passed and rec.failed_gates == [] and rec.estimate is not None
    assert {g.name for g in rec.gates} >= {"shared_ground_m2", "coarse_inliers", "inliers", "bearing_spread_deg",
                                           "range_spread_m", "sigma_heading_deg", "sigma_position_m", "rms_px"}
    Tt = StationTruth.of(build / "B").T_site_rover
    trav = float(np.linalg.norm(Tt[:2, 3] - StationTruth.of(build / "A").T_site_rover[:2, 3]))
    T = rec.T_site_rover
    e6 = np.r_[Rotation.from_matrix(T[:3, :3] @ Tt[:3, :3].T).as_rotvec(), T[:3, 3] - Tt[:3, 3]]
    err = float(np.linalg.norm(e6[3:]))
    _, ht = hpr_deg_from_T_site_rover(Tt)
    odo = float(np.linalg.norm(np.array(Station.open(build / "B").info.rover_pose.position_ned_m) - Tt[:3, 3]))
    # 512-px navcams: a quarter of the sample's resolution, so looser bands than the benchmark's 0.2 % / 0.05 deg
    assert 0 < err / trav < 0.005 and 0 < abs(rec.estimate.heading_deg - ht[0]) < 0.15
    assert err < odo / 10
    assert 0 < float(e6 @ np.linalg.solve(rec.cov, e6)) < chi2.ppf(0.999, 6)  # the covariance is not optimistic
    used = [p for p in rec.pairs if p.inliers]
    assert len(used) >= 2 and sum(p.inliers for p in used) == rec.inliers
    # the cross-station refinement moved B's keypoints by a pixel or so (SIFT under the view change), most kept
    assert rec.inliers <= rec.refined and rec.refined > rec.refine_dropped >= 0
    assert 0.05 < rec.refine_moved_px < 3.0


def _moved_station(src, dst, dn_m: float):
    """A copy of station ``src`` (images hard-linked) whose telemetry puts it ``dn_m`` further north."""
    shutil.copytree(src, dst, copy_function=os.link)
    f = dst / "station.yaml"
    info = yaml.safe_load(f.read_text())
    info["rover_pose"]["position_ned_m"][0] += dn_m
    f.unlink()  # a hard link: never edit it in place
    f.write_text(yaml.safe_dump(info, sort_keys=False))
    return dst


def test_refused_attempt_is_written_and_reaches_the_sheet(mini_runs, tmp_path):
    from typer.testing import CliRunner

    from pipeline.app.cli import app
    from pipeline.app.day import make_request, run_day

    st = _moved_station(mini_runs["build"] / "B", tmp_path / "B", 80.0)  # the prior: far from anything A saw
    ws = tmp_path / "wsB"
    shutil.copytree(mini_runs["root"] / "B", ws, ignore=shutil.ignore_patterns(".lock"))  # stereo and cloud stay fresh
    res = run_day(make_request(st, settings_file=MINI_SETTINGS, previous=mini_runs["root"] / "A"), ws)
    rec = load_displacement(ws)
    assert not rec.passed and rec.failed_gates == ["shared_ground_m2"] and rec.estimate is None
    assert "look-back" in rec.reason and rec.gates[0].value < rec.gates[0].threshold
    on_disk = json.loads((ws / "stages" / "displacement" / "displacement.json").read_text())
    assert on_disk["passed"] is False and on_disk["schema_id"] == "mastaim.displacement/1"
    assert all({"name", "value", "threshold", "sense", "passed"} <= set(g) for g in on_disk["gates"])
    refused = {r["target_id"]: r for r in res.refused}
    assert refused["soil_far"]["check"] == "displacement:shared_ground_m2"
    assert res.sheet["rover_pose"]["source"] == "telemetry"
    r = CliRunner().invoke(app, ["status", str(ws), "--json"])
    assert r.exit_code == 0, r.output
    doc = json.loads(r.stdout)
    assert doc["displacement"]["passed"] is False and doc["displacement"]["failed_gates"] == ["shared_ground_m2"]


def test_features_computed_on_a_second_process_are_the_features_computed_here(mini_runs):
    """``warm`` shares the pairs' features between this process and a spawned one: the same keypoints,
    descriptors, points and refined disparities as computed in place, every pair (none read from the stored
    product: ``use_stored=False``)."""
    import multiprocessing
    from concurrent.futures import ProcessPoolExecutor

    from pipeline.products.features import _pair_in_worker
    from pipeline.rover.model import RoverModel
    from pipeline.run.workspace import Workspace
    from stages.displacement.features3d import StationFeatures, warm

    st = Station.open(mini_runs["build"] / "B")
    model = RoverModel.load(st.rover_ref())
    ids = [p.id for p in st.navcam.pairs]
    here = StationFeatures(st, Workspace(mini_runs["root"] / "B"), model, use_stored=False)
    shared = StationFeatures(st, Workspace(mini_runs["root"] / "B"), model, use_stored=False)
    assert warm([(shared, p) for p in ids], workers=2) >= 1  # the worker took some (however the two split them)
    assert set(shared._cache) == set(ids) and sorted(shared.extracted) == sorted(ids) and shared.loaded == []
    with ProcessPoolExecutor(1, mp_context=multiprocessing.get_context("spawn")) as ex:  # every pair on the worker
        there = [here.of_product(ex.submit(_pair_in_worker, str(st.root), str(mini_runs["root"] / "B"),
                                           (model.config, model.path, model.sha256), here.options, p).result())
                 for p in ids]
    for p, c in zip(ids, there):
        a, b = here.pair(p), shared._cache[p]
        assert np.array_equal(a.feats.descriptors, c.feats.descriptors) and np.array_equal(a.rect_uvd, c.rect_uvd)
        for x, y in ((a.feats.keypoints, b.feats.keypoints), (a.feats.descriptors, b.feats.descriptors),
                     (a.p_rover, b.p_rover), (a.rect_uvd, b.rect_uvd), (a.sigma_m, b.sigma_m)):
            assert x.shape == y.shape and x.size and np.array_equal(x, y)
