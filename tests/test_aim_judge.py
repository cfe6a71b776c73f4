"""One aim decision (``stages.aim.judge``) at one built station (``BuiltStation``): the aim stage and the picking
page give the same command (field by field) or the same refusal (check, reason, advice, suggested pose) for
the same pick, with and without a run ROI block; the aim pixel of a block is hand-computed."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from pipeline.app.day import open_day, recorded_request
from pipeline.app.server.session import Session
from pipeline.products.artifacts import load_picks
from pipeline.products.results import AimResult, Command, Refusal
from stages.aim.judge import judge
from stages.aim.stage import AimStage
from tests.test_day_pipeline import copy_ws


def _stage_decisions(ws: Path, out: Path) -> dict[str, Command | Refusal]:
    """The aim stage run on the workspace's context into ``out``: its decision per target id."""
    ctx = open_day(recorded_request(ws), ws)
    out.mkdir()
    AimStage().run(ctx, out, lambda *a: None)
    res = AimResult.model_validate_json((out / "aim.json").read_text())
    return {d.target_id: d for d in [*res.commands, *res.refused]}


@pytest.mark.parametrize("block", [None, (1, 1)], ids=["rover_block", "run_block_1x1"])
def test_the_stage_and_the_page_decide_a_pick_alike(mini_runs, tmp_path, block):
    ws = copy_ws(mini_runs["root"] / "A", tmp_path / "A")
    if block is not None:  # the day asked for a 1x1 ROI block for targets without their own
        req = json.loads((ws / "request.json").read_text())
        (ws / "request.json").write_text(json.dumps({**req, "block": list(block)}))
    stage = _stage_decisions(ws, tmp_path / "aim")
    page = Session(ws)
    picks = load_picks(page.view().ctx.ws)
    kinds = set()
    for pt in picks.picked:
        outcome, cmd = page._judge(page.view(), pt)
        want = stage[pt.id]
        if isinstance(want, Command):
            assert cmd == want and outcome.refusal is None  # every field: angles, windows, errors, checks
            assert outcome.range_m == want.range_m and outcome.flow == want.flow and outcome.visibility.clear
            kinds.add("command")
        else:
            assert cmd is None and outcome.refusal == want  # check, reason, advice text and suggested pose
            kinds.add(want.check)
            if want.check == "science_range":
                assert outcome.flow == "cross_station" and outcome.advice.text == want.advice
                assert outcome.advice.position_ned_m == want.suggested_pose.position_ned_m
            if want.check == "visibility":
                assert outcome.flow == "same_station" and outcome.visibility is not None
                assert not outcome.visibility.clear
    # the mini station A has commands, an occluded and an out-of-range target
    assert {"command", "visibility", "science_range"} <= kinds
    blocks = {(c.mscam.block.rows, c.mscam.block.cols) for c in stage.values() if isinstance(c, Command)}
    assert blocks == {block or (2, 3)}  # the run's block where the day asked for one, else the rover's 2 x 3


def test_the_judge_is_the_stages_decision_at_the_context_built_station(mini_runs):
    ws = mini_runs["root"] / "A"
    ctx = open_day(recorded_request(ws), ws)
    aim = AimResult.model_validate_json((ws / "stages" / "aim" / "aim.json").read_text())
    done = {d.target_id: d for d in [*aim.commands, *aim.refused]}
    for pt in load_picks(ctx.ws).picked:
        assert judge(ctx.built, pt) == done[pt.id]


def test_aim_pixel_of_a_block_and_terrain_taken_once(mini_runs):
    ws = mini_runs["root"] / "A"
    built = open_day(recorded_request(ws), ws).built
    # 2048 px MSCam, 8 x 8 windows of 256 px; default block 2 x 3 centred: columns 512..1279, rows 768..1279 (px)
    assert built.aim_px() == (895.5, 1023.5)
    assert built.aim_px({"rows": 1, "cols": 1, "top_left_window": 1}) == (127.5, 127.5)
    assert built.aim_px({"rows": 2, "cols": 3, "top_left_window": None}) == built.aim_px()
    t = built.terrain()
    assert built.terrain() is t  # loaded once per version of the dem stage
    again = open_day(recorded_request(ws), ws).built
    assert again.with_terrain_of(built).terrain() is t  # the same DEM: its loaded terrain taken over
    assert again.terrain() is not t  # the context's own is untouched
