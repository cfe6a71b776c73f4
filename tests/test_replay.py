"""Replay by keys on a Dask cluster: a new MSCam boresight re-runs only aim, sheet and report of the archived
mini station, and the diff shows the change (the unchanged replay is in test_day_pipeline.py)."""

import yaml

from pipeline.app.replay import replay


def test_replay_with_a_new_boresight_on_a_dask_cluster_reruns_only_aim_sheet_report(mini_runs, tmp_path):
    from dask.distributed import LocalCluster

    cfg = yaml.safe_load((mini_runs["build"] / "A" / "rover.yaml").read_text())
    cfg["frames"]["mscam_optical"]["rpy_deg"][1] += 0.3  # a boresight update after a calibration
    new_cfg = tmp_path / "mini-recal.yaml"
    new_cfg.write_text(yaml.safe_dump(cfg))
    with LocalCluster(n_workers=1, threads_per_worker=1, processes=True, dashboard_address=None) as cluster:
        (res,) = replay([mini_runs["root"] / "A"], tmp_path / "out", rover=str(new_cfg),
                        scheduler=cluster.scheduler_address)
    assert res["reran"] == ["aim", "sheet", "report"] and len(res["reused"]) == 5
    rows = [r for r in res["rows"] if r["status"] == "commanded"]
    assert rows and all(0.05 < abs(r["d_yaw_deg"]) + abs(r["d_pitch_deg"]) < 1.0 for r in rows)
