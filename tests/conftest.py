"""Shared fixtures: the nominal rover, and a writer for hand-made rover configs."""

from __future__ import annotations

import copy
from pathlib import Path

import pytest
import yaml

from pipeline.rover_model import RoverModel

REPO = Path(__file__).resolve().parent.parent
NOMINAL = REPO / "configs" / "rovers" / "zhurong-nominal.yaml"

#: A hand-checkable rover: no misalignment, round offsets (see test_kinematics.py).
SIMPLE = {
    "name": "simple",
    "frames": {
        "mast_base": {"parent": "rover", "xyz_m": [0.5, 0.0, 1.0]},
        "mast_deploy": {"parent": "mast_base", "rpy_deg": [0, -90, 0], "joint": {"axis": [0, 1, 0], "fixed_deg": 90.0}},
        "mast_yaw": {"parent": "mast_deploy", "xyz_m": [1.0, 0.0, 0.0],
                     "joint": {"name": "yaw", "axis": [1, 0, 0], "limits_deg": [-175, 175]}},
        "mast_pitch": {"parent": "mast_yaw", "xyz_m": [0.2, 0.0, 0.1],
                       "joint": {"name": "pitch", "axis": [0, 1, 0], "limits_deg": [-80, 80]}},
        "mscam": {"parent": "mast_pitch", "xyz_m": [0.0, 0.1, 0.3]},
        "mscam_optical": {"parent": "mscam", "rpy_deg": [0, 0, 90]},
    },
    "cameras": {
        "mscam": {"frame": "mscam_optical", "width_px": 2048, "height_px": 2048, "fx_px": 4818, "fy_px": 4818,
                  "cx_px": 1023.5, "cy_px": 1023.5, "bit_depth": 10,
                  "roi": {"window_px": 256, "block_windows": [2, 3]}, "min_range_m": 1.5},
    },
}


@pytest.fixture(scope="session")
def model() -> RoverModel:
    return RoverModel.load("zhurong-nominal")


@pytest.fixture
def write_rover(tmp_path):
    """Write a rover dict (default: a deep copy of SIMPLE, modified by ``edit``) and return its path."""

    def _write(cfg: dict | None = None, edit=None, name: str = "rover.yaml") -> Path:
        c = copy.deepcopy(cfg if cfg is not None else SIMPLE)
        if edit:
            edit(c)
        p = tmp_path / name
        p.write_text(yaml.safe_dump(c, sort_keys=False))
        return p

    return _write


def nominal_dict() -> dict:
    return yaml.safe_load(NOMINAL.read_text())


@pytest.fixture(scope="session")
def sample_build() -> Path:
    """The embedded sample stations (built once, cached under sample_data/build)."""
    from stages.simulator.sample import ensure_sample

    return ensure_sample(log=lambda m: None)


@pytest.fixture(scope="session")
def sample_runs(sample_build, tmp_path_factory):
    """Daily runs of sample stations A then B (with hand-off), shared by all test workers."""
    import fcntl

    from pipeline.command_sheet import write_sheet
    from stages.flows.daily import daily_run

    root = tmp_path_factory.getbasetemp().parent / "sample_runs"
    root.mkdir(parents=True, exist_ok=True)
    with open(root / ".lock", "w") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)
        ra = daily_run(sample_build / "A", root / "A")
        if ra["sheet"] is not None:
            write_sheet(ra["sheet"], root / "A" / "sheet.json")
        rb = daily_run(sample_build / "B", root / "B", previous_ws=root / "A")
        if rb["sheet"] is not None:
            write_sheet(rb["sheet"], root / "B" / "sheet.json")
    return {"A": ra, "B": rb, "root": root, "build": sample_build}
