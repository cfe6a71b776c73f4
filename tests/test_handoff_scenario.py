"""Cross-station hand-off end to end on a built scenario of its own (benchmarks/bench_handoff.py, cached build):
station B imaged as the advice prescribed, displacement against the truth, the handed-over target on the truth."""

from __future__ import annotations

import json

import numpy as np
import pytest

pytestmark = pytest.mark.scenario  # builds its own full-size stations (minutes): make test-scenarios


@pytest.fixture(scope="module")
def run():
    from benchmarks.bench_handoff import CASES, run_case

    return run_case(next(c for c in CASES if c.name == "flat_5m"), log=lambda m: None)


def test_advice_prescribed_a_look_back_pair(run):
    purposes = [p for _, p in run.pairs_b]
    assert purposes[:5] == ["panorama"] * 5 and "look-back" in purposes
    look = [a for a, p in run.pairs_b if p == "look-back"]
    assert all(abs(y) >= 120 for y, _ in look)


def test_displacement_within_bands_and_consistent(run):
    from benchmarks.bench_handoff import errors

    r = run.result
    e = errors(run)
    assert r.passed, r.reason
    assert 0 < e.pos_m / e.traverse_m < 0.002 and 0 < abs(e.heading_deg) < 0.05
    assert e.pos_m < e.odo_pos_m / 10
    assert 0 < e.nees < 22.5  # chi-square, 6 dof, 99.9 %
    used = [p for p in r.pairs if p.inliers]
    assert used and all(p.shared_m2 >= 1.5 or p.status == "guided" for p in used)
    assert r.gate("bearing_spread_deg").value > 10 and r.gate("range_spread_m").value > 1


def test_handed_over_target_lands_in_its_block(run):
    from benchmarks.bench_handoff import closed_loop

    loop = closed_loop(run)
    assert [x.target_id for x in loop] == ["far_target"] and all(x.inside_block and x.visible for x in loop)
    cmd = next(c for c in run.sheet_b["commands"] if c["target_id"] == "far_target")
    assert cmd["flow"] == "cross_station" and cmd["checks"]["visibility"] == "passed"


def test_attempt_record_on_disk(run):
    d = json.loads((run.root / "wsB" / "stages" / "displacement" / "displacement.json").read_text())
    assert d["passed"] is True and d["failed_gates"] == [] and len(d["gates"]) >= 10
    assert all({"name", "value", "threshold", "sense", "passed"} <= set(g) for g in d["gates"])
    assert np.isfinite(d["cov6"]).all() and d["pairs"] and d["schema_id"] == "mastaim.displacement/1"
