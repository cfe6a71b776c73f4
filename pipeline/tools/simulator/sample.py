"""Embedded synthetic scenes: each scenario file under ``sample_data/`` is built on first use, then cached.

``sample_data/scenario.yaml`` is *the sample* (stations A and B, cached in
``sample_data/build/``); any other ``sample_data/NAME.yaml`` is the scene NAME,
cached in ``sample_data/build_NAME/`` (``ensure_scene("dunes")``).  A cache is
valid while its manifest's hash of the scenario file, the rover config it names
and the simulator's source matches; otherwise it is rebuilt.  A build writes
into a temporary folder and renames it into place, so an interrupted build
never leaves a half-built scene that counts as done; concurrent callers wait
on a per-scene lock and then find it fresh.
"""

from __future__ import annotations

import hashlib
import json
import os
import shutil
import tempfile
from pathlib import Path

from pipeline.files.atomic import atomic_write_text
from pipeline.run.memory import keep_freed_memory

REPO = Path(__file__).resolve().parents[3]
SAMPLE_DIR = REPO / "sample_data"
SCENARIO = SAMPLE_DIR / "scenario.yaml"
BUILD = SAMPLE_DIR / "build"
# the sample is built by the scenario module: its code and every project module it imports key the build
_BUILDER = "pipeline.tools.simulator.scenario"


def scene_paths(name: str) -> tuple[Path, Path]:
    """(scenario file, build folder) of a scene; ``"sample"`` is sample_data/scenario.yaml."""
    if name == "sample":
        return SCENARIO, BUILD
    return SAMPLE_DIR / f"{name}.yaml", SAMPLE_DIR / f"build_{name}"


def scene_names() -> list[str]:
    """Every scene under sample_data/: ``sample`` first, then the other scenario files."""
    return ["sample"] + sorted(p.stem for p in SAMPLE_DIR.glob("*.yaml") if p != SCENARIO)


def _rover_config_file(scenario: Path) -> Path:
    from pipeline.files.strict_io import read_data

    name = (read_data(scenario)[0] or {}).get("rover_config", "zhurong-nominal")
    return REPO / "configs" / "rovers" / f"{name}.yaml"


def fingerprint(scenario: Path = SCENARIO) -> str:
    from pipeline.run.codehash import code_key, module_closure

    h = hashlib.sha256(scenario.read_bytes())
    h.update(code_key(module_closure(_BUILDER) | module_closure(__name__)).encode())
    rc = _rover_config_file(scenario)
    if rc.exists():
        h.update(rc.read_bytes())
    return h.hexdigest()


def sample_status(build: Path = BUILD, scenario: Path = SCENARIO) -> tuple[bool, str]:
    m = build / "manifest.json"
    if not m.exists():
        return False, "not built"
    from pipeline.errors import BadInput
    from pipeline.files.strict_io import read_data

    try:
        data = read_data(m)[0]
    except BadInput:
        return False, "manifest unreadable"
    if not isinstance(data, dict):
        return False, "manifest unreadable"
    if data.get("fingerprint") != fingerprint(scenario):
        return False, "scenario or simulator changed since the build"
    return True, "fresh"


def ensure_scene(name: str, force: bool = False, log=print) -> Path:
    """The build folder of scene ``name`` (one folder per station inside), building it if missing or stale."""
    from pipeline.errors import BadInput

    scenario, build = scene_paths(name)
    if not scenario.exists():
        raise BadInput(f"no scenario {name!r} (have {', '.join(scene_names())})", file=str(scenario))
    return ensure_sample(build, scenario, force, log)


def ensure_sample(build: Path = BUILD, scenario: Path = SCENARIO, force: bool = False, log=print) -> Path:
    """Return the build folder of ``scenario`` (the sample: stations ``A`` and ``B``), building it if needed."""
    import fcntl

    from .scenario import Builder, Scenario

    ok, why = sample_status(build, scenario)
    if ok and not force:
        return build
    build.parent.mkdir(parents=True, exist_ok=True)
    with open(build.parent / f".{build.name}.lock", "w") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)  # one builder at a time; the others wait, then find it fresh
        ok, why = sample_status(build, scenario)
        if ok and not force:
            return build
        return _build(build, scenario, why, log, Builder, Scenario)


def build_beside(build: Path, make) -> dict:
    """``make(folder)`` builds into a new folder beside ``build`` and returns its manifest (a dict, written as
    ``manifest.json``); the folder then replaces ``build`` by renames (a reader sees the old build or the new,
    never half of one; a failed build leaves the old).  Returns the manifest."""
    tmp = Path(tempfile.mkdtemp(prefix=f".{build.name}-", dir=build.parent))
    try:
        manifest = make(tmp)
        atomic_write_text(tmp / "manifest.json", json.dumps(manifest, indent=2))
        old = None
        if build.exists():
            old = build.with_name(f".old-{build.name}-{os.getpid()}")
            os.replace(build, old)
        os.replace(tmp, build)
        if old is not None:
            shutil.rmtree(old, ignore_errors=True)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    return manifest


def _build(build: Path, scenario: Path, why: str, log, Builder, Scenario) -> Path:
    log(f"building {scenario.name} ({why}) ...")

    def make(tmp: Path) -> dict:
        stats = _build_stations(tmp, scenario, log, Builder, Scenario)
        return {"fingerprint": fingerprint(scenario), "seconds": round(stats["seconds"], 1),
                "render_s_median": sorted(stats["render_s"])[len(stats["render_s"]) // 2]}

    manifest = build_beside(build, make)
    log(f"{scenario.name} built in {manifest['seconds']:.0f} s: {build}")
    return build


def _build_one(out: str, scenario: str, station: str) -> dict:
    """One station of a scenario into ``out`` (a spawned process: it renders in-process, on its own core)."""
    os.environ["MASTAIM_RENDER_WORKERS"] = "1"
    from .scenario import Builder, Scenario

    return Builder(Scenario.load(Path(scenario)), log=lambda m: None).build(Path(out), only={station})


def _build_stations(out: Path, scenario: Path, log, Builder, Scenario) -> dict:
    """All stations of ``scenario`` into ``out``: with two idle CPUs, each station on its own process.

    A station comes out the same built alone (``Builder.build(only=...)`` takes the other stations'
    random draws too), so this is the joint build's bytes.  Each process renders its own station under
    one sun: the scene's cast-shadow map is computed once per station instead of once per render
    worker and sun, and no process waits for the other between stations.
    """
    import multiprocessing
    import time
    from concurrent.futures import ProcessPoolExecutor

    from pipeline.run.cpu import workers

    sc = Scenario.load(scenario)
    ids = [st.id for st in sc.stations]
    if len(ids) < 2 or workers("MASTAIM_RENDER_WORKERS") < 2:
        return Builder(sc, log=log).build(out)
    t0 = time.perf_counter()
    log(f"rendering stations {', '.join(ids)} side by side, one process each")
    with ProcessPoolExecutor(min(len(ids), 2), mp_context=multiprocessing.get_context("spawn"),
                             initializer=keep_freed_memory) as ex:
        futs = {sid: ex.submit(_build_one, str(out), str(scenario), sid) for sid in ids}
        parts = {}
        for sid, f in futs.items():
            parts[sid] = f.result()
            log(f"station {sid}: rendered ({time.perf_counter() - t0:.0f} s)")
    return {"seconds": time.perf_counter() - t0, "render_s": [x for p in parts.values() for x in p["render_s"]],
            "telemetry": {sid: parts[sid]["telemetry"][sid] for sid in ids}}
