"""CLI conventions (SPEC §10): --version, one meaning per option name, --json with a schema id on every verb
that reports, shell completion, plain progress lines in a log."""

import json
import shutil

from typer.testing import CliRunner

from pipeline import __version__
from pipeline.app.cli import app

runner = CliRunner()


def _run(*args):
    return runner.invoke(app, [str(a) for a in args], catch_exceptions=False)


def test_version_and_completion():
    r = _run("--version")
    assert r.exit_code == 0 and r.stdout.strip() == f"mastaim {__version__}"
    r = _run("--help")
    assert "--install-completion" in r.stdout and "--show-completion" in r.stdout


def test_every_json_output_carries_its_schema_id(mini_runs, tmp_path):
    ws = tmp_path / "A"
    shutil.copytree(mini_runs["root"] / "A", ws, ignore=shutil.ignore_patterns(".lock"))
    r = _run("status", ws, "--json")
    doc = json.loads(r.stdout)
    assert r.exit_code == 0 and doc["schema"] == "mastaim.status/1"
    assert [s["stage"] for s in doc["stages"]] == ["stereo", "cloud", "dem", "pick", "displacement", "aim", "sheet",
                                                    "report"]
    r = _run("rover", "--rover", mini_runs["build"] / "A" / "rover.yaml", "--json")
    doc = json.loads(r.stdout)
    assert doc["schema"] == "mastaim.rover/1" and doc["name"] == "zhurong-mini-navcam" and len(doc["frames"]) >= 8
    r = _run("error-map", "--samples", 32, "--step-m", 1.5, "--out", tmp_path / "em", "--json")
    doc = json.loads(r.stdout)
    assert doc["schema"] == "mastaim.error_map/1" and 0.5 < doc["three_sigma_deg"]["joint"]["max"] < 1.2


def test_pick_takes_the_target_options_of_aim(mini_runs, tmp_path):
    """--target-site / --target-dom-px / --target-navcam, as aim's --target-rover / --target-site."""
    ws = tmp_path / "A"
    shutil.copytree(mini_runs["root"] / "A", ws, ignore=shutil.ignore_patterns(".lock"))
    soil = next(p for p in mini_runs["A"].sheet["commands"] if p["target_id"] == "soil_mid")
    n, e, _ = soil["target"]["site_ned_m"]
    r = _run("pick", ws, "--target-site", n, e, "--id", "again", "--json")
    doc = json.loads(r.stdout)
    assert r.exit_code == 0 and doc["schema"] == "mastaim.picks/1"
    (p,) = doc["picked"]
    assert p["id"] == "again" and abs(p["site_ned_m"][2] - soil["target"]["site_ned_m"][2]) < 0.05
    r = _run("pick", ws, "--site", n, e, "--id", "again2")  # the short name is the same option
    assert r.exit_code == 0


def test_rover_subject_positional_or_option_not_both():
    r = _run("rover", "zhurong-nominal", "--rover", "msl-curiosity")
    assert r.exit_code == 2 and "--rover" in r.stderr
