"""Shared fixtures: the nominal rover, and a writer for hand-made rover configs."""

from __future__ import annotations

import copy
from pathlib import Path

import pytest
import yaml

from pipeline.rover.model import RoverModel
from pipeline.run.memory import keep_freed_memory

keep_freed_memory()  # as the CLI's main does (pipeline/run/memory.py): the suite's large arrays reuse freed memory

REPO = Path(__file__).resolve().parent.parent
#: ``../shared`` beside the checkout (real rover labels in ``real/``); tests that need it skip without it.
SHARED = REPO.parent / "shared"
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
    from pipeline.tools.simulator.sample import ensure_sample

    return ensure_sample(log=lambda m: None)


@pytest.fixture(scope="session")
def sample_runs(sample_build, tmp_path_factory):
    """Daily runs of sample stations A then B (with hand-off), shared by all test workers."""
    import fcntl

    from pipeline.app.day import make_request, run_day

    root = tmp_path_factory.getbasetemp().parent / f"sample_runs-{_repo_tag()}"
    root.mkdir(parents=True, exist_ok=True)
    with open(root / ".lock", "w") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)
        ra, rb = _once_per_session(root, lambda: (
            run_day(make_request(sample_build / "A"), root / "A"),
            run_day(make_request(sample_build / "B", previous=root / "A"), root / "B")))
    return {"A": ra, "B": rb, "root": root, "build": sample_build}


def _once_per_session(root: Path, run):
    """The runs of a shared fixture, made by the first test worker of this pytest session; the other workers
    load them (a second run_day, even with every stage fresh, would rewrite the run log and the sheet while
    another worker's test compares the reference workspace byte for byte)."""
    import os
    import pickle

    uid = os.environ.get("PYTEST_XDIST_TESTRUNUID")
    marker, saved = root / ".session", root / ".results.pkl"
    if uid and marker.exists() and marker.read_text() == uid and saved.exists():
        return pickle.loads(saved.read_bytes())
    res = run()
    if uid:
        saved.write_bytes(pickle.dumps(res))
        marker.write_text(uid)
    return res


def _repo_tag() -> str:
    """Runs shared by the test workers of one checkout (and kept between sessions: the keys decide reuse)."""
    import hashlib

    return hashlib.sha256(str(REPO).encode()).hexdigest()[:10]


# ---------------------------------------------------------------------------------------- the mini scenario
DATA = REPO / "tests" / "data"
MINI_SETTINGS = DATA / "mini_settings.yaml"


def _mini_fingerprint() -> str:
    import hashlib

    from pipeline.tools.simulator.sample import fingerprint

    h = hashlib.sha256(fingerprint(DATA / "mini_scenario.yaml").encode())
    h.update((DATA / "mini_rover.yaml").read_bytes())
    return h.hexdigest()


def build_mini(dest: Path) -> Path:
    """Build the mini scenario (two small stations) into ``dest``; each station carries its rover config."""
    from pipeline.tools.simulator.scenario import Builder, Scenario

    raw = yaml.safe_load((DATA / "mini_scenario.yaml").read_text())
    raw["rover_config"] = str(DATA / "mini_rover.yaml")
    Builder(Scenario.model_validate(raw), log=lambda m: None).build(dest)
    return carry_rover(dest, ("A", "B"))


def carry_rover(dest: Path, ids, rover: Path = DATA / "mini_rover.yaml") -> Path:
    """Each station archive ``dest/ID`` carries its rover config as ``rover.yaml`` (station.yaml names it): the
    archive rule a user's own rover follows."""
    import shutil

    for sid in ids:
        shutil.copy(rover, dest / sid / "rover.yaml")
        st = yaml.safe_load((dest / sid / "station.yaml").read_text())
        st["rover_config"] = "rover.yaml"
        (dest / sid / "station.yaml").write_text(yaml.safe_dump(st, sort_keys=False))
    return dest


@pytest.fixture(scope="session")
def mini_build() -> Path:
    """The mini stations A and B (built once, cached under sample_data/build_mini)."""
    return cached_build("build_mini", _mini_fingerprint(), build_mini)


def cached_build(name: str, fingerprint: str, build) -> Path:
    """``sample_data/NAME`` built by ``build(folder)`` once per ``fingerprint`` (a manifest beside it), under a
    file lock so that test workers build it once; a new build replaces the old folder atomically."""
    import fcntl
    import json
    import os
    import shutil
    import tempfile

    cache = REPO / "sample_data" / name
    cache.parent.mkdir(parents=True, exist_ok=True)
    with open(cache.parent / f".{name}.lock", "w") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)
        m = cache / "manifest.json"
        if m.exists() and json.loads(m.read_text()).get("fingerprint") == fingerprint:
            return cache
        tmp = Path(tempfile.mkdtemp(prefix=f".{name}-", dir=cache.parent))
        build(tmp)
        (tmp / "manifest.json").write_text(json.dumps({"fingerprint": fingerprint}))
        if cache.exists():
            shutil.rmtree(cache)
        os.replace(tmp, cache)
    return cache


@pytest.fixture(scope="session")
def mini_runs(mini_build, tmp_path_factory):
    """Reference daily runs of the mini stations A then B, shared by all test workers (do not modify them)."""
    import fcntl

    from pipeline.app.day import make_request, run_day

    root = tmp_path_factory.getbasetemp().parent / f"mini_runs-{_repo_tag()}"
    root.mkdir(parents=True, exist_ok=True)
    with open(root / ".lock", "w") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)
        ra, rb = _once_per_session(root, lambda: (
            run_day(make_request(mini_build / "A", settings_file=MINI_SETTINGS), root / "A"),
            run_day(make_request(mini_build / "B", settings_file=MINI_SETTINGS, previous=root / "A"), root / "B")))
    return {"A": ra, "B": rb, "root": root, "build": mini_build}
