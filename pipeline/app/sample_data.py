"""``mastaim sample``: the embedded sample stations A and B (``sample_data/build``), built from
``sample_data/scenario.yaml`` when missing or stale (or when forced).

``MASTAIM_SAMPLE=mini`` makes the same folder hold the tests' mini stations instead
(``tests/data/mini_scenario.yaml`` on ``tests/data/mini_rover.yaml``: 16 x 16 m of terrain, 512-px
navcams, seconds per day), so that every command of the README's guided day runs as written in a
few seconds (``tests/test_readme.py`` runs them so).  The build's manifest says which sample it holds:
asking for the other one rebuilds it.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path

#: the environment variable that picks the sample ``mastaim sample`` builds
SAMPLE_ENV = "MASTAIM_SAMPLE"
KINDS = {"full": "sample_data/scenario.yaml", "mini": "tests/data/mini_scenario.yaml"}


@dataclass
class SampleState:
    build: Path
    rebuilt: bool
    reason: str  # why it was (re)built, or that it was fresh
    kind: str = "full"

    def as_dict(self) -> dict:
        return {"build": str(self.build), "stations": {s: str(self.build / s) for s in ("A", "B")},
                "sample": self.kind, "rebuilt": self.rebuilt, "reason": self.reason}


def sample_kind() -> str:
    """``full`` (the default) or ``mini``, from ``MASTAIM_SAMPLE``; anything else is bad input (exit 2)."""
    from pipeline.errors import BadInput

    v = os.environ.get(SAMPLE_ENV, "").strip() or "full"
    if v not in KINDS:
        raise BadInput(f"{v!r} is not a sample: expected one of {', '.join(f'{k} ({f})' for k, f in KINDS.items())}",
                       field=f"environment variable {SAMPLE_ENV}")
    return v


def sample(force: bool = False, log=lambda m: None, kind: str | None = None) -> SampleState:
    from pipeline.tools.simulator.sample import BUILD, ensure_sample, sample_status

    kind = kind or sample_kind()
    if kind == "mini":
        return _mini(BUILD, force, log)
    ok, why = sample_status()
    if ok and not force:
        return SampleState(BUILD, False, "fresh")
    if _held_kind(BUILD) == "mini":
        why = "the mini sample was built there"
    ensure_sample(force=force, log=log)
    return SampleState(BUILD, True, "forced" if ok else why)


# ------------------------------------------------------------------------------------------- the mini sample
def _mini_files() -> tuple[Path, Path, Path]:
    from pipeline.tools.simulator.sample import REPO

    data = REPO / "tests" / "data"
    return data / "mini_scenario.yaml", data / "mini_rover.yaml", data / "mini_settings.yaml"


def mini_fingerprint() -> str:
    """The mini stations' key: the scenario's (its file, the simulator's code), the rover config's and the
    settings' bytes."""
    import hashlib

    from pipeline.tools.simulator.sample import fingerprint

    scenario, rover, settings = _mini_files()
    h = hashlib.sha256(fingerprint(scenario).encode())
    h.update(rover.read_bytes())
    h.update(settings.read_bytes())
    return h.hexdigest()


def build_mini(dest: Path) -> Path:
    """The mini scenario's stations A and B into ``dest``; each archive carries the mini rover config as
    ``rover.yaml`` (``station.yaml`` names it: the rule a user's own rover follows) and the settings that fit
    its 512-px navcams as ``settings.yaml`` (the day reads a station's own settings unless ``--settings``)."""
    import shutil

    import yaml

    from pipeline.files.strict_io import read_data
    from pipeline.tools.simulator.scenario import Builder, Scenario

    scenario, rover, settings = _mini_files()
    raw = read_data(scenario)[0]
    raw["rover_config"] = str(rover)
    Builder(Scenario.model_validate(raw), log=lambda m: None).build(dest)
    for sid in ("A", "B"):
        shutil.copy(rover, dest / sid / "rover.yaml")
        shutil.copy(settings, dest / sid / "settings.yaml")
        st = read_data(dest / sid / "station.yaml")[0]
        st["rover_config"] = "rover.yaml"
        (dest / sid / "station.yaml").write_text(yaml.safe_dump(st, sort_keys=False))
    return dest


def _held_kind(build: Path) -> str | None:
    from pipeline.errors import MastaimError
    from pipeline.files.strict_io import read_data

    try:
        return read_data(build / "manifest.json")[0].get("sample", "full")
    except (OSError, ValueError, AttributeError, MastaimError):
        return None


def _mini(build: Path, force: bool, log) -> SampleState:
    """The mini stations in ``build``, rebuilt when its manifest holds another key (or when forced); one
    builder at a time (the full sample's lock), written beside and renamed into place."""
    import fcntl
    import time

    from pipeline.errors import MastaimError
    from pipeline.files.strict_io import read_data
    from pipeline.tools.simulator.sample import build_beside

    def fresh() -> tuple[bool, str]:
        try:
            m = read_data(build / "manifest.json")[0]
        except (OSError, ValueError, MastaimError):
            return False, "not built"
        if not isinstance(m, dict) or m.get("sample") != "mini":
            return False, "the full sample was built there"
        if m.get("fingerprint") != key:
            return False, "scenario or simulator changed since the build"
        return True, "fresh"

    key = mini_fingerprint()
    build.parent.mkdir(parents=True, exist_ok=True)
    with open(build.parent / f".{build.name}.lock", "w") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)
        ok, why = fresh()
        if ok and not force:
            return SampleState(build, False, "fresh", "mini")
        log(f"building the mini sample, {KINDS['mini']} ({'forced' if ok else why}) ...")
        t0 = time.perf_counter()

        def make(tmp: Path) -> dict:
            build_mini(tmp)
            return {"sample": "mini", "fingerprint": key, "seconds": round(time.perf_counter() - t0, 1)}

        build_beside(build, make)
    log(f"mini sample built in {time.perf_counter() - t0:.0f} s: {build}")
    return SampleState(build, True, "forced" if ok else why, "mini")
