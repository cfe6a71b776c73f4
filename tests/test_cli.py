"""The CLI: exit codes 0/2/3, one-line reasons, no sheet on failure."""

import json

import pytest
from typer.testing import CliRunner

from pipeline.app.cli import app

runner = CliRunner()


def _run(*args):
    return runner.invoke(app, [str(a) for a in args], catch_exceptions=False)


def test_aim_json_is_a_valid_sheet(tmp_path):
    out = tmp_path / "s.json"
    r = _run("aim", "--target-rover", -0.3, 0.8, 4.0, "--json", "--out", out)
    assert r.exit_code == 0, r.output
    sheet = json.loads(r.stdout)
    from pipeline.products.sheet import validate_sheet

    validate_sheet(sheet)
    assert json.loads(out.read_text())["commands"][0]["mast"] == sheet["commands"][0]["mast"]
    assert out.with_suffix(".txt").exists()


def test_aim_site_target_with_pose():
    r = _run("aim", "--target-site", 14.0, 1.0, 0.3, "--pose-ned", 10, 0, 0, "--hpr", 20, 1, -1, "--json")
    assert r.exit_code == 0, r.output
    c = json.loads(r.stdout)["commands"][0]
    assert c["target"]["site_ned_m"] == [14.0, 1.0, 0.3]


def test_aim_block_and_window():
    r = _run("aim", "--target-rover", -0.3, 0.8, 4.0, "--block", "1x1", "--window", 1, "--json")
    assert r.exit_code == 0, r.output
    c = json.loads(r.stdout)["commands"][0]
    assert c["mscam"]["roi_windows"] == [1] and c["mscam"]["aim_px"] == [127.5, 127.5]


@pytest.mark.parametrize("args,needle", [
    (["--target-rover", -0.3, 0.0, -5.0], "joint_limits"),
    (["--target-rover", 1.52, -0.28, 1.07], "behind_camera"),
    (["--target-rover", 0.8, -0.28, 1.9], "min_range"),
    (["--target-rover", 1.4, -0.3, 1.8], "min_range"),
])
def test_refusal_only_day_writes_a_valid_sheet_and_exits_3(tmp_path, args, needle):
    from pipeline.products.sheet import load_sheet

    out = tmp_path / "s.json"
    r = _run("aim", *args, "--out", out)
    assert r.exit_code == 3, r.output
    lines = [ln for ln in r.stderr.strip().splitlines() if ln.strip()]
    assert len(lines) == 1 and needle in lines[0]
    sheet = load_sheet(out)  # schema-valid
    assert sheet["commands"] == [] and [x["check"] for x in sheet["refused"]] == [needle]
    assert "REFUSED" in out.with_suffix(".txt").read_text()


@pytest.mark.parametrize("args,needle", [
    (["--target-site", 1, 2, 3], "rover pose"),
    (["--target-rover", -0.3, 0.8, 4.0, "--window", 99], "window"),
    (["--target-rover", -0.3, 0.8, 4.0, "--rover", "no-such-rover"], "no-such-rover.yaml"),
    (["--target-rover", -0.3, 0.8, 4.0, "--pose-ned", "nan", 0, 0, "--hpr", 0, 0, 0], "not finite"),
])
def test_bad_input_writes_no_sheet(tmp_path, args, needle):
    out = tmp_path / "s.json"
    r = _run("aim", *args, "--out", out)
    assert r.exit_code == 2, r.output
    lines = [ln for ln in r.stderr.strip().splitlines() if ln.strip()]
    assert len(lines) == 1 and needle in lines[0]
    assert not out.exists()


def test_bad_rover_file_exit_2_names_file_and_key(tmp_path, write_rover):
    p = write_rover(edit=lambda c: c["frames"]["mast_yaw"]["joint"].update(axis=[0, 2, 0]))
    r = _run("aim", "--rover", p, "--target-rover", -0.3, 0.8, 4.0)
    assert r.exit_code == 2 and str(p) in r.stderr and "frames.mast_yaw.joint.axis" in r.stderr


def test_targets_file_partial_refusal_exit_3_with_sheet(tmp_path):
    from tests.conftest import REPO

    out = tmp_path / "s.json"
    r = _run("aim", "--targets", REPO / "configs" / "examples" / "targets.yaml", "--out", out)
    assert r.exit_code == 3
    sheet = json.loads(out.read_text())
    assert len(sheet["commands"]) == 3 and sheet["refused"][0]["target_id"] == "far_outcrop"


def test_bad_targets_file_names_field(tmp_path):
    p = tmp_path / "t.yaml"
    p.write_text("targets:\n  - id: x\n    rover_m: [0, 1]\n")
    r = _run("aim", "--targets", p)
    assert r.exit_code == 2 and str(p) in r.stderr and "targets[0] (id 'x').rover_m:" in r.stderr


def test_error_map_writes_pngs_and_json(tmp_path):
    r = _run("error-map", "--samples", 64, "--step-m", 1.0, "--out", tmp_path)
    assert r.exit_code == 0, r.output
    summary = json.loads((tmp_path / "error_map.json").read_text())
    assert 0.7 < summary["three_sigma_deg"]["joint"]["max"] < 1.0
    for name in ("joint", "target", "combined"):
        assert (tmp_path / f"{name}_error.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_rover_export(tmp_path):
    r = _run("rover", "zhurong-nominal", "--urdf", tmp_path / "r.urdf", "--spice", tmp_path / "r.tf")
    assert r.exit_code == 0, r.output
    assert "<robot" in (tmp_path / "r.urdf").read_text() and "KPL/FK" in (tmp_path / "r.tf").read_text()


def test_rover_without_an_aim_camera_names_the_file_and_field(tmp_path, write_rover):
    """A config whose cameras hold no mscam and no mast.aim_camera: exit 2 naming the config and mast.aim_camera."""
    p = write_rover(edit=lambda c: c["cameras"].update(navcam_x=c["cameras"].pop("mscam")))
    r = _run("aim", "--rover", p, "--target-rover", -0.3, 0.8, 4.0)
    lines = [ln for ln in r.stderr.strip().splitlines() if ln.strip()]
    assert r.exit_code == 2 and len(lines) == 1, r.output
    assert lines[0].startswith(f"error: {p}: mast.aim_camera: ") and "navcam_x" in lines[0]


def test_aim_defaults_to_the_science_range_of_every_verb(tmp_path):
    """No --range-m: a 40 m target is refused by science_range (not commanded against [1.5, 1e6]); a near one
    is commanded with the same default range a targets file, pick and the picking page give."""
    import inspect

    from pipeline.app.cli.pick import pick
    from pipeline.inputs.catalogue import Catalogue
    from pipeline.inputs.targets import SCIENCE_RANGE_M, Target

    out = tmp_path / "s.json"
    r = _run("aim", "--target-rover", -0.3, 0.8, 40.0, "--out", out)
    assert r.exit_code == 3, r.output
    sheet = json.loads(out.read_text())
    assert sheet["commands"] == [] and sheet["refused"][0]["check"] == "science_range"
    r = _run("aim", "--target-rover", -0.3, 0.8, 4.0, "--json")
    assert r.exit_code == 0, r.output
    assert tuple(json.loads(r.stdout)["commands"][0]["allowed_range_m"]) == SCIENCE_RANGE_M == (1.5, 15.0)
    assert Target(id="t", rover_m=(0, 0, 4)).range_m == SCIENCE_RANGE_M
    pick_default = inspect.signature(pick).parameters["range_m"].default
    assert pick_default is None or tuple(pick_default) == SCIENCE_RANGE_M
    assert tuple(inspect.signature(Catalogue.add).parameters["range_m"].default) == SCIENCE_RANGE_M


def test_valid_input_never_fails_the_sheet_schema(tmp_path, write_rover):
    """Input that passes validation makes a sheet (exit 0) or a refusal (exit 3), never exit 1: each of these
    failed the sheet's own schema before (a mast tilt over 90 deg, a 3000-character note, a pose source of a long
    path, a 3-sigma beyond any block, an aim camera not called mscam)."""
    out = tmp_path / "s.json"
    r = _run("aim", "--target-rover", -0.3, 0.8, 4.0, "--current", 0, 120, "--out", out)
    assert r.exit_code == 0, r.output
    assert json.loads(out.read_text())["current_mast_deg"]["pitch_deg"] == 120.0
    deep = tmp_path / ("d" * 200) / ("e" * 200)
    deep.mkdir(parents=True)
    tf = deep / "targets.yaml"
    tf.write_text(json.dumps({"rover_pose": {"position_ned_m": [0, 0, 0], "heading_deg": 0},
                              "targets": [{"id": "a", "site_ned_m": [4.0, 0.8, -0.3], "note": "n" * 3000}]}))
    r = _run("aim", "--targets", tf, "--out", out, "--overwrite")
    assert r.exit_code == 0, r.output
    sheet = json.loads(out.read_text())
    assert sheet["rover_pose"]["source"] == f"rover_pose of {tf}" and len(sheet["commands"][0]["target"]["note"]) == 3000
    r = _run("aim", "--target-rover", -0.3, 0.8, 4.0, "--target-sigma-m", 100, "--out", out, "--overwrite")
    assert r.exit_code == 3, r.output
    refusal = json.loads(out.read_text())["refused"][0]
    assert refusal["check"] == "block_3sigma" and "beyond any block" in refusal["reason"]

    def rename(c):
        c["cameras"]["pancam"] = c["cameras"].pop("mscam")
        c["cameras"]["pancam"]["bands_nm"] = [450.0, 650.0]
        c["mast"] = {"aim_camera": "pancam"}

    r = _run("aim", "--rover", write_rover(edit=rename), "--target-rover", -0.3, 0.8, 4.0, "--json")
    assert r.exit_code == 0, r.output
    assert json.loads(r.stdout)["commands"][0]["mscam"]["bands_nm"] == [450.0, 650.0]


def test_pick_refuses_a_reused_id_unless_replace(mini_runs, tmp_path):
    """pick WS --site N E --id mine1 twice at different spots: the second is exit 2 naming the id (nothing added);
    with replace the station's earlier observation is replaced; the same pick again is recorded once."""
    import shutil

    from pipeline.app.adhoc import cli_target, pick_into_catalogue
    from pipeline.inputs.catalogue import Catalogue

    ws = tmp_path / "ws"
    shutil.copytree(mini_runs["root"] / "A", ws)
    n, e = mini_runs["A"].sheet["commands"][0]["target"]["site_ned_m"][:2]
    r = _run("pick", ws, "--site", n, e, "--id", "mine1")
    assert r.exit_code == 0, r.output
    r = _run("pick", ws, "--site", n + 0.3, e, "--id", "mine1")
    lines = [ln for ln in r.stderr.strip().splitlines() if ln.strip()]
    assert r.exit_code == 2 and len(lines) == 1, r.output
    assert "--id" in lines[0] and "'mine1' was already picked at station A" in lines[0] and "--replace" in lines[0]
    cat = Catalogue.of_workspace(ws)
    assert len(cat.history("mine1")) == 1
    cat.close()
    assert _run("pick", ws, "--site", n, e, "--id", "mine1").exit_code == 0  # the same pick again: recorded once
    picked, refused, _ = pick_into_catalogue(ws, [cli_target(id="mine1", site_ned_m=(n + 0.3, e, 0.0))], replace=True)
    assert [p.id for p in picked] == ["mine1"] and not refused
    cat = Catalogue.of_workspace(ws)
    (h,) = cat.history("mine1")
    cat.close()
    assert abs(h["site_ned_m"][0] - (n + 0.3)) < 1e-9
