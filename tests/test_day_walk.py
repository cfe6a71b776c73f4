"""A walk of a workspace through one day, traced: the run context followed through every Python call of a mini
day (A, then B with the displacement) enters each stage once and never climbs back from the core into a stage.

Every call is recorded as (caller module, callee module, callee function) with ``sys.setprofile`` and
``threading.setprofile`` (the stages' worker threads too; the report's drawing processes are not traced).
The only calls from the core into ``stages`` are the runner's calls of the stage protocol (``params``,
``inputs``, ``run``, ``code`` and the ``depends``/``name`` attributes' properties); a stage never calls another stage.
"""

from __future__ import annotations

import sys
import threading
from collections import Counter

import pytest

from tests.conftest import MINI_SETTINGS

PROTOCOL = {"params", "inputs", "run", "depends", "code", "__init__"}  # code: the Stage base class's key of its code


def _unit(module: str | None) -> str:
    if not module:
        return "?"
    p = module.split(".")
    if p[0] == "stages":
        return ".".join(p[:2])
    if p[0] == "pipeline":
        return "app" if len(p) > 1 and p[1] == "app" else "core"
    return "lib"


@pytest.mark.slow
def test_a_day_enters_each_stage_once_and_the_core_never_calls_into_a_stage(mini_build, tmp_path):
    from pipeline.app.day import make_request, run_day

    edges: Counter = Counter()
    stage_runs: Counter = Counter()

    def hook(frame, event, arg):
        if event != "call":
            return
        callee = frame.f_globals.get("__name__")
        if not callee or not (callee.startswith("stages") or callee.startswith("pipeline")):
            return
        back = frame.f_back
        while back is not None and not (back.f_globals.get("__name__") or "").startswith(("stages", "pipeline")):
            back = back.f_back  # through library frames (a thread pool, functools) to the project's caller
        caller = back.f_globals.get("__name__") if back is not None else None
        name = frame.f_code.co_name
        edges[(_unit(caller), _unit(callee), caller, callee, name)] += 1
        if name == "run" and callee.startswith("stages") and "self" in frame.f_locals and \
                hasattr(frame.f_locals["self"], "depends"):
            stage_runs[frame.f_locals["self"].name] += 1

    sys.setprofile(hook)
    threading.setprofile(hook)
    try:
        run_day(make_request(mini_build / "A", settings_file=MINI_SETTINGS), tmp_path / "A")
        a_runs = Counter(stage_runs)
        run_day(make_request(mini_build / "B", settings_file=MINI_SETTINGS, previous=tmp_path / "A"), tmp_path / "B")
    finally:
        sys.setprofile(None)
        threading.setprofile(None)
    b_runs = stage_runs - a_runs
    day_a = {"stereo", "cloud", "dem", "pick", "aim", "sheet", "report"}
    assert set(a_runs) >= day_a and all(n == 1 for n in a_runs.values()), a_runs
    assert set(b_runs) >= day_a | {"displacement"} and all(n == 1 for n in b_runs.values()), b_runs
    climbs = sorted({(c, m, f) for (cu, mu, c, m, f) in edges if cu == "core" and mu.startswith("stages")
                     and not (c == "pipeline.run.runner" and f in PROTOCOL)})
    assert not climbs, "the core called into a stage: " + "; ".join(f"{c} -> {m}.{f}" for c, m, f in climbs)
    across = sorted({(c, m, f) for (cu, mu, c, m, f) in edges
                     if cu.startswith("stages") and mu.startswith("stages") and cu != mu})
    assert not across, "a stage called another stage: " + "; ".join(f"{c} -> {m}.{f}" for c, m, f in across)
    # the walk saw the whole day: the app wired it, the runner ran every stage, the stages used the core
    assert any(cu == "app" and c == "pipeline.app.day" for (cu, mu, c, m, f) in edges)
    assert any(c == "pipeline.run.runner" and mu.startswith("stages") and f == "run" for (cu, mu, c, m, f) in edges)
