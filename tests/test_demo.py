"""The demo's orchestration on the mini stations: A then B (hand-off from A), each station's closed loop
rendered in a second process while the next day runs; the results are those of the sequential run."""

from __future__ import annotations

import json
from pathlib import Path

import cv2

from pipeline.app.demo import PREVIEW_SCALE, demo
from pipeline.app.replay import copy_archive
from pipeline.rover.model import RoverModel
from pipeline.tools.simulator.closed_loop import simulate_sheet
from tests.conftest import MINI_SETTINGS


def test_the_demo_runs_both_days_and_every_commands_closed_loop(mini_build, mini_runs, tmp_path):
    # A as its reference run left it (a hard-linked copy: every stage fresh, as on a second demo); B from scratch
    copy_archive(mini_runs["root"] / "A", tmp_path / "demo" / "ws_A")
    res = demo(tmp_path / "demo", build=mini_build, settings_file=MINI_SETTINGS)
    assert [s["status"] for s in res["stations"]["A"][0].run_log["stages"]] == ["fresh"] * 8
    # B's terrain was built in the background while A ran; B's day found it fresh and went on from the pick
    status_b = {s["stage"]: s["status"] for s in res["stations"]["B"][0].run_log["stages"]}
    assert [status_b[s] for s in ("stereo", "cloud", "dem")] == ["fresh"] * 3
    assert all(status_b[s] == "ran" for s in ("pick", "displacement", "aim", "sheet", "report")), status_b
    ref = {c["target_id"]: c["mast"] for c in mini_runs["B"].sheet["commands"]}
    assert {c["target_id"]: c["mast"] for c in res["stations"]["B"][0].sheet["commands"]} == ref
    b = res["stations"]["B"]
    assert b[0].sheet["commands"] and any(c["flow"] == "cross_station" for c in b[0].sheet["commands"])
    cam = RoverModel.load(mini_build / "A" / "rover.yaml").mscam
    for sid, (day, loop) in res["stations"].items():
        ids = [c["target_id"] for c in day.sheet["commands"]]
        assert sorted(loop) == sorted(ids), sid
        for tid in ids:
            r = loop[tid]
            img = cv2.imread(r.png, cv2.IMREAD_UNCHANGED)
            assert img is not None and img.shape[1] * PREVIEW_SCALE == cam.width_px, (sid, tid)
        # the background process gives what the same closed loop gives in this process
        here = {r.target_id: r for r in simulate_sheet(day.sheet, mini_build / sid, tmp_path / f"here_{sid}",
                                                       render=False)}
        for tid in ids:
            assert loop[tid].miss_px == here[tid].miss_px and loop[tid].inside_block == here[tid].inside_block
        cache = json.loads((Path(day.workspace) / "mscam" / "closed_loop.json").read_text())
        assert sorted(r["target_id"] for r in cache["results"]) == sorted(ids)
