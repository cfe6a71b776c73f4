"""The embedded sample data: built from ``sample_data/scenario.yaml`` on first use, then cached.

The cache (``sample_data/build/``) is valid while its manifest's hash of the
scenario file and of the simulator's source matches; otherwise it is rebuilt.
A build writes into a temporary folder and renames it into place, so an
interrupted build never leaves a half-built sample that counts as done.
"""

from __future__ import annotations

import hashlib
import json
import os
import shutil
import tempfile
from pathlib import Path

from pipeline.atomic import atomic_write_text

REPO = Path(__file__).resolve().parents[2]
SAMPLE_DIR = REPO / "sample_data"
SCENARIO = SAMPLE_DIR / "scenario.yaml"
BUILD = SAMPLE_DIR / "build"
_SOURCES = ["terrain.py", "scene.py", "render.py", "placement.py", "scenario.py", "sample.py"]


def fingerprint(scenario: Path = SCENARIO) -> str:
    h = hashlib.sha256(scenario.read_bytes())
    here = Path(__file__).parent
    for f in _SOURCES:
        h.update((here / f).read_bytes())
    h.update((REPO / "pipeline" / "camera.py").read_bytes())
    h.update((REPO / "configs" / "rovers" / "zhurong-nominal.yaml").read_bytes())
    return h.hexdigest()


def sample_status(build: Path = BUILD, scenario: Path = SCENARIO) -> tuple[bool, str]:
    m = build / "manifest.json"
    if not m.exists():
        return False, "not built"
    try:
        data = json.loads(m.read_text())
    except json.JSONDecodeError:
        return False, "manifest unreadable"
    if data.get("fingerprint") != fingerprint(scenario):
        return False, "scenario or simulator changed since the build"
    return True, "fresh"


def ensure_sample(build: Path = BUILD, scenario: Path = SCENARIO, force: bool = False, log=print) -> Path:
    """Return the build folder holding stations ``A`` and ``B``, building it if missing or stale."""
    import fcntl

    from .scenario import Builder, Scenario

    ok, why = sample_status(build, scenario)
    if ok and not force:
        return build
    build.parent.mkdir(parents=True, exist_ok=True)
    with open(build.parent / ".build.lock", "w") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)  # one builder at a time; the others wait, then find it fresh
        ok, why = sample_status(build, scenario)
        if ok and not force:
            return build
        return _build(build, scenario, why, log, Builder, Scenario)


def _build(build: Path, scenario: Path, why: str, log, Builder, Scenario) -> Path:
    log(f"building the sample stations ({why}) ...")
    tmp = Path(tempfile.mkdtemp(prefix=".build-", dir=build.parent))
    try:
        stats = Builder(Scenario.load(scenario), log=log).build(tmp)
        atomic_write_text(tmp / "manifest.json", json.dumps({
            "fingerprint": fingerprint(scenario), "seconds": round(stats["seconds"], 1),
            "render_s_median": sorted(stats["render_s"])[len(stats["render_s"]) // 2]}, indent=2))
        old = None
        if build.exists():
            old = build.with_name(f".old-{os.getpid()}")
            os.replace(build, old)
        os.replace(tmp, build)
        if old is not None:
            shutil.rmtree(old, ignore_errors=True)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    log(f"sample stations built in {stats['seconds']:.0f} s: {build}")
    return build
