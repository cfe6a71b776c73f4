"""The staged runner: freshness, reruns from a stage, atomic commits, crash safety (fast fake stages)."""

import json
from pathlib import Path

import pytest

from pipeline.runner import Runner, Stage
from pipeline.workspace import Workspace


class Ctx:
    def __init__(self, tmp):
        self.params = {"a": 1, "b": 1, "c": 1}
        self.calls = []
        self.input = tmp / "input.txt"
        self.input.write_text("v1")
        self.fail_in = None


def make(name, deps):
    class S(Stage):
        def params(self, ctx):
            return {"p": ctx.params[name]}

        def inputs(self, ctx):
            return {"input": ctx.input} if name == "a" else {}

        def run(self, ctx, out: Path, progress):
            ctx.calls.append(name)
            (out / f"{name}.txt").write_text(f"{name}{ctx.params[name]}")
            if ctx.fail_in == name:
                raise RuntimeError("killed mid-stage")
            (out / "more.txt").write_text("x")
            return {"n": 1}

    S.name = name
    S.depends = deps
    S.code = ("pipeline.runner",)
    return S()


@pytest.fixture
def setup(tmp_path):
    ctx = Ctx(tmp_path)
    ws = Workspace(tmp_path / "ws")
    runner = Runner(ws, [make("a", ()), make("b", ("a",)), make("c", ("b",))], ctx)
    return ctx, ws, runner


def test_first_run_then_all_fresh(setup):
    ctx, ws, runner = setup
    runner.run()
    assert ctx.calls == ["a", "b", "c"]
    assert [s.status for s in runner.states()] == ["fresh"] * 3
    runner.run()
    assert ctx.calls == ["a", "b", "c"]  # nothing reran
    log = json.loads((ws.root / "run_log.json").read_text())
    assert [s["status"] for s in log["stages"]] == ["fresh"] * 3


def test_param_change_reruns_that_stage_and_later_only(setup):
    ctx, ws, runner = setup
    runner.run()
    ctx.params["b"] = 2
    st = {s.name: s for s in runner.states()}
    assert st["a"].status == "fresh" and st["b"].status == "stale" and "parameters changed" in st["b"].reason
    assert st["c"].status == "stale" and "upstream" in st["c"].reason
    ctx.calls.clear()
    runner.run()
    assert ctx.calls == ["b", "c"]
    assert (ws.path("b", "b.txt")).read_text() == "b2"


def test_input_change_and_rerun_from(setup):
    ctx, ws, runner = setup
    runner.run()
    ctx.input.write_text("v2")
    assert runner.states()[0].reason.startswith("inputs changed")
    ctx.calls.clear()
    runner.run()
    assert ctx.calls == ["a", "b", "c"]
    ctx.calls.clear()
    runner.run(rerun_from="b")
    assert ctx.calls == ["b", "c"]


def test_crash_mid_stage_leaves_nothing_done_and_keeps_earlier_artifacts(setup):
    ctx, ws, runner = setup
    runner.run()
    before = ws.path("b", "b.txt").read_text()
    ctx.params["b"] = 3
    ctx.fail_in = "b"
    with pytest.raises(RuntimeError):
        runner.run()
    # the previous complete b is still there, untouched; nothing partial counts
    assert ws.path("b", "b.txt").read_text() == before
    assert not list(ws.stages_dir.glob(".b.tmp-*"))
    assert {s.name: s.status for s in runner.states()}["b"] == "stale"
    ctx.fail_in = None
    ctx.calls.clear()
    runner.run()
    assert ctx.calls == ["b", "c"] and ws.path("b", "b.txt").read_text() == "b3"


def test_tampered_output_is_not_reused(setup):
    ctx, ws, runner = setup
    runner.run()
    ws.path("c", "more.txt").write_text("changed size")
    st = runner.states()[2]
    assert st.status == "stale" and "more.txt" in st.reason
    ctx.calls.clear()
    runner.run()
    assert ctx.calls == ["c"]


def test_unknown_rerun_stage_is_bad_input(setup):
    from pipeline.errors import BadInput

    _, _, runner = setup
    with pytest.raises(BadInput, match="no stage 'zz'"):
        runner.run(rerun_from="zz")
