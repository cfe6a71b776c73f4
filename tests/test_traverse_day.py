"""A station's day in a traverse hands over every earlier station's target in reach (issue 30: "the first
station's far target, in range at the third station, is absent from the third station's sheet, neither
commanded nor refused").

The mini chain A -> B -> C (tests/test_traverse_chain.py): A's soil_far (6.8 m from A, allowed 1.5-4.5 m) is left
out of B's day here (B hands nothing over), so at C it is a target of the first station, not commanded since, in
reach.  C's day with ``--traverse`` (the traverse of A and B) puts it on C's sheet, through the traverse's code
(pipeline.app.traverse_handoff.handoff_target, the verb's), naming how it came.  The workspaces are copies of the
chain's (their terrain stages stay fresh: only the displacement, aim, sheet and report run).
"""

from __future__ import annotations

import shutil
from pathlib import Path

import numpy as np
import pytest

from tests.conftest import MINI_SETTINGS
from tests.test_traverse_chain import chain_build, chain_runs  # noqa: F401 (fixtures)


def _copy(src: Path, dst: Path) -> Path:
    shutil.copytree(src, dst, ignore=shutil.ignore_patterns(".lock", ".session", ".results.pkl"))
    return dst


@pytest.fixture(scope="module")
def day_in_traverse(chain_build, chain_runs, tmp_path_factory):  # noqa: F811
    from pipeline.app.day import make_request, run_day
    from pipeline.app.traverse import build_traverse

    root = tmp_path_factory.mktemp("traverse_day")
    ws_a = Path(chain_runs["A"].workspace)
    ws_b = _copy(Path(chain_runs["B"].workspace), root / "B")
    run_day(make_request(chain_build / "B", settings_file=MINI_SETTINGS, previous=ws_a, handoff=[]), ws_b)
    build_traverse([ws_a, ws_b], root / "tr", loop_closures=False, products=False)
    ws_c = _copy(Path(chain_runs["C"].workspace), root / "C")
    res = run_day(make_request(chain_build / "C", settings_file=MINI_SETTINGS, previous=ws_b, traverse=root / "tr"),
                  ws_c)
    return res, root


@pytest.mark.slow
def test_the_first_stations_far_target_is_on_the_third_stations_sheet(day_in_traverse):
    from pipeline.app.day import day_status
    from pipeline.products.sheet import load_sheet

    res, root = day_in_traverse
    b = load_sheet(root / "B" / "sheet.json")
    assert b.command("soil_far") is None  # B left it (the premise): no station after A commanded it
    sheet = res.sheet
    cmd, ref = sheet.command("soil_far"), sheet.refusal("soil_far")
    assert cmd is not None or ref is not None, "A's soil_far is neither commanded nor refused at C"
    # 0.8 m from C's rover its predicted 3-sigma does not fit the block: refused, with the reason and the chain
    assert cmd is None and ref.check == "block_3sigma", (cmd, ref)
    assert "does not fit the requested 2x3 block" in ref.reason
    assert "handed over from station A through A -[registration]-> B -[registration]-> C (graph" in ref.reason
    assert "re-identification:" in ref.reason
    # the previous station's target in reach goes the same way (its chain: the day's displacement), and is
    # re-identified on C's DOM; every command names its frame
    bc = sheet.command("rock_bc")
    assert bc.handoff.via == "traverse" and bc.handoff.from_station == "B" and bc.frame == "site_mini"
    assert bc.handoff.chain.startswith("B -[registration]-> C"), bc.handoff.chain
    assert bc.handoff.reidentification.startswith("re-identified on this station's DOM"), bc.handoff.reidentification
    assert all(c.frame == "site_mini" for c in sheet.commands)
    # the day is keyed on what it read: nothing changed, the aim stage is fresh
    _, states = day_status(root / "C")
    assert {s.name: s.status for s in states}["aim"] == "fresh", [(s.name, s.status, s.reason) for s in states]


@pytest.mark.slow
def test_the_day_hands_over_as_the_verb_does(chain_runs, day_in_traverse, tmp_path):  # noqa: F811
    """The traverse of A, B, C (C's day now in it): ``mastaim traverse-handoff`` to C decides soil_far as C's day
    did (the same code): the same check, the same chain."""
    from pipeline.app.traverse import build_traverse
    from pipeline.app.traverse_handoff import handoffs_to

    res, root = day_in_traverse
    build_traverse([Path(chain_runs["A"].workspace), root / "B", root / "C"], tmp_path, loop_closures=False,
                   products=False)
    verb = handoffs_to(tmp_path, "C", save=False)
    assert [r.target_id for r in verb.refused] == ["soil_far"] and [c.target_id for c in verb.commands] == ["rock_bc"]
    day = res.sheet.refusal("soil_far")
    assert verb.refused[0].check == day.check
    chain = "handed over from station A through A -[registration]-> B -[registration]-> C"
    assert chain in verb.refused[0].reason and chain in day.reason
    v, d = verb.commands[0], res.sheet.command("rock_bc")
    assert v.handoff.chain.split(" (")[0] == d.handoff.chain.split(" (")[0] == "B -[registration]-> C"
    assert abs(v.mast.yaw_deg - d.mast.yaw_deg) < 0.05 and abs(v.mast.pitch_deg - d.mast.pitch_deg) < 0.05


@pytest.mark.slow
def test_a_rebuilt_traverse_keeps_each_days_registration_as_measured(chain_runs, day_in_traverse):  # noqa: F811
    """C's day was posed from the traverse of A, B; that folder is then rebuilt with C (the loop closure A -> C
    moves B) and rebuilt again: the same edges both times -- C's day's registration is relative to the pose of B
    it was measured against (its prior less the drive), not to B as the traverse being rebuilt now poses it; the
    second build reuses the first's loop-closure attempt instead of registering A and C again (run last: it
    rewrites the traverse C's day was posed from)."""
    from pipeline.app.traverse import build_traverse
    from pipeline.traverse.model import Traverse

    _, root = day_in_traverse
    before = Traverse.load(root / "tr").pose_in("B", "site_mini")[0]
    ws = [Path(chain_runs["A"].workspace), root / "B", root / "C"]
    one = build_traverse(ws, root / "tr", loop_closures=True, products=False)
    assert any(e.detail.get("loop_closure") for e in one.edges)
    assert np.linalg.norm(one.pose_in("B", "site_mini")[0][:3, 3] - before[:3, 3]) > 1e-5  # B moved
    msgs: list[str] = []
    two = build_traverse(ws, root / "tr", loop_closures=True, products=False, log=msgs.append)
    # the update reuses the loop-closure attempts the last build made (the products unchanged): none registered
    assert any(m.startswith("loop closure A -> C: passed (as the last build found it") for m in msgs), msgs
    assert not any("predicted shared ground" in m for m in msgs), msgs
    assert [(e.kind, e.from_station, e.to_station) for e in one.edges] == \
        [(e.kind, e.from_station, e.to_station) for e in two.edges]
    for a, b in zip(one.edges, two.edges):
        assert np.allclose(a.pose.matrix, b.pose.matrix, atol=1e-9), (a.kind, a.from_station, a.to_station)
    for s in "ABC":
        assert np.allclose(one.pose_in(s, "site_mini")[0], two.pose_in(s, "site_mini")[0], atol=1e-9)


@pytest.mark.slow
def test_a_hand_off_planned_in_a_new_site_frame_lands_in_the_stations_own_frame(chain_build, chain_runs,  # noqa: F811
                                                                                  tmp_path):
    """The traverse A, B, C with a new site frame opened at B (site_mini.2: C's traverse frame is not its
    telemetry's): C's day with ``--traverse`` states rock_bc (handed over from B) in C's own site frame
    (site_mini), as the sheet restates it from rover_m -- aim.json and the sheet agree on the frame and the point
    (they were 1.2 m apart: site_mini.2 coordinates labelled site_mini); the verb states the same frame."""
    from pipeline.app.day import make_request, run_day
    from pipeline.app.traverse import build_traverse
    from pipeline.app.traverse_handoff import handoffs_to
    from pipeline.products.artifacts import load_aim

    ws = {s: Path(chain_runs[s].workspace) for s in "ABC"}
    tr = build_traverse([ws[s] for s in "ABC"], tmp_path / "tr", new_frames=["B"], loop_closures=False,
                        products=False)
    assert tr.station("C").frame == "site_mini.2"  # the premise: C is planned in another frame than its own
    ws_c = _copy(ws["C"], tmp_path / "C")
    res = run_day(make_request(chain_build / "C", settings_file=MINI_SETTINGS, previous=ws["B"],
                               traverse=tmp_path / "tr"), ws_c)
    aim = next(c for c in load_aim(ws_c).commands if c.target_id == "rock_bc")
    sheet = res.sheet.command("rock_bc")
    assert aim.handoff.via == "traverse" and aim.frame == sheet.frame == "site_mini"
    assert np.linalg.norm(np.subtract(aim.target.site_ned_m, sheet.target.site_ned_m)) < 0.05, \
        (aim.target.site_ned_m, sheet.target.site_ned_m)
    verb = handoffs_to(tmp_path / "tr", "C", save=False)
    assert verb.frame == "site_mini" and all(c.frame == "site_mini" for c in verb.commands)
