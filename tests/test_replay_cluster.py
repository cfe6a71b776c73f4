"""A replay on a Dask cluster of separate processes (a ``dask scheduler`` and a ``dask worker --nthreads 1``
spawned as subprocesses, benchmarks/bench_scaleout.py's) gives the sheets of the local replay: two mini
workspaces after an MSCam boresight change."""

import pytest
import yaml

from benchmarks.bench_scaleout import DASK, dask_cluster, differences, timed_replay


@pytest.mark.slow
@pytest.mark.skipif(not DASK.exists(), reason="no .venv/bin/dask (distributed is in requirements.lock)")
def test_the_cluster_replay_equals_the_local_replay(mini_runs, tmp_path):
    cfg = yaml.safe_load((mini_runs["build"] / "A" / "rover.yaml").read_text())
    cfg["frames"]["mscam_optical"]["rpy_deg"][1] += 0.3
    rover = tmp_path / "recal.yaml"
    rover.write_text(yaml.safe_dump(cfg))
    archives = [mini_runs["root"] / "A", mini_runs["root"] / "B"]
    _, local = timed_replay(archives, tmp_path / "local", str(rover))
    with dask_cluster(1, tmp_path / "cluster") as address:
        _, remote = timed_replay(archives, tmp_path / "dask", str(rover), scheduler=address)
    assert sorted(remote) == ["A", "B"] and all(v["reran"][:1] == ["aim"] for v in remote.values())
    assert sum(len(v["commands"]) for v in remote.values()) >= 3
    assert differences(local, remote) == []
