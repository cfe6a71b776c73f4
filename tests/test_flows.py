"""Flows on the sample stations: displacement accuracy and gates, visibility, hand-off, closed loop."""

import dataclasses

import numpy as np
import pytest

from pipeline.errors import TargetRefused
from pipeline.frames import hpr_deg_from_T_site_rover
from pipeline.rover_model import RoverModel
from pipeline.station import Station
from pipeline.workspace import Workspace
from stages.displacement.estimate import estimate
from stages.displacement.features3d import StationFeatures
from stages.simulator.closed_loop import simulate_sheet
from stages.simulator.truth import StationTruth

pytestmark = pytest.mark.slow


@pytest.fixture(scope="module")
def feats(sample_runs):
    model = RoverModel.load("zhurong-nominal")
    A = StationFeatures(Station.open(sample_runs["build"] / "A"), Workspace(sample_runs["root"] / "A"), model)
    B = StationFeatures(Station.open(sample_runs["build"] / "B"), Workspace(sample_runs["root"] / "B"), model)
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


def test_displacement_beats_telemetry_and_meets_targets(sample_runs, feats):
    A, B = feats
    d = estimate(A, B)
    tb, ta = StationTruth.of(sample_runs["build"] / "B"), StationTruth.of(sample_runs["build"] / "A")
    pt, ht = hpr_deg_from_T_site_rover(tb.T_site_rover)
    trav = np.linalg.norm(pt[:2] - ta.T_site_rover[:2, 3])
    err = np.linalg.norm(d.position_ned_m - pt)
    prior_err = np.linalg.norm(np.array(B.station.info.rover_pose.position_ned_m) - pt)
    assert 0 < err / trav <= 0.002 and 0 < abs(d.hpr_deg[0] - ht[0]) <= 0.05
    assert err < prior_err / 10
    assert d.passed and d.inliers >= 100 and all(g.passed for g in d.gates)
    # the error is within 3 sigma of the predicted covariance, which is not wildly pessimistic either
    sp = np.linalg.norm(d.sigma_position_m)
    assert 0.1 * sp < err < 3 * sp


def test_attempt_is_written_when_refused(feats, tmp_path):
    import json

    from pipeline.products import DISPLACEMENT, load_displacement, save_displacement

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


def test_hidden_target_refused_by_visibility(sample_runs):
    from pipeline.settings import Settings
    from pipeline.targets import Target
    from stages.aim.plan import plan_command
    from stages.aim.visibility import dem_visibility
    from stages.pick.picking import pick

    st = Station.open(sample_runs["build"] / "A")
    ws = Workspace(sample_runs["root"] / "A")
    model = RoverModel.load("zhurong-nominal")
    from pipeline.terrain_products import TerrainProducts

    terrain = TerrainProducts.load(ws.root)
    hidden = next(t for t in st.targets.targets if t.id == "soil_hidden")
    t = Target(id="soil_hidden", site_ned_m=hidden.site_ned_m, range_m=hidden.range_m)
    # forced past the pick, the line of sight over the DEM refuses it
    pt = pick(t, st, ws, model, terrain, force=True)
    with pytest.raises(TargetRefused) as e:
        plan_command(model, pt.as_target(), st.T_site_rover(), Settings(), (0.0, 0.0),
                     visibility=dem_visibility(model, terrain, st.T_site_rover(), pt.sigma_m))
    assert e.value.check == "visibility" and "hits the terrain" in e.value.reason
    # the refusal names the blocker by its real height and place: the rock put in front of the target
    import re

    reason = e.value.reason
    m = re.search(r"a (\d+\.\d+) m high feature \(top (-?\d+\.\d+) m up\) at site N (-?\d+\.\d+) E (-?\d+\.\d+)", reason)
    assert m, reason
    h, top, bn, be = map(float, m.groups())
    truth = StationTruth.of(sample_runs["build"] / "A")
    rock = min(truth.terrain.rocks, key=lambda r: np.hypot(*(r.top_ned[:2] - [bn, be])))
    ground = float(truth.terrain.height_at(rock.top_ned[:1], rock.top_ned[1:2])[0])
    assert np.hypot(*(rock.top_ned[:2] - [bn, be])) < 0.15 and abs(top - (-rock.top_ned[2])) < 0.05
    assert 0.2 < h and abs(h - (-rock.top_ned[2] - ground)) < 0.08
    # without force the pick itself refuses it: the navcams never saw that ground
    with pytest.raises(TargetRefused) as e:
        pick(t, st, ws, model, terrain)
    assert e.value.check == "pick"


def test_every_command_lands_inside_its_block_on_the_truth(sample_runs):
    from pipeline.command_sheet import load_sheet

    # the end-to-end daily run: sheets on disk valid against the schema, then simulated on the truth
    a = load_sheet(sample_runs["root"] / "A" / "sheet.json")
    b = load_sheet(sample_runs["root"] / "B" / "sheet.json")
    flows = {c["target_id"]: c["flow"] for c in a["commands"] + b["commands"]}
    assert flows.get("soil_altair") == "cross_station" and sum(f == "same_station" for f in flows.values()) >= 4
    out_a = simulate_sheet(a, sample_runs["build"] / "A", None, render=False)
    out_b = simulate_sheet(b, sample_runs["build"] / "B", None, render=False)
    for r in out_a + out_b:
        assert r.inside_block and r.visible, r
    refused_a = {r["target_id"]: r for r in a["refused"]}
    assert refused_a["soil_altair"]["check"] == "science_range" and "drive to" in refused_a["soil_altair"]["advice"]
    assert "soil_hidden" in refused_a


def test_catalogue_keeps_the_target_history(sample_runs):
    from pipeline.catalogue import Catalogue

    cat = Catalogue.of_workspace(sample_runs["root"] / "B")
    rec = cat.target("soil_altair")
    assert rec["first_station"] == "A" and [h["station"] for h in rec["history"]][-1] == "B"
    assert rec["history"][-1]["picked_by"] == "handoff"


def test_run_report_has_its_pictures(sample_runs):
    from pipeline.products import report_path

    md = report_path(sample_runs["root"] / "B")
    text = md.read_text()
    for c in sample_runs["B"].sheet["commands"]:
        assert f"mscam_{c['target_id']}.png" in text and (md.parent / f"mscam_{c['target_id']}.png").exists()
    assert (md.parent / "dom_targets.png").exists() and (md.parent / "hillshade.png").exists()
    assert "cross_station" in text and "Cross-station displacement" in text and "gate inliers" in text


def test_run_cli_reuses_fresh_stages_and_writes_sheet_and_report(sample_runs, tmp_path):
    import json
    import shutil

    from typer.testing import CliRunner

    from pipeline.app.cli import app

    ws = tmp_path / "A"
    shutil.copytree(sample_runs["root"] / "A", ws)
    r = CliRunner().invoke(app, ["run", str(sample_runs["build"] / "A"), "--out", str(ws)])
    assert r.exit_code == 3, r.output  # soil_hidden and soil_altair are refused, with reasons
    log = json.loads((ws / "run_log.json").read_text())
    assert [s["status"] for s in log["stages"]] == ["fresh"] * 7
    sheet = json.loads((ws / "sheet.json").read_text())
    assert [c["target_id"] for c in sheet["commands"]] == [c["target_id"] for c in sample_runs["A"].sheet["commands"]]
    assert {c["target_id"] for c in sheet["commands"]} >= {"rock_vega", "soil_lyra", "rock_rigel"}
    assert (ws / "stages" / "report" / "report.md").exists() and "advice for soil_altair" in r.stderr


def test_every_coordinate_of_a_sheet_is_in_its_one_stated_frame(sample_runs):
    from pipeline.frames import T_site_rover_from_pose, invert_T, transform_points

    for sid in ("A", "B"):
        sheet = sample_runs[sid].sheet
        p = sheet["rover_pose"]
        T = T_site_rover_from_pose(p["position_ned_m"], p["heading_deg"], p["pitch_deg"], p["roll_deg"])
        for c in sheet["commands"]:
            back = transform_points(invert_T(T), np.array(c["target"]["site_ned_m"]))
            assert np.abs(back - np.array(c["target"]["rover_m"])).max() < 1e-6, (sid, c["target_id"])
    assert sample_runs["B"].sheet["rover_pose"]["source"] == "displacement from station A"
    assert sample_runs["A"].sheet["rover_pose"]["source"] == "telemetry"
