"""Hardening on the mini day: a report holds only its own run's files, a target inside the rover body is
refused on a full run, a station's rover_config is resolved against the station folder from any cwd."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import yaml

from tests.conftest import MINI_SETTINGS, REPO


def cli(*args, cwd=REPO, timeout=600):
    env = {**os.environ, "PYTHONPATH": str(REPO)}
    return subprocess.run([sys.executable, "-m", "pipeline.app.cli", *map(str, args)], cwd=cwd, env=env,
                          capture_output=True, text=True, timeout=timeout)


def copy_ws(src: Path, dst: Path) -> Path:
    shutil.copytree(src, dst, ignore=shutil.ignore_patterns(".lock"))
    return dst


def test_a_report_holds_only_its_own_runs_files_and_a_target_in_the_body_is_refused(mini_runs, tmp_path):
    """Run A again with other targets: the report has the previews of this run's commands only (the stage
    commits its folder atomically), and a target inside the rover body box gets no command (check rover_body)."""
    ws = copy_ws(mini_runs["root"] / "A", tmp_path / "A")
    old = sorted(p.name for p in (ws / "stages" / "report").glob("mscam_*.png"))
    assert old == [f"mscam_{t}{kind}.png" for t in ("rock_nav", "rock_near", "soil_mid") for kind in ("", "_figure")]
    targets = tmp_path / "t.yaml"
    targets.write_text(yaml.safe_dump({"targets": [
        {"id": "near_again", "rover_m": [-0.3, -0.9, 3.2], "range_m": [1.5, 6.0]},
        {"id": "in_the_deck", "rover_m": [0.2, 0.4, 0.3], "range_m": [0.0, 6.0]}]}))
    r = cli("run", mini_runs["build"] / "A", "--out", ws, "--settings", MINI_SETTINGS, "--targets", targets)
    assert r.returncode == 3, r.stderr
    sheet = json.loads((ws / "sheet.json").read_text())
    assert [c["target_id"] for c in sheet["commands"]] == ["near_again"]
    assert [(x["target_id"], x["check"]) for x in sheet["refused"]] == [("in_the_deck", "rover_body")]
    assert "[rover_body]" in r.stderr and "Traceback" not in r.stderr
    new = sorted(p.name for p in (ws / "stages" / "report").iterdir())
    assert new == ["dom_targets.png", "hillshade.png", "manifest.json", "mscam_near_again.png",
                   "mscam_near_again_figure.png", "report.md"]
    manifest = json.loads((ws / "stages" / "report" / "manifest.json").read_text())
    assert sorted(manifest["outputs"]) == [n for n in new if n != "manifest.json"]


def test_rover_config_of_a_station_resolves_against_the_station_folder_from_any_cwd(mini_runs, mini_build, tmp_path):
    """The mini stations carry rover.yaml and name it relatively: status and aim --station work from /."""
    ws = copy_ws(mini_runs["root"] / "A", tmp_path / "A")
    r = cli("status", ws, cwd="/")
    assert r.returncode == 0, r.stderr
    r = cli("aim", "--station", mini_build / "A", "--target-rover", -0.3, 0.8, 4.0, "--json", cwd="/")
    assert r.returncode == 0, r.stderr
    sheet = json.loads(r.stdout)
    assert sheet["rover"]["name"] == "zhurong-mini-navcam"
    assert sheet["rover"]["file"] == str((mini_build / "A" / "rover.yaml").resolve())
