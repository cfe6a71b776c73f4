"""The staged runner: freshness, reruns from a stage, atomic commits, crash safety (fast fake stages)."""

import json
import os
from pathlib import Path

import pytest

from pipeline.run.lock import WorkspaceLock
from pipeline.run.runner import Runner, Stage
from pipeline.run.workspace import Workspace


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
    return S()


@pytest.fixture
def setup(tmp_path):
    ctx = Ctx(tmp_path)
    ws = Workspace(tmp_path / "ws")
    runner = Runner(ws, [make("a", ()), make("b", ("a",)), make("c", ("b",))], ctx)
    with WorkspaceLock(ws.root) as lock:
        runner.lock = lock
        yield ctx, ws, runner


def test_first_run_then_all_fresh(setup):
    ctx, ws, runner = setup
    runner.run(runner.lock)
    assert ctx.calls == ["a", "b", "c"]
    assert [s.status for s in runner.states()] == ["fresh"] * 3
    runner.run(runner.lock)
    assert ctx.calls == ["a", "b", "c"]  # nothing reran
    log = json.loads((ws.root / "run_log.json").read_text())
    assert [s["status"] for s in log["stages"]] == ["fresh"] * 3


def test_param_change_reruns_that_stage_and_later_only(setup):
    ctx, ws, runner = setup
    runner.run(runner.lock)
    ctx.params["b"] = 2
    st = {s.name: s for s in runner.states()}
    assert st["a"].status == "fresh" and st["b"].status == "stale" and "parameters changed" in st["b"].reason
    assert st["c"].status == "stale" and "upstream" in st["c"].reason
    ctx.calls.clear()
    runner.run(runner.lock)
    assert ctx.calls == ["b", "c"]
    assert (ws.path("b", "b.txt")).read_text() == "b2"


def test_input_change_and_rerun_from(setup):
    ctx, ws, runner = setup
    runner.run(runner.lock)
    ctx.input.write_text("v2")
    assert runner.states()[0].reason.startswith("inputs changed")
    ctx.calls.clear()
    runner.run(runner.lock)
    assert ctx.calls == ["a", "b", "c"]
    ctx.calls.clear()
    runner.run(runner.lock, rerun_from="b")
    assert ctx.calls == ["b", "c"]


def test_crash_mid_stage_leaves_nothing_done_and_keeps_earlier_artifacts(setup):
    ctx, ws, runner = setup
    runner.run(runner.lock)
    before = ws.path("b", "b.txt").read_text()
    ctx.params["b"] = 3
    ctx.fail_in = "b"
    with pytest.raises(RuntimeError):
        runner.run(runner.lock)
    # the previous complete b is still there, untouched; nothing partial counts
    assert ws.path("b", "b.txt").read_text() == before
    assert not list(ws.stages_dir.glob(".b.tmp-*"))
    assert {s.name: s.status for s in runner.states()}["b"] == "stale"
    ctx.fail_in = None
    ctx.calls.clear()
    runner.run(runner.lock)
    assert ctx.calls == ["b", "c"] and ws.path("b", "b.txt").read_text() == "b3"


def test_tampered_output_is_not_reused(setup):
    ctx, ws, runner = setup
    runner.run(runner.lock)
    ws.path("c", "more.txt").write_text("changed size")
    st = runner.states()[2]
    assert st.status == "stale" and "more.txt" in st.reason
    ctx.calls.clear()
    runner.run(runner.lock)
    assert ctx.calls == ["c"]


def test_unknown_rerun_stage_is_bad_input(setup):
    from pipeline.errors import BadInput

    _, _, runner = setup
    with pytest.raises(BadInput, match="no stage 'zz'"):
        runner.run(runner.lock, rerun_from="zz")


def test_a_run_needs_the_workspace_lock(tmp_path):
    from pipeline.errors import MastaimError

    ctx = Ctx(tmp_path)
    runner = Runner(Workspace(tmp_path / "ws"), [make("a", ())], ctx)
    with pytest.raises(MastaimError, match="lock"):
        runner.run(None)
    assert ctx.calls == []


def test_the_code_key_is_computed_from_the_stage_module_and_what_it_imports():
    from stages.terrain.cloud_stage import CloudStage
    from stages.terrain.stereo_stage import StereoStage

    stereo, cloud = StereoStage().code(), CloudStage().code()
    assert {"stages.terrain.stereo_stage", "stages.terrain.stereo", "pipeline.run.runner", "pipeline.rover.model"} <= set(stereo)
    assert "stages.terrain.cloud_stage" not in stereo and "stages.terrain.cloud" in cloud
    assert all(len(d) == 64 for d in cloud.values())


def test_a_docstring_or_comment_changes_no_code_key(tmp_path):
    from pipeline.run.codehash import _parse

    a, b = tmp_path / "a.py", tmp_path / "b.py"
    a.write_text('"""Doc."""\nimport os\n\n\ndef f(x):\n    """What f does."""\n    return x + 1  # one\n')
    b.write_text('import os\n\ndef f(x):\n    return x + 1\n')
    assert _parse(a)[0] == _parse(b)[0]
    b.write_text('import os\n\ndef f(x):\n    return x + 2\n')
    assert _parse(a)[0] != _parse(b)[0]


def test_a_modules_parse_is_kept_beside_its_bytecode_for_those_bytes_only(tmp_path, monkeypatch):
    import json
    import sys

    from pipeline.run import codehash

    monkeypatch.setattr(sys, "dont_write_bytecode", False)
    monkeypatch.setattr(codehash, "_PARSED", {})
    a = tmp_path / "a.py"
    a.write_text("import os\nfrom . import b\nfrom ..c import d, e\n\n\ndef f(x):\n    return x + 1\n")
    fresh = codehash._parse_source(a.read_bytes(), str(a))
    assert codehash._parse(a) == fresh and fresh[1] == (("os", -1, ()), ("", 1, ("b",)), ("c", 2, ("d", "e")))
    cache = tmp_path / "__pycache__" / f"a.{sys.implementation.cache_tag}.codekey.json"
    assert codehash._cache_file(a) == cache  # beside a.py's bytecode
    entry = json.loads(cache.read_text())
    codehash._PARSED.clear()
    assert codehash._parse(a) == fresh  # read back from the cache: the same result
    entry["digest"] = "f" * 64  # what the cache says is what a new process takes for those bytes ...
    cache.write_text(json.dumps(entry))
    codehash._PARSED.clear()
    assert codehash._parse(a)[0] == "f" * 64
    a.write_text("import os\n\n\ndef f(x):\n    return x + 2\n")  # ... and only for those bytes
    assert codehash._parse(a)[0] not in ("f" * 64, fresh[0])
    assert json.loads(cache.read_text())["source_sha256"] == codehash.hashlib.sha256(a.read_bytes()).hexdigest()
    entry = json.loads(cache.read_text())
    monkeypatch.setattr(codehash, "_PARSER", "another parser")  # an edited codehash parses everything again
    codehash._PARSED.clear()
    cache.write_text(json.dumps({**entry, "digest": "f" * 64}))
    assert codehash._parse(a)[0] == entry["digest"]
    cache.write_text("{not json")  # a damaged entry is parsed again
    codehash._PARSED.clear()
    assert codehash._parse(a)[0] == entry["digest"]
    monkeypatch.setattr(sys, "dont_write_bytecode", True)  # PYTHONDONTWRITEBYTECODE: nothing written
    cache.unlink()
    codehash._PARSED.clear()
    assert codehash._parse(a)[0] == entry["digest"] and not cache.exists()
    monkeypatch.setattr(sys, "dont_write_bytecode", False)
    monkeypatch.setattr(sys, "pycache_prefix", str(tmp_path / "prefix"))  # PYTHONPYCACHEPREFIX: there, as the bytecode
    codehash._PARSED.clear()
    assert codehash._parse(a)[0] == entry["digest"] and not cache.exists()
    assert codehash._cache_file(a).is_file() and str(codehash._cache_file(a)).startswith(str(tmp_path / "prefix"))


def _dead_run_leftovers(ws: Workspace) -> tuple[list[Path], list[Path]]:
    """What a run killed at various moments leaves (made with the writers' own naming), and what must stay."""
    import tempfile

    ws.stages_dir.mkdir(parents=True, exist_ok=True)
    staging = Path(tempfile.mkdtemp(prefix=".dem.tmp-", dir=ws.stages_dir))  # killed inside a stage
    (staging / "sub").mkdir()
    (staging / "sub" / "dem.tif").write_bytes(b"x" * 10)
    os.close(tempfile.mkstemp(prefix=".filled.tif.", suffix=".tmp", dir=staging)[0])  # an atomic write inside it
    trash = ws.stages_dir / ".aim.tmp-old-4242"  # killed between the two renames of a commit
    trash.mkdir()
    (trash / "manifest.json").write_text("{}")
    temps = [staging, trash]
    for folder, name in ((ws.root, "sheet.json"), (ws.root, "request.json"), (ws.stages_dir, "x")):
        fd, t = tempfile.mkstemp(prefix=f".{name}.", suffix=".tmp", dir=folder)  # killed inside an atomic write
        os.close(fd)
        temps.append(Path(t))
    keep = [ws.root / "catalogue.sqlite-journal", ws.root / ".notes", ws.stages_dir / ".hidden",
            ws.root / "frames" / ".f.png.ab12cd34.tmp", ws.root / "sheet.json.tmp"]
    for k in keep:
        k.parent.mkdir(parents=True, exist_ok=True)
        k.write_text("not a temporary of a run")
    return temps, keep


def test_taking_the_lock_removes_every_temporary_of_dead_runs_and_nothing_else(tmp_path):
    ws = Workspace(tmp_path / "ws")
    temps, keep = _dead_run_leftovers(ws)
    (ws.root / ".user.tmp-1").mkdir()  # named like a staging folder but not in stages/: not a run's
    assert sorted(ws.dead_temporaries()) == sorted(temps)
    with WorkspaceLock(ws.root):
        assert not any(t.exists() for t in temps)
        assert all(k.read_text() == "not a temporary of a run" for k in keep) and (ws.root / ".user.tmp-1").is_dir()
        assert ws.dead_temporaries() == []


def test_a_live_writers_temporaries_are_never_removed(tmp_path):
    """Only the holder of the lock removes temporaries, and a live writer holds it while its temporaries exist."""
    from pipeline.run.lock import WorkspaceLocked

    ws = Workspace(tmp_path / "ws")
    with WorkspaceLock(ws.root), ws.staging("dem") as live:
        (live / "dem.tif").write_bytes(b"x")
        with pytest.raises(WorkspaceLocked):
            WorkspaceLock(ws.root).acquire()  # a second writer: refused before it touches anything
        assert (live / "dem.tif").exists()
        assert ws.dead_temporaries() == [live]  # it is one by name; only the lock says whose it is
    assert not live.exists()  # removed by its own writer on the way out


def test_a_run_removes_the_temporaries_of_dead_runs(setup):
    ctx, ws, runner = setup
    temps, keep = _dead_run_leftovers(ws)  # appeared while we hold the lock: as if left before we took it
    runner.run(runner.lock)
    assert ctx.calls == ["a", "b", "c"] and not any(t.exists() for t in temps) and all(k.exists() for k in keep)
