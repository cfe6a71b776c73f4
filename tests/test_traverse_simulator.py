"""The traverse simulator's odometry drift (pipeline/tools/simulator/traverse.py apply_drift), on the yaml files of
the cached mini chain (no rendering): errors accumulate drive after drive, the slip follows the stated fraction, the
targets a station catalogues are re-picked through its drifting telemetry."""

from __future__ import annotations

import shutil

import numpy as np
import yaml

from pipeline.geometry.frames import (
    T_site_rover_from_pose,
    hpr_deg_from_T_site_rover,
    invert_T,
    transform_points,
)
from pipeline.tools.simulator.traverse import Drift, TraverseScenario, apply_drift
from tests.conftest import DATA
from tests.test_traverse_chain import chain_build  # noqa: F401  (the fixture: the mini chain's cached build)


def _T(p):
    return T_site_rover_from_pose(p["position_ned_m"], p["heading_deg"], p["pitch_deg"], p["roll_deg"])


def test_drift_accumulates_and_the_catalogue_follows_the_telemetry(chain_build, tmp_path):  # noqa: F811

    raw = yaml.safe_load((DATA / "mini_traverse.yaml").read_text())
    raw["rover_config"] = str(DATA / "mini_rover.yaml")
    raw["drift"] = Drift(slip_frac=0.05, slip_frac_per_deg=0.0, heading_drift_deg_per_m=0.5, heading_noise_deg=0.0,
                         position_sigma_frac=0.15).model_dump()
    raw["imu_attitude_error_deg"] = 0.0
    sc = TraverseScenario.model_validate(raw)
    src = chain_build
    for sid in "ABC":
        (tmp_path / sid / "truth").mkdir(parents=True)
        for f in ("station.yaml", "targets.yaml", "truth/pose.yaml", "truth/targets.yaml"):
            if (src / sid / f).exists():
                shutil.copy(src / sid / f, tmp_path / sid / f)
    tel = apply_drift(sc, tmp_path)
    truth = {s: _T(yaml.safe_load((tmp_path / s / "truth" / "pose.yaml").read_text())) for s in "ABC"}
    d_ab = np.linalg.norm(truth["B"][:2, 3] - truth["A"][:2, 3])
    d_bc = np.linalg.norm(truth["C"][:2, 3] - truth["B"][:2, 3])
    head = {s: tel[s]["heading_deg"] - hpr_deg_from_T_site_rover(truth[s])[1][0] for s in "ABC"}
    # hand: 0.5 deg per metre, accumulated
    assert abs(head["A"]) < 1e-3 and abs(head["B"] - 0.5 * d_ab) < 2e-3 and abs(head["C"] - 0.5 * (d_ab + d_bc)) < 2e-3
    # the first drive: 5 % over-counted along a direction turned by half its heading drift
    step = truth["B"][:2, 3] - truth["A"][:2, 3]
    a = np.deg2rad(0.25 * d_ab)
    want = truth["A"][:2, 3] + 1.05 * np.array([[np.cos(a), -np.sin(a)], [np.sin(a), np.cos(a)]]) @ step
    assert np.allclose(tel["B"]["position_ned_m"][:2], want, atol=2e-4)
    err = {s: np.linalg.norm(np.array(tel[s]["position_ned_m"][:2]) - truth[s][:2, 3]) for s in "BC"}
    assert 0 < err["B"] < err["C"]  # it accumulates
    assert tel["C"]["position_sigma_m"] == round(0.15 * d_bc, 3)  # each station states the sigma of its own drive
    on_disk = yaml.safe_load((tmp_path / "C" / "station.yaml").read_text())["rover_pose"]
    assert on_disk == tel["C"]
    # B's catalogue: its picks through its drifting telemetry
    t_true = {t["id"]: np.array(t["site_ned_m"]) for t in
              yaml.safe_load((tmp_path / "B" / "truth" / "targets.yaml").read_text())["targets"]}
    for e in yaml.safe_load((tmp_path / "B" / "targets.yaml").read_text())["targets"]:
        p = transform_points(_T(tel["B"]) @ invert_T(truth["B"]), t_true[e["id"]])
        assert np.allclose(e["site_ned_m"], p, atol=1e-4)
        assert np.linalg.norm(np.array(e["site_ned_m"]) - t_true[e["id"]]) > 0.05
