"""Replay of a whole traverse by keys (issue 30, deliverable 8): every station's day in order (each previous
remapped to its replay), then the traverse rebuilt once.  On the mini chain (A, B, C): an unchanged replay reruns
nothing and solves the same poses; a new MSCam boresight, replayed on a Dask cluster, reruns aim, sheet and
report at each station and leaves the poses alone."""

from __future__ import annotations

import numpy as np
import pytest
import yaml

from tests.test_traverse_chain import chain_build, chain_runs  # noqa: F401  (the chain's fixtures)


def _poses(tr):
    return {s.id: (s.pose.matrix, s.pose.cov) for s in tr.stations}


@pytest.mark.slow
def test_a_traverse_replays_by_keys_and_solves_its_graph_once(chain_build, chain_runs, tmp_path):  # noqa: F811
    from dask.distributed import LocalCluster

    from pipeline.app.replay import replay_traverse
    from pipeline.app.traverse import build_traverse
    from pipeline.traverse.model import Traverse

    ws = [chain_runs[s].workspace for s in "ABC"]
    before = build_traverse(ws, tmp_path / "tr", new_frames=["C"], loop_closures=True)
    assert any(e.detail.get("loop_closure") for e in before.edges)  # the loop A -> C is in it, to be rebuilt

    same = replay_traverse(tmp_path / "tr", tmp_path / "same")
    assert [(r["station"], r["reran"]) for r in same["stations"]] == [("A", []), ("B", []), ("C", [])]
    after = Traverse.load(tmp_path / "same")
    assert [s.workspace for s in after.stations] == [tmp_path / "same" / "stations" / n for n in "ABC"]
    assert [f.name for f in after.frames] == [f.name for f in before.frames]  # C opens its frame again
    assert len(after.edges) == len(before.edges)
    for sid, (T, C) in _poses(before).items():
        T2, C2 = _poses(after)[sid]
        assert np.abs(T2 - T).max() < 1e-12 and np.abs(C2 - C).max() < 1e-12, sid
    assert (tmp_path / "same" / "products" / "dem.tif").is_file()

    cfg = yaml.safe_load((chain_build / "A" / "rover.yaml").read_text())
    cfg["frames"]["mscam_optical"]["rpy_deg"][1] += 0.3  # a boresight update after a calibration
    new_cfg = tmp_path / "mini-recal.yaml"
    new_cfg.write_text(yaml.safe_dump(cfg))
    with LocalCluster(n_workers=1, threads_per_worker=1, processes=True, dashboard_address=None) as cluster:
        recal = replay_traverse(tmp_path / "tr", tmp_path / "recal", rover=str(new_cfg),
                                scheduler=cluster.scheduler_address)
    assert [(r["station"], r["reran"]) for r in recal["stations"]] == [
        (s, ["aim", "sheet", "report"]) for s in "ABC"]
    moved = [r for res in recal["stations"] for r in res["rows"] if r["status"] == "commanded"]
    assert moved and all(0.05 < abs(r["d_yaw_deg"]) + abs(r["d_pitch_deg"]) < 1.0 for r in moved)
    for sid, (T, C) in _poses(before).items():
        T2, C2 = _poses(Traverse.load(tmp_path / "recal"))[sid]
        assert np.abs(T2 - T).max() < 1e-12 and np.abs(C2 - C).max() < 1e-12, sid


def test_a_traverse_replay_needs_a_traverse_folder(tmp_path):
    from pipeline.app.replay import replay_traverse
    from pipeline.errors import BadInput

    with pytest.raises(BadInput, match="no traverse here") as e:
        replay_traverse(tmp_path, tmp_path / "out")
    assert e.value.field == "--traverse"


@pytest.mark.slow
def test_a_day_posed_from_a_traverse_is_replayed_from_the_same_traverse(chain_runs, tmp_path):  # noqa: F811
    """C planned with ``--traverse`` (the traverse of A, B): its replay is posed from that traverse with its
    workspaces remapped to the replayed A, B (not from the old ones, nor from the rebuilt one): nothing reruns, the
    same commands."""
    from pipeline.app.day import rebased_request, recorded_request, run_day
    from pipeline.app.replay import copy_archive, replay_traverse
    from pipeline.app.traverse import build_traverse

    ws = {s: chain_runs[s].workspace for s in "ABC"}
    build_traverse([ws["A"], ws["B"]], tmp_path / "ab", loop_closures=False, products=False)
    copy_archive(ws["C"], tmp_path / "C")
    day = run_day(rebased_request(recorded_request(ws["C"]), traverse=tmp_path / "ab"), tmp_path / "C")
    assert recorded_request(tmp_path / "C").traverse == tmp_path / "ab"
    build_traverse([ws["A"], ws["B"], tmp_path / "C"], tmp_path / "abc", loop_closures=False, products=False)
    out = replay_traverse(tmp_path / "abc", tmp_path / "rep")
    assert [(r["station"], r["reran"]) for r in out["stations"]] == [("A", []), ("B", []), ("C", [])]
    posed = recorded_request(tmp_path / "rep" / "stations" / "C").traverse
    assert posed == tmp_path / "rep" / "posed_from" / "C"
    from pipeline.traverse.model import Traverse

    assert [s.workspace for s in Traverse.load(posed).stations] == [tmp_path / "rep" / "stations" / n for n in "AB"]
    assert [r["status"] for r in out["stations"][2]["rows"]] == ["commanded"] * len(day.sheet["commands"])
    assert all(r["d_yaw_deg"] == 0 and r["d_pitch_deg"] == 0 for r in out["stations"][2]["rows"])
