"""Flows on the mini stations (tests/data/mini_*.yaml, the same pipeline at 512 px): displacement accuracy and
gates, visibility with the real blocker, hand-off, closed loop on the truth.  The full-size sample day is
`make demo` and benchmarks/bench_flows.py."""

import dataclasses

import numpy as np
import pytest

from pipeline.errors import TargetRefused
from pipeline.geometry.frames import hpr_deg_from_T_site_rover, transform_points
from pipeline.inputs.station import Station
from pipeline.rover.model import RoverModel
from pipeline.run.workspace import Workspace
from pipeline.tools.simulator.closed_loop import simulate_sheet
from pipeline.tools.simulator.truth import StationTruth
from stages.displacement.estimate import estimate
from stages.displacement.features3d import StationFeatures


@pytest.fixture(scope="module")
def feats(mini_runs):
    model = RoverModel.load(mini_runs["build"] / "A" / "rover.yaml")
    A = StationFeatures(Station.open(mini_runs["build"] / "A"), Workspace(mini_runs["root"] / "A"), model)
    B = StationFeatures(Station.open(mini_runs["build"] / "B"), Workspace(mini_runs["root"] / "B"), model)
    return A, B


def _with_prior(B, dn=0.0, de=0.0, sigma=None):
    st = B.station
    p = st.info.rover_pose
    upd = {"position_ned_m": (p.position_ned_m[0] + dn, p.position_ned_m[1] + de, p.position_ned_m[2])}
    if sigma is not None:
        upd["position_sigma_m"] = sigma
    st2 = dataclasses.replace(st, info=st.info.model_copy(update={"rover_pose": p.model_copy(update=upd)}))
    B2 = StationFeatures(st2, B.ws, B.model)
    B2._cache = B._cache  # same images and stereo; only the prior differs
    return B2


def test_displacement_beats_telemetry_and_meets_targets(mini_runs, feats):
    A, B = feats
    d = estimate(A, B)
    tb, ta = StationTruth.of(mini_runs["build"] / "B"), StationTruth.of(mini_runs["build"] / "A")
    pt, ht = hpr_deg_from_T_site_rover(tb.T_site_rover)
    trav = np.linalg.norm(pt[:2] - ta.T_site_rover[:2, 3])
    err = np.linalg.norm(d.position_ned_m - pt)
    prior_err = np.linalg.norm(np.array(B.station.info.rover_pose.position_ned_m) - pt)
    # 512-px navcams (a quarter of the sample's resolution): 0.5 % / 0.15 deg (the sample: 0.2 % / 0.05 deg,
    # benchmarks/bench_flows.py and bench_handoff.py)
    assert 0 < err / trav <= 0.005 and 0 < abs(d.hpr_deg[0] - ht[0]) <= 0.15
    assert err < prior_err / 10
    assert d.passed and d.inliers >= 30 and all(g.passed for g in d.gates)
    # the error is within 3 sigma of the predicted covariance, which is not wildly pessimistic either
    sp = np.linalg.norm(d.sigma_position_m)
    assert 0.1 * sp < err < 3 * sp


def test_attempt_is_written_when_refused(feats, tmp_path):
    import json

    from pipeline.products.artifacts import DISPLACEMENT, load_displacement, save_displacement

    A, B = feats
    r = estimate(A, _with_prior(B, dn=80.0, sigma=1.0))
    assert not r.passed and r.failed_gates == ["shared_ground_m2"]
    ws = Workspace(tmp_path / "B")
    with ws.staging("displacement") as tmp:
        save_displacement(tmp, r)
        ws.commit("displacement", tmp, {"stage": "displacement", "key": "test"})
    d = json.loads(ws.path(*DISPLACEMENT).read_text())
    assert d["passed"] is False and d["gates"][0]["name"] == "shared_ground_m2" and "look-back" in d["reason"]
    assert load_displacement(ws) == r


def test_gate_no_shared_ground(feats):
    A, B = feats
    d = estimate(A, _with_prior(B, dn=80.0, sigma=1.0))
    assert not d.passed and d.failed_gates == ["shared_ground_m2"] and d.estimate is None


def test_gate_too_few_matches(feats):
    A, B = feats
    # the prior is 5 m off but claims 5 cm: no motion within its (wide) bounds is supported by the matches
    d = estimate(A, _with_prior(B, de=5.0, sigma=0.05))
    assert not d.passed and d.failed_gates[0] in ("shared_ground_m2", "coarse_inliers", "inliers", "prior_position_m")


def test_gate_prior_disagrees_with_the_images(feats):
    A, B = feats
    # the prior is 0.6 m off and claims 0.1 m: the images find the true pose, which the prior rules out
    d = estimate(A, _with_prior(B, dn=0.6, sigma=0.1))
    assert not d.passed and "prior_position_m" in d.failed_gates and d.estimate is not None


def test_hidden_target_is_refused_by_its_occlusion_shadow(mini_runs):
    """soil_hidden sits behind a 0.6-m rock the scenario put before it: the truth says the MSCam cannot see it.

    The navcams, beside the MSCam on the head, see a sliver of ground near it (points within 3 cm of it, on the
    true surface) but not the ground before it along the MSCam's line: the pick may snap, and the visibility
    check refuses the line that passes below the rock's measured crest into that shadow.  (Had the navcams
    seen nothing there, the pick would refuse it as an occlusion shadow.)  Both rules are pinned by hand on
    DEMs with a known rock in tests/test_pick_visibility.py."""
    from pipeline.inputs.targets import Target
    from pipeline.products.terrain import TerrainProducts
    from pipeline.tools.simulator.scene import Scene
    from stages.pick.picking import pick

    st = Station.open(mini_runs["build"] / "A")
    ws = Workspace(mini_runs["root"] / "A")
    model = RoverModel.load(mini_runs["build"] / "A" / "rover.yaml")
    truth = StationTruth.of(mini_runs["build"] / "A")
    p = np.array(truth.targets["soil_hidden"]["site_ned_m"])
    head = transform_points(truth.T_site_rover, model.T_rover(model.mscam.frame, 0.0, 0.0)[:3, 3][None])[0]
    ray = p - head
    t_hit, _, _ = Scene(truth.terrain).cast(head[None], (ray / np.linalg.norm(ray))[None].astype(np.float32))
    assert 0.3 < np.linalg.norm(ray) - t_hit[0] < 1.5  # hidden: the ray meets the rock well before the target
    refused = {r["target_id"]: r for r in mini_runs["A"].sheet["refused"]}["soil_hidden"]
    assert refused["check"] in ("pick", "visibility") and "occlusion shadow" in refused["reason"], refused
    hidden = next(t for t in st.targets.targets if t.id == "soil_hidden")
    terrain = TerrainProducts.load(ws.root)
    try:
        pt = pick(Target(id="soil_hidden", site_ned_m=hidden.site_ned_m, range_m=hidden.range_m), st, ws, model,
                  terrain)
    except TargetRefused as e:
        assert refused["check"] == "pick" and e.check == "pick" and "occlusion shadow" in e.reason
        return
    assert refused["check"] == "visibility" and "ground the navcams did not see" in refused["reason"]
    # the MSCam as the plan places it (the station's own pose: the DEM's frame), at mast angles 0, 0 (aimed, the head
    # moves by centimetres; the line passes decimetres below the crest)
    cmd_head = transform_points(st.T_site_rover(), model.T_rover(model.mscam.frame, 0.0, 0.0)[:3, 3][None])[0]
    los = terrain.line_of_sight(cmd_head, np.asarray(pt.site_ned_m), pt.sigma_m)
    assert not los.clear and los.unseen_m > 0.1 and los.blocker.height_m > 0.2  # below the rock's crest


def test_every_command_lands_inside_its_block_on_the_truth(mini_runs):
    from pipeline.products.sheet import load_sheet

    # the end-to-end daily run: sheets on disk valid against the schema, then simulated on the truth
    a = load_sheet(mini_runs["root"] / "A" / "sheet.json")
    b = load_sheet(mini_runs["root"] / "B" / "sheet.json")
    flows = {c["target_id"]: c["flow"] for c in a["commands"] + b["commands"]}
    assert flows.get("soil_far") == "cross_station" and sum(f == "same_station" for f in flows.values()) >= 4
    out_a = simulate_sheet(a, mini_runs["build"] / "A", None, render=False)
    out_b = simulate_sheet(b, mini_runs["build"] / "B", None, render=False)
    for r in out_a + out_b:
        assert r.inside_block and r.visible, r
        assert 0 < r.miss_px < 150, r  # the 2x3 block reaches 256 px above and below the aim point
    refused_a = {r["target_id"]: r for r in a["refused"]}
    assert refused_a["soil_far"]["check"] == "science_range" and "drive to" in refused_a["soil_far"]["advice"]
    assert "soil_hidden" in refused_a


def test_catalogue_keeps_the_target_history(mini_runs):
    from pipeline.inputs.catalogue import Catalogue

    cat = Catalogue.of_workspace(mini_runs["root"] / "B")
    rec = cat.target("soil_far")
    assert rec["first_station"] == "A" and [h["station"] for h in rec["history"]][-1] == "B"
    assert rec["history"][-1]["picked_by"] == "handoff"


def test_run_report_has_its_pictures(mini_runs):
    from pipeline.products.artifacts import report_path

    md = report_path(mini_runs["root"] / "B")
    text = md.read_text()
    for c in mini_runs["B"].sheet["commands"]:
        assert f"mscam_{c['target_id']}.png" in text and (md.parent / f"mscam_{c['target_id']}.png").exists()
    assert (md.parent / "dom_targets.png").exists() and (md.parent / "hillshade.png").exists()
    assert "cross_station" in text and "Cross-station displacement" in text and "gate inliers" in text


def test_run_cli_reuses_fresh_stages_and_writes_sheet_and_report(mini_runs, tmp_path):
    import json
    import shutil

    from typer.testing import CliRunner

    from pipeline.app.cli import app

    ws = tmp_path / "A"
    from tests.conftest import MINI_SETTINGS

    shutil.copytree(mini_runs["root"] / "A", ws)
    r = CliRunner().invoke(app, ["run", str(mini_runs["build"] / "A"), "--out", str(ws), "--settings", str(MINI_SETTINGS)])
    assert r.exit_code == 3, r.output  # soil_far is refused (out of range), with its advice
    log = json.loads((ws / "run_log.json").read_text())
    assert [s["status"] for s in log["stages"]] == ["fresh"] * 8
    sheet = json.loads((ws / "sheet.json").read_text())
    assert [c["target_id"] for c in sheet["commands"]] == [c["target_id"] for c in mini_runs["A"].sheet["commands"]]
    assert {c["target_id"] for c in sheet["commands"]} >= {"rock_near", "soil_mid", "rock_nav"}
    assert (ws / "stages" / "report" / "report.md").exists() and "advice for soil_far" in r.stderr


def test_every_coordinate_of_a_sheet_is_in_its_one_stated_frame(mini_runs):
    from pipeline.geometry.frames import T_site_rover_from_pose, invert_T, transform_points

    for sid in ("A", "B"):
        sheet = mini_runs[sid].sheet
        p = sheet["rover_pose"]
        T = T_site_rover_from_pose(p["position_ned_m"], p["heading_deg"], p["pitch_deg"], p["roll_deg"])
        for c in sheet["commands"]:
            back = transform_points(invert_T(T), np.array(c["target"]["site_ned_m"]))
            assert np.abs(back - np.array(c["target"]["rover_m"])).max() < 1e-6, (sid, c["target_id"])
    assert mini_runs["B"].sheet["rover_pose"]["source"] == "displacement from station A"
    assert mini_runs["A"].sheet["rover_pose"]["source"] == "telemetry"
