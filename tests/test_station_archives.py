"""Simulated station archives (the mini scenario, built by the same Builder as the sample): archive contract,
realistic truth-vs-knowledge, closed loop.  The full-size sample is exercised by `make demo`."""

import json

import numpy as np
import pytest
import yaml
from typer.testing import CliRunner

from pipeline.app.cli import app
from pipeline.inputs.station import Station
from pipeline.tools.simulator.truth import StationTruth

runner = CliRunner()


def test_archives_follow_the_contract(mini_build):
    sample_build = mini_build
    for sid, n_pairs in (("A", 3), ("B", 4)):
        st = Station.open(sample_build / sid)
        assert st.id == sid and len(st.navcam.pairs) == n_pairs
        img = st.read_image("000", "left", expect_shape=(512, 512))
        assert img.dtype == np.float32 and 0.05 < img.mean() < 0.8
        for f in ("pose.yaml", "rover_true.yaml", "scene.yaml", "targets.yaml", "dem.tif", "albedo.tif", "mast.yaml"):
            assert (sample_build / sid / "truth" / f).exists()
    a = Station.open(sample_build / "A")
    assert a.targets is not None and len(a.targets.targets) >= 4
    assert any(t.navcam is not None for t in a.targets.targets)


def test_telemetry_differs_from_truth_like_odometry(mini_build):
    sample_build = mini_build
    ta, tb = StationTruth.of(sample_build / "A"), StationTruth.of(sample_build / "B")
    kb = Station.open(sample_build / "B").info.rover_pose
    pa, pb = ta.T_site_rover[:3, 3], tb.T_site_rover[:3, 3]
    traverse = np.linalg.norm((pb - pa)[:2])
    assert 3.0 <= traverse <= 6.0
    err = np.linalg.norm((np.array(kb.position_ned_m) - pb)[:2])
    assert 0.04 * traverse <= err <= 0.1 * traverse
    true_b = yaml.safe_load((sample_build / "B" / "truth" / "pose.yaml").read_text())
    assert 0.8 <= abs(kb.heading_deg - true_b["heading_deg"]) <= 3.0
    assert abs(kb.pitch_deg - true_b["pitch_deg"]) < 0.35 and abs(kb.roll_deg - true_b["roll_deg"]) < 0.35
    # the rendering rover is not the planning rover
    assert yaml.safe_load((sample_build / "A" / "truth" / "rover_true.yaml").read_text())["name"] != yaml.safe_load(
        (sample_build / "A" / "rover.yaml").read_text())["name"]


def test_aim_then_simulate_lands_inside_the_block(mini_build, tmp_path):
    sample_build = mini_build
    st = Station.open(sample_build / "A")
    vega = next(t for t in st.targets.targets if t.id == "rock_near")
    sheet = tmp_path / "sheet.json"
    r = runner.invoke(app, ["aim", "--station", str(sample_build / "A"), "--id", "rock_near", "--target-site",
                            *map(str, vega.site_ned_m), "--out", str(sheet)])
    assert r.exit_code == 0, r.output
    r = runner.invoke(app, ["simulate", str(sheet), "--station", str(sample_build / "A"), "--out", str(tmp_path), "--json"])
    assert r.exit_code == 0, r.output
    res = json.loads(r.stdout)["results"]
    assert res[0]["target_id"] == "rock_near" and res[0]["truth_source"] == "truth"
    assert res[0]["inside_block"] and res[0]["visible"] and res[0]["miss_px"] < 20
    assert (tmp_path / "rock_near_mscam.png").read_bytes()[:4] == b"\x89PNG"
