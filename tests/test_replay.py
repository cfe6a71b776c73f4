"""Replay of archived sample stations by keys: own config -> nothing recomputed, the same sheet; a new MSCam
boresight -> only aim, sheet and report re-run, on a Dask LocalCluster, and the diff shows the change."""

import json

import pytest
import yaml

from pipeline.app.replay import replay

pytestmark = pytest.mark.slow


def test_replay_with_own_config_reuses_every_stage_and_reproduces_the_sheet(sample_runs, tmp_path):
    arch = sample_runs["root"] / "A"
    (res,) = replay([arch], tmp_path, jobs=1)
    assert res["reran"] == [] and len(res["reused"]) == 7
    rows = [r for r in res["rows"] if r["status"] == "commanded"]
    assert len(rows) >= 4
    for r in rows:
        assert r["d_yaw_deg"] == 0.0 and r["d_pitch_deg"] == 0.0 and not r["windows_changed"]
    assert json.loads((arch / "sheet.json").read_text()) == json.loads((tmp_path / "A" / "sheet.json").read_text())


def test_replay_with_a_new_boresight_on_a_dask_cluster_reruns_only_aim_sheet_report(sample_runs, tmp_path):
    from dask.distributed import LocalCluster

    from tests.conftest import NOMINAL

    cfg = yaml.safe_load(NOMINAL.read_text())
    cfg["frames"]["mscam_optical"]["rpy_deg"][1] += 0.3  # a boresight update after a calibration
    new_cfg = tmp_path / "zhurong-recal.yaml"
    new_cfg.write_text(yaml.safe_dump(cfg))
    with LocalCluster(n_workers=1, threads_per_worker=1, processes=True, dashboard_address=None) as cluster:
        (res,) = replay([sample_runs["root"] / "A"], tmp_path / "out", rover=str(new_cfg),
                        scheduler=cluster.scheduler_address)
    assert res["reran"] == ["aim", "sheet", "report"]
    rows = [r for r in res["rows"] if r["status"] == "commanded"]
    assert rows and all(0.05 < abs(r["d_yaw_deg"]) + abs(r["d_pitch_deg"]) < 1.0 for r in rows)
