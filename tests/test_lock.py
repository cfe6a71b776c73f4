"""The workspace lock's file and take-over, and the workspace's checks of a committed stage (hand-made cases)."""

from __future__ import annotations

import json
import os
import subprocess
import sys

import pytest

from pipeline.run.lock import WorkspaceLock, WorkspaceLocked
from pipeline.run.workspace import Workspace


def _holder(ws_root):
    return (ws_root / ".lock").read_text()


def test_the_holder_is_named_in_the_file_and_a_clean_release_empties_it(tmp_path):
    warned = []
    with WorkspaceLock(tmp_path / "ws", warn=warned.append) as lock:
        assert lock.held and json.loads(_holder(tmp_path / "ws"))["pid"] == os.getpid()
        with pytest.raises(WorkspaceLocked) as e:  # a second writer, even in the same process
            WorkspaceLock(tmp_path / "ws").acquire()
        assert f"pid {os.getpid()}" in str(e.value)
    assert not lock.held and _holder(tmp_path / "ws") == ""
    with WorkspaceLock(tmp_path / "ws", warn=warned.append):
        pass
    assert warned == []  # a cleanly released lock is no take-over


def _dead_pid() -> int:
    p = subprocess.Popen([sys.executable, "-c", "pass"])
    p.wait()
    return p.pid


@pytest.mark.parametrize("who", ["dead", "alive, not holding it", "unreadable"])
def test_a_lock_file_left_non_empty_is_taken_over_with_one_warning_naming_the_state(who, tmp_path):
    ws = tmp_path / "ws"
    ws.mkdir()
    live = None
    if who == "unreadable":
        (ws / ".lock").write_bytes(b"\xff\xfe not json")
    else:
        if who == "dead":
            pid = _dead_pid()
        else:
            live = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(60)"])
            pid = live.pid
        (ws / ".lock").write_text(json.dumps({"pid": pid, "host": "h", "started_utc": "2026-01-01T00:00:00Z"}))
    warned = []
    try:
        with WorkspaceLock(ws, warn=warned.append):
            assert json.loads(_holder(ws))["pid"] == os.getpid()
    finally:
        if live is not None:
            live.kill()
            live.wait()
    assert len(warned) == 1 and "took over the lock" in warned[0]
    assert ("not holding it" if who.startswith("alive") else "no longer running") in warned[0]
    if who != "unreadable":
        assert f"left by pid {pid} " in warned[0]


def _committed(tmp_path):
    ws = Workspace(tmp_path / "ws")
    with ws.staging("s") as t:
        (t / "out.bin").write_bytes(b"abcdef")
        ws.commit("s", t, {"key": "k"})
    return ws


def test_a_same_size_edit_of_an_output_is_found_by_the_deep_check_only(tmp_path):
    ws = _committed(tmp_path)
    assert ws.outputs_intact("s", deep=True) == (True, "intact")
    ws.path("s", "out.bin").write_bytes(b"abcdeX")  # same size
    assert ws.outputs_intact("s") == (True, "intact")
    assert ws.outputs_intact("s", deep=True) == (False, "output out.bin changed")
    ws.path("s", "out.bin").write_bytes(b"abc")
    assert ws.outputs_intact("s") == (False, "output out.bin changed size")


@pytest.mark.parametrize("text", ["[1, 2]", "\"a string\"", "{broken", ""])
def test_a_manifest_that_is_no_mapping_is_no_manifest(text, tmp_path):
    ws = _committed(tmp_path)
    (ws.stage_dir("s") / "manifest.json").write_text(text)
    assert ws.manifest("s") is None and ws.outputs_intact("s") == (False, "no manifest")
