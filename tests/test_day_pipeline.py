"""The day as one staged, keyed, locked pipeline (SPEC §11), on the mini scenario (small stations, seconds a day).

Keys computed from the code (an edited module makes its stage and everything
downstream stale, nothing upstream), fine-grained rover inputs, one writer per
workspace, nothing written by a run that fails validation, crash safety with
deterministic kills in every stage, replay by keys.
"""

from __future__ import annotations

import hashlib
import json
import os
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import pytest
import yaml

from tests.conftest import MINI_SETTINGS, REPO

DAY = ["stereo", "cloud", "dem", "features", "pick", "displacement", "aim", "sheet", "report"]


def cli(*args, env=None, cwd=REPO, timeout=300):
    e = {**os.environ, "PYTHONPATH": str(REPO), **(env or {})}
    return subprocess.run([sys.executable, "-m", "pipeline.app.cli", *map(str, args)], cwd=cwd, env=e,
                          capture_output=True, text=True, timeout=timeout)


def inproc(*args):
    """The same command line in this process (typer's runner): what a run leaves on disk, its exit status and
    both streams, without a new interpreter's imports (for the runs that need no process of their own)."""
    from types import SimpleNamespace

    from typer.testing import CliRunner

    from pipeline.app.cli import app

    r = CliRunner().invoke(app, [str(a) for a in args])
    if r.exception is not None and not isinstance(r.exception, SystemExit):
        raise r.exception
    return SimpleNamespace(returncode=r.exit_code, stdout=r.stdout, stderr=r.stderr)


def tree_digest(root: Path) -> dict[str, str]:
    """sha256 of every file under root (relative path -> digest), plus the set of folders."""
    out = {}
    for p in sorted(root.rglob("*")):
        rel = str(p.relative_to(root))
        out[rel] = hashlib.sha256(p.read_bytes()).hexdigest() if p.is_file() else "<dir>"
    return out


def copy_ws(src: Path, dst: Path) -> Path:
    shutil.copytree(src, dst, ignore=shutil.ignore_patterns(".lock"))
    return dst


def comparable(sheet) -> dict:
    """A sheet (typed, or its JSON) without its timestamp and commit, inputs compared by role and digest
    (workspace paths differ)."""
    s = json.loads(json.dumps(sheet.to_json_dict() if hasattr(sheet, "to_json_dict") else sheet))
    s.pop("created_utc")
    s["software"].pop("git_commit")  # the reference may come from an earlier commit of unrelated code
    s["inputs"] = sorted((i["role"], i["sha256"]) for i in s["inputs"] if i["role"] != "displacement")
    return s


# ------------------------------------------------------------------------------------------ layout (the layer contracts: tests/test_layering.py)
def test_the_day_is_wired_in_one_place():
    """Only pipeline/app/day.py lists the stage classes; the CLI never does."""
    hits = [str(f.relative_to(REPO)) for f in (REPO / "pipeline").rglob("*.py")
            if "StereoStage(" in f.read_text() or "AimStage(" in f.read_text()]
    assert hits == ["pipeline/app/day.py"]


# ------------------------------------------------------------------------------------------ status and keys
def test_status_lists_every_stage_fresh_after_the_day(mini_runs):
    for sid, expect_disp in (("A", "skipped"), ("B", "fresh")):
        r = inproc("status", mini_runs["root"] / sid)
        assert r.returncode == 0, r.stderr
        rows = {ln.split("│")[1].strip(): ln.split("│")[2].strip() for ln in r.stdout.splitlines()
                if ln.count("│") >= 3 and ln.split("│")[1].strip() in DAY}
        assert list(rows) == DAY
        assert rows.pop("displacement") == expect_disp and set(rows.values()) == {"fresh"}, r.stdout


EDIT_SCRIPT = r"""
import json, sys
from pathlib import Path
from pipeline.app.day import day_status
ws, edits = sys.argv[1], json.loads(sys.argv[2])
out = {}
for rel in edits:
    p = Path(rel)
    src = p.read_text()
    p.write_text(src + "\n\n_EDITED_BY_THE_TEST = 1\n")
    _, states = day_status(ws)
    out[rel] = {s.name: s.status for s in states}
    p.write_text(src)
print(json.dumps(out))
"""


def test_editing_a_module_marks_its_stage_and_downstream_stale_only(mini_runs, tmp_path):
    """A copy of the code, one module edited at a time: status judges by the code itself."""
    code = tmp_path / "code"
    for d in ("pipeline", "stages", "configs"):
        shutil.copytree(REPO / d, code / d, ignore=shutil.ignore_patterns("__pycache__"))
    own = {"stages/terrain/stereo_stage.py": "stereo", "stages/features/stage.py": "features",
           "stages/terrain/cloud_stage.py": "cloud",
           "stages/terrain/dem_stage.py": "dem", "stages/pick/stage.py": "pick",
           "stages/displacement/stage.py": "displacement", "stages/aim/stage.py": "aim",
           "stages/sheet/stage.py": "sheet", "stages/sheet/report_stage.py": "report"}
    expect = {rel: {st} | _downstream_of(st) for rel, st in own.items()}
    # core modules: the stages whose code imports them, and what follows them
    # (the displacement reads the previous station's DEM normals for the cross-station refinement)
    expect["pipeline/products/terrain.py"] = {"pick", "displacement", "aim", "sheet", "report"}
    expect["pipeline/pointing/newton.py"] = {"aim", "sheet", "report"}
    expect["stages/terrain/stereo.py"] = set(DAY)  # rectification and disparities: everything
    # the extraction of the features (and the adapter in front of pycolmap): the features and what reads them,
    # never the stereo or the terrain (which store their artifacts beside the features' types only)
    expect["pipeline/products/features.py"] = {"features"} | _downstream_of("features")
    expect["pipeline/formats/features.py"] = {"features"} | _downstream_of("features")
    env = {**os.environ, "PYTHONPATH": str(code)}
    r = subprocess.run([sys.executable, "-c", EDIT_SCRIPT, str(mini_runs["root"] / "B"), json.dumps(list(expect))],
                       cwd=code, env=env, capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    res = json.loads(r.stdout.strip().splitlines()[-1])
    for rel, stale in expect.items():
        got = {n for n, status in res[rel].items() if status != "fresh"}
        assert got == stale, (rel, res[rel])


def _downstream_of(stage: str) -> set[str]:
    deps = {"features": {"stereo"}, "cloud": {"stereo"}, "dem": {"cloud"}, "pick": {"stereo", "dem"},
            "displacement": {"stereo", "features", "dem"},
            "aim": {"dem", "pick", "displacement"}, "sheet": {"pick", "displacement", "aim"},
            "report": {"dem", "displacement", "sheet"}}
    out, grow = set(), {stage}
    while grow:
        nxt = {s for s, d in deps.items() if d & grow} - out
        out |= nxt
        grow = nxt
    return out


def test_a_core_change_reaches_only_the_stages_that_use_it(mini_runs):
    """Which stages use which core modules (their computed code closure): the pointing core is not terrain code."""
    from pipeline.app.day import day_status

    _, states = day_status(mini_runs["root"] / "B")
    code = {s.name: set(s.description.get("code", {})) for s in states if s.description}
    assert "pipeline.pointing.newton" not in code["stereo"] | code["cloud"] | code["dem"] | code["pick"]
    assert "pipeline.pointing.newton" in code["aim"]
    assert "stages.terrain.cloud_stage" in code["cloud"] and "stages.terrain.cloud_stage" not in code["stereo"]


# ------------------------------------------------------------------------------------------ replay by keys
def _mscam_boresight_config(src: Path, dst: Path) -> Path:
    cfg = yaml.safe_load(src.read_text())
    cfg["frames"]["mscam_optical"]["rpy_deg"][1] += 0.3  # a boresight update after a calibration
    dst.write_text(yaml.safe_dump(cfg, sort_keys=False))
    return dst


def test_a_new_yaw_limit_reruns_only_what_aims(mini_runs, tmp_path):
    """The navcams' images were taken at the angles they record, whatever the joint limits: a new yaw limit
    leaves stereo, cloud, dem and pick fresh and reruns aim, sheet and report (it reran the terrain before)."""
    from pipeline.app.replay import replay
    from pipeline.rover.model import RoverModel
    from pipeline.rover.parts import capture_part, chain_part

    cfg = yaml.safe_load((mini_runs["build"] / "A" / "rover.yaml").read_text())
    cfg["frames"]["mast_yaw"]["joint"]["limits_deg"] = [-170.0, 170.0]
    new = tmp_path / "limits.yaml"
    new.write_text(yaml.safe_dump(cfg, sort_keys=False))
    old_m, new_m = RoverModel.load(mini_runs["build"] / "A" / "rover.yaml"), RoverModel.load(new)
    assert capture_part(old_m, "navcam_left") == capture_part(new_m, "navcam_left")
    assert chain_part(old_m, "navcam_left") != chain_part(new_m, "navcam_left")
    (a,) = replay([mini_runs["root"] / "A"], tmp_path / "out", rover=str(new), jobs=1)
    assert a["reran"] == ["aim", "sheet", "report"], a["reran"]


def test_replay_unchanged_reuses_every_stage_and_an_mscam_change_reruns_aim_sheet_report(mini_runs, tmp_path,
                                                                                      monkeypatch):
    import pipeline.products.terrain_warm as tw
    from pipeline.app.replay import replay

    root = mini_runs["root"]
    monkeypatch.setenv("MASTAIM_REPORT_WORKERS", "2")  # the report waits on its drawing processes: idle time
    took = []
    take = tw.take_warm

    def spy(ws):
        t = take(ws)
        took.append((Path(ws).name, t is not None))
        return t

    monkeypatch.setattr(tw, "take_warm", spy)
    (a, b) = replay([root / "A", root / "B"], tmp_path / "same", jobs=1)
    assert a["reran"] == [] and b["reran"] == []
    assert all(abs(r.get("d_yaw_deg", 0)) < 1e-12 for r in a["rows"] + b["rows"])
    cfg = _mscam_boresight_config(mini_runs["build"] / "A" / "rover.yaml", tmp_path / "recal.yaml")
    (a, b) = replay([root / "A", root / "B"], tmp_path / "recal", rover=str(cfg), jobs=1)
    assert a["reran"] == ["aim", "sheet", "report"] and b["reran"] == ["aim", "sheet", "report"]
    moved = [r for r in a["rows"] + b["rows"] if r["status"] == "commanded"]
    assert moved and all(0.05 < abs(r["d_yaw_deg"]) + abs(r["d_pitch_deg"]) < 1.0 for r in moved)
    # B's terrain was loaded (and its scene built) while A's report pictures were drawn, and B's day used it:
    # the same sheets and pictures as a replay that loads every terrain when it needs it
    assert took == [("A", False), ("B", True)] and tw.held_count() == 0
    monkeypatch.setenv("MASTAIM_REPORT_WORKERS", "1")  # drawn in-process: no wait, nothing loaded ahead
    replay([root / "A", root / "B"], tmp_path / "recal_cold", rover=str(cfg), jobs=1)
    assert took[2:] == [("A", False), ("B", False)]
    for sid in ("A", "B"):
        warm_ws, cold_ws = tmp_path / "recal" / sid, tmp_path / "recal_cold" / sid
        assert (json.loads((warm_ws / "sheet.json").read_text())["commands"]
                == json.loads((cold_ws / "sheet.json").read_text())["commands"])
        pics = sorted(p.name for p in (warm_ws / "stages" / "report").glob("*.png"))
        assert pics and all((warm_ws / "stages" / "report" / n).read_bytes()
                            == (cold_ws / "stages" / "report" / n).read_bytes() for n in pics)
    # B's hand-off came from the replayed A
    req_b = json.loads((tmp_path / "recal" / "B" / "request.json").read_text())
    assert req_b["previous"] == str((tmp_path / "recal" / "A").resolve())
    # the archives are untouched
    assert not (root / "A" / "stages" / ".aim.tmp-old").exists()


def test_products_loaded_ahead_are_taken_only_by_a_workspace_with_the_same_dem_bytes(mini_runs, tmp_path):
    import threading

    import pipeline.products.terrain_warm as tw
    from pipeline.products.terrain import TerrainProducts

    a, b = mini_runs["root"] / "A", mini_runs["root"] / "B"
    copy = copy_ws(a, tmp_path / "A")
    tw.warm(a)
    assert tw.held_count() == 1
    assert tw.take_warm(b) is None and tw.held_count() == 0  # another DEM: not taken, and let go
    tw.warm(a)
    t = tw.take_warm(copy)  # the same bytes in another workspace: taken, naming that workspace
    assert t is not None and t.source == copy / "stages" / "dem" and tw.held_count() == 0
    assert "scene" in t.__dict__  # its ray-casting scene came with it
    assert np.array_equal(t.dem, TerrainProducts.load(a).dem, equal_nan=True)
    assert tw.take_warm(copy) is None  # taken once
    tw.warm(tmp_path / "nothing")  # no dem stage: nothing loaded, no error
    assert tw.held_count() == 0
    tw.warm(a)
    other = []
    th = threading.Thread(target=lambda: other.append(tw.take_warm(a)))  # another thread holds its own
    th.start()
    th.join()
    assert other == [None] and tw.held_count() == 1
    tw.drop_warm()
    assert tw.take_warm(a) is None


def test_idle_work_runs_in_order_once_and_a_failure_is_dropped():
    from pipeline.run import idle

    ran = []
    idle.when_idle(lambda: ran.append(1))
    idle.when_idle(lambda: 1 / 0)
    idle.when_idle(lambda: ran.append(3))
    idle.run_idle()
    idle.run_idle()
    assert ran == [1, 3]
    idle.when_idle(lambda: ran.append(4))
    idle.clear()
    idle.run_idle()
    assert ran == [1, 3]
    idle.when_idle(lambda: ran.append(5))
    import threading

    th = threading.Thread(target=idle.run_idle)  # the queue is this thread's
    th.start()
    th.join()
    assert ran == [1, 3]
    idle.run_idle()
    assert ran == [1, 3, 5]


# ------------------------------------------------------------------------------------------ one writer, no half runs
def test_a_second_run_on_a_locked_workspace_exits_2_at_once(mini_runs, tmp_path):
    ws = copy_ws(mini_runs["root"] / "A", tmp_path / "A")
    go = tmp_path / "go"  # the first run pauses in its stereo stage (holding the lock) until this file exists
    first = subprocess.Popen([sys.executable, "-m", "pipeline.app.cli", "run", mini_runs["build"] / "A", "--out", ws,
                              "--settings", MINI_SETTINGS, "--rerun-from", "stereo"], cwd=REPO,
                             env={**os.environ, "PYTHONPATH": str(REPO), "MASTAIM_FAULT": f"stereo:hold={go}"},
                             stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        for _ in range(1200):  # wait (by polling, not by guessing) until the first run holds the lock
            if (ws / ".lock").exists() and (ws / ".lock").read_text().strip():
                break
            time.sleep(0.05)
        second = cli("run", mini_runs["build"] / "A", "--out", ws, "--settings", MINI_SETTINGS)
        assert first.poll() is None  # refused while the first run still held the workspace: it did not wait
    finally:
        go.touch()
    assert second.returncode == 2 and "locked by another mastaim process" in second.stderr
    assert f"pid {first.pid}" in second.stderr
    _, stderr = first.communicate(timeout=300)
    assert first.returncode == 3, stderr  # a target is refused: exit 3, with its sheet
    assert comparable(json.loads((ws / "sheet.json").read_text())) == comparable(mini_runs["A"].sheet)
    assert (ws / ".lock").read_text() == ""


def test_a_lock_left_by_a_killed_run_is_taken_over_with_a_warning(mini_runs, tmp_path):
    ws = copy_ws(mini_runs["root"] / "A", tmp_path / "A")
    r = cli("run", mini_runs["build"] / "A", "--out", ws, "--settings", MINI_SETTINGS, "--rerun-from", "dem",
            env={"MASTAIM_FAULT": "dem:1"})
    assert r.returncode == -9 and json.loads((ws / ".lock").read_text())["pid"] > 0
    r = inproc("run", mini_runs["build"] / "A", "--out", ws, "--settings", MINI_SETTINGS)
    assert r.returncode == 3 and "took over the lock" in r.stderr and "no longer running" in r.stderr


BAD_RUNS = {
    "targets file": lambda w, t: ["--targets", _write(t / "bad_targets.yaml", "targets:\n  - {id: x, rover_m: [1, 2]}\n")],
    "settings file": lambda w, t: ["--settings", _write(t / "bad_settings.yaml", "terrain: {stereo: {mode: fast}}\n")],
    "--previous missing": lambda w, t: ["--previous", t / "nope"],
    "--previous itself": lambda w, t: ["--previous", w],
    "--previous not a workspace": lambda w, t: ["--previous", _mkdir(t / "empty")],
    "--previous same station": lambda w, t: ["--previous", copy_ws(w, t / "A_again")],
    "rerun-from unknown stage": lambda w, t: ["--rerun-from", "nope"],
}


def _write(p: Path, text: str) -> Path:
    p.write_text(text)
    return p


def _mkdir(p: Path) -> Path:
    p.mkdir()
    return p


@pytest.mark.parametrize("case", list(BAD_RUNS))
def test_a_run_that_exits_2_leaves_the_workspace_byte_identical(case, mini_runs, tmp_path):
    ws = copy_ws(mini_runs["root"] / "A", tmp_path / "A")
    extra = [str(x) for x in BAD_RUNS[case](ws, tmp_path)]
    before = tree_digest(ws)
    args = ["run", mini_runs["build"] / "A", "--out", ws, *extra]
    if "--settings" not in extra:
        args += ["--settings", MINI_SETTINGS]
    # one case in a process of its own: what a user sees on fd 2 (warnings, logging), not only the CLI's stream
    r = cli(*args) if case == "--previous itself" else inproc(*args)
    assert r.returncode == 2, (r.returncode, r.stderr)
    assert "Traceback" not in r.stderr and len(r.stderr.strip().splitlines()) == 1, r.stderr
    assert tree_digest(ws) == before


# ------------------------------------------------------------------------------------------ crash safety
@pytest.mark.parametrize("stage", DAY)
def test_a_kill_in_any_stage_then_a_rerun_gives_the_reference_sheet(stage, mini_runs, tmp_path):
    sid = "B" if stage == "displacement" else "A"
    ref = mini_runs[sid].sheet
    ws = copy_ws(mini_runs["root"] / sid, tmp_path / sid)
    for name in DAY[DAY.index(stage):]:  # as if the day had not got that far yet
        shutil.rmtree(ws / "stages" / name, ignore_errors=True)
    args = ["run", mini_runs["build"] / sid, "--out", ws, "--settings", MINI_SETTINGS]
    if sid == "B":
        args += ["--previous", mini_runs["root"] / "A"]
    r = cli(*args, env={"MASTAIM_FAULT": f"{stage}:1"})
    assert r.returncode == -9, r.stderr  # killed (SIGKILL) inside the stage
    assert not (ws / "stages" / stage / "manifest.json").exists()
    assert list((ws / "stages").glob(f".{stage}.tmp-*")), "the killed stage left its staging folder"
    # what kills at other moments leave, named as their writers name them: a commit's old folder (killed between
    # its two renames) and atomic writes' temp files (killed inside one); every writer holds the lock while its
    # temporaries exist, so the rerun, once it holds the lock, removes them all
    shutil.copytree(mini_runs["root"] / sid / "stages" / "stereo", ws / "stages" / ".stereo.tmp-old-4242")
    for name in ("sheet.json", "run_log.json", "request.json"):
        os.close(tempfile.mkstemp(prefix=f".{name}.", suffix=".tmp", dir=ws)[0])
    r = inproc(*args)
    assert r.returncode == (3 if ref["refused"] else 0), r.stderr
    assert sorted(p.name for p in ws.rglob(".*")) == [".lock"]  # no temporary of the dead run left anywhere
    assert comparable(json.loads((ws / "sheet.json").read_text())) == comparable(ref)


def test_a_kill_between_manifest_and_rename_is_not_a_committed_stage(mini_runs, tmp_path):
    ws = copy_ws(mini_runs["root"] / "A", tmp_path / "A")
    args = ["run", mini_runs["build"] / "A", "--out", ws, "--settings", MINI_SETTINGS]
    r = cli(*args, "--rerun-from", "aim", env={"MASTAIM_FAULT": "aim:commit"})
    assert r.returncode == -9
    (partial,) = list((ws / "stages").glob(".aim.tmp-*"))
    assert (partial / "manifest.json").exists()  # complete but never renamed: it does not count
    r = inproc("status", ws)
    assert r.returncode == 0 and "aim" in r.stdout
    r = inproc(*args)
    assert r.returncode == 3 and comparable(json.loads((ws / "sheet.json").read_text())) == comparable(mini_runs["A"].sheet)


@pytest.mark.parametrize("stage", ["stereo", "pick", "report"])
def test_rerun_from_a_stage_recomputes_it_and_what_follows(stage, mini_runs, tmp_path):
    ws = copy_ws(mini_runs["root"] / "A", tmp_path / "A")
    r = inproc("run", mini_runs["build"] / "A", "--out", ws, "--settings", MINI_SETTINGS, "--rerun-from", stage)
    assert r.returncode == 3, r.stderr
    log = json.loads((ws / "run_log.json").read_text())
    ran = [s["stage"] for s in log["stages"] if s["status"] == "ran"]
    day_a = [s for s in DAY if s != "displacement"]
    assert ran == day_a[day_a.index(stage):]


def test_the_catalogue_records_a_rerun_day_once(mini_runs, tmp_path):
    from pipeline.inputs.catalogue import Catalogue

    ws = copy_ws(mini_runs["root"] / "A", tmp_path / "A")
    before = Catalogue.of_workspace(ws)
    n = {t: len(before.history(t)) for t in before.ids()}
    before.close()
    assert inproc("run", mini_runs["build"] / "A", "--out", ws, "--settings", MINI_SETTINGS).returncode == 3
    after = Catalogue.of_workspace(ws)
    assert {t: len(after.history(t)) for t in after.ids()} == n and n
    after.close()


def test_every_coordinate_of_a_mini_sheet_is_in_its_stated_frame(mini_runs):
    import numpy as np

    from pipeline.geometry.frames import T_site_rover_from_pose, invert_T, transform_points

    for sid in ("A", "B"):
        sheet = mini_runs[sid].sheet
        p = sheet["rover_pose"]
        T = T_site_rover_from_pose(p["position_ned_m"], p["heading_deg"], p["pitch_deg"], p["roll_deg"])
        assert sheet["commands"]
        for c in sheet["commands"]:
            back = transform_points(invert_T(T), np.array(c["target"]["site_ned_m"]))
            assert np.abs(back - np.array(c["target"]["rover_m"])).max() < 1e-6
    assert mini_runs["B"].sheet["rover_pose"]["source"] == "displacement from station A"
