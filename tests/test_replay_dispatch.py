"""mastaim replay takes station workspaces or one traverse folder (replayed whole, the graph solved once)."""

from __future__ import annotations

import pytest

import pipeline.app.replay as rp
from pipeline.errors import BadInput


def test_a_traverse_folder_is_replayed_as_a_traverse_and_workspaces_as_workspaces(tmp_path, monkeypatch):
    calls = []
    monkeypatch.setattr(rp, "replay_traverse", lambda d, o, r, j, s, log: calls.append(("traverse", d)) or
                        {"stations": [{"station": "A"}], "traverse": str(o), "seconds": 0.0})
    monkeypatch.setattr(rp, "replay", lambda a, o, r, j, s: calls.append(("workspaces", list(a))) or [{"station": "A"}])
    tdir, ws = tmp_path / "trav", tmp_path / "A"
    tdir.mkdir()
    ws.mkdir()
    (tdir / "traverse.json").write_text("{}")
    assert rp.replay_any([tdir], tmp_path / "out") == ([{"station": "A"}], tmp_path / "out")
    assert rp.replay_any([ws], tmp_path / "out2") == ([{"station": "A"}], None)
    assert calls == [("traverse", tdir), ("workspaces", [ws])]
    with pytest.raises(BadInput) as e:
        rp.replay_any([ws, tdir], tmp_path / "out3")
    assert e.value.exit_code == 2 and "alone" in str(e.value)
