"""Replay of archived stations (own config: identical sheet; modified config: the diff shows it), on a
local process and on a Dask LocalCluster; determinism of the daily run."""

import json

import pytest
import yaml

from stages.flows.replay import replay

pytestmark = pytest.mark.slow


def _strip(sheet):
    s = json.loads(json.dumps(sheet))
    s.pop("created_utc")
    return s


def test_replay_with_own_config_reproduces_the_sheet(sample_runs, tmp_path):
    arch = sample_runs["root"] / "A"
    (res,) = replay([arch], tmp_path, jobs=1)
    rows = [r for r in res["rows"] if r["status"] == "commanded"]
    assert len(rows) >= 4
    for r in rows:
        assert abs(r["d_yaw_deg"]) <= 1e-9 and abs(r["d_pitch_deg"]) <= 1e-9 and not r["windows_changed"]
    # determinism: the same inputs give the same sheet but for its timestamp
    old = json.loads((arch / "sheet.json").read_text())
    new = json.loads((tmp_path / "A" / "sheet.json").read_text())
    assert _strip(old) == _strip(new)


def test_replay_with_a_modified_config_on_a_dask_cluster_shows_the_change(sample_runs, tmp_path):
    from dask.distributed import LocalCluster

    from tests.conftest import NOMINAL

    cfg = yaml.safe_load(NOMINAL.read_text())
    cfg["frames"]["mscam_optical"]["rpy_deg"][1] += 0.3  # a boresight update after a calibration
    new_cfg = tmp_path / "zhurong-recal.yaml"
    new_cfg.write_text(yaml.safe_dump(cfg))
    with LocalCluster(n_workers=1, threads_per_worker=1, processes=True, dashboard_address=None) as cluster:
        (res,) = replay([sample_runs["root"] / "A"], tmp_path / "out", rover=str(new_cfg), scheduler=cluster.scheduler_address)
    rows = [r for r in res["rows"] if r["status"] == "commanded"]
    assert rows and all(abs(r["d_yaw_deg"]) + abs(r["d_pitch_deg"]) > 0.05 for r in rows)
