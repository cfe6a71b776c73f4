"""The embedded sample stations: archive contract, realistic truth-vs-knowledge, closed loop."""

import json

import numpy as np
import pytest
import yaml
from typer.testing import CliRunner

from pipeline.app.cli import app
from pipeline.station import Station
from stages.simulator.truth import StationTruth

pytestmark = pytest.mark.slow
runner = CliRunner()


def test_archives_follow_the_contract(sample_build):
    for sid, n_pairs in (("A", 5), ("B", 6)):
        st = Station.open(sample_build / sid)
        assert st.id == sid and len(st.navcam.pairs) == n_pairs
        img = st.read_image("000", "left", expect_shape=(2048, 2048))
        assert img.dtype == np.float32 and 0.05 < img.mean() < 0.8
        for f in ("pose.yaml", "rover_true.yaml", "scene.yaml", "targets.yaml", "dem.tif", "albedo.tif", "mast.yaml"):
            assert (sample_build / sid / "truth" / f).exists()
    a = Station.open(sample_build / "A")
    assert a.targets is not None and len(a.targets.targets) >= 5
    assert any(t.navcam is not None for t in a.targets.targets)


def test_telemetry_differs_from_truth_like_odometry(sample_build):
    ta, tb = StationTruth.of(sample_build / "A"), StationTruth.of(sample_build / "B")
    kb = Station.open(sample_build / "B").info.rover_pose
    pa, pb = ta.T_site_rover[:3, 3], tb.T_site_rover[:3, 3]
    traverse = np.linalg.norm((pb - pa)[:2])
    assert 5.0 <= traverse <= 10.0
    err = np.linalg.norm((np.array(kb.position_ned_m) - pb)[:2])
    assert 0.04 * traverse <= err <= 0.1 * traverse
    true_b = yaml.safe_load((sample_build / "B" / "truth" / "pose.yaml").read_text())
    assert 1.0 <= abs(kb.heading_deg - true_b["heading_deg"]) <= 3.0
    assert abs(kb.pitch_deg - true_b["pitch_deg"]) < 0.35 and abs(kb.roll_deg - true_b["roll_deg"]) < 0.35
    # the rendering rover is not the planning rover
    assert yaml.safe_load((sample_build / "A" / "truth" / "rover_true.yaml").read_text())["name"] != "zhurong-nominal"


def test_aim_then_simulate_lands_inside_the_block(sample_build, tmp_path):
    st = Station.open(sample_build / "A")
    vega = next(t for t in st.targets.targets if t.id == "rock_vega")
    sheet = tmp_path / "sheet.json"
    r = runner.invoke(app, ["aim", "--station", str(sample_build / "A"), "--id", "rock_vega", "--target-site",
                            *map(str, vega.site_ned_m), "--out", str(sheet)])
    assert r.exit_code == 0, r.output
    r = runner.invoke(app, ["simulate", str(sheet), "--station", str(sample_build / "A"), "--out", str(tmp_path), "--json"])
    assert r.exit_code == 0, r.output
    res = json.loads(r.stdout)["results"]
    assert res[0]["target_id"] == "rock_vega" and res[0]["truth_source"] == "truth"
    assert res[0]["inside_block"] and res[0]["visible"] and res[0]["miss_px"] < 20
    assert (tmp_path / "rock_vega_mscam.png").read_bytes()[:4] == b"\x89PNG"


def test_occluded_target_is_reported_hidden(sample_build, tmp_path):
    sheet = tmp_path / "sheet.json"
    r = runner.invoke(app, ["aim", "--station", str(sample_build / "A"), "--out", str(sheet)])
    assert r.exit_code == 3  # the navcam-picked and the out-of-range targets are refused
    r = runner.invoke(app, ["simulate", str(sheet), "--station", str(sample_build / "A"), "--no-render", "--json"])
    res = {x["target_id"]: x for x in json.loads(r.stdout)["results"]}
    assert r.exit_code == 3 and not res["soil_hidden"]["visible"]
    assert all(x["inside_block"] for x in res.values())
    assert all(x["visible"] for k, x in res.items() if k != "soil_hidden")
