"""Scale-out: a replay of station workspaces on a real Dask cluster against the local replay (issue 31, item 4).

Eight small stations (the mini scenario's terrain and 512-px navcams, on a ring looking inward, two targets
each; built once with the traverse simulator, cached under ``sample_data/build_scaleout``) get their cold days,
each on its own (no hand-off: eight independent sequences).  Then the eight workspaces are replayed after a
stereo recalibration (the right navcam's roll +0.02 deg in the rover config: every stage from stereo on re-runs
at every station, a real load):

- locally in this process (``replay(..., jobs=1)``): the reference sheets;
- on a Dask cluster of separate processes, a ``dask scheduler`` and one ``dask worker --nthreads 1`` per worker
  (spawned here, not an in-process LocalCluster): with one worker, then with two.

Printed: each replay's seconds, the speed-up of two workers over one (goal >= 1.7; measured in the same run,
back to back: on a shared machine compare the ratio, not the seconds), and whether each cluster replay's
sheets (commands and refusals of every station, as JSON) and re-run stages equal the local replay's.

    .venv/bin/python benchmarks/bench_scaleout.py [--stations N] [--rounds R] [--keep DIR]

``--rounds R`` alternates the one- and two-worker replays R times (the ratio of the medians is the figure).
Each worker is pinned to its own CPU (one core per one-thread worker; ``--no-pin``: not pinned, a lone worker's
day then also puts its stereo threads on the other core, which leaves a second worker less to gain).
"""

from __future__ import annotations

import argparse
import contextlib
import hashlib
import json
import math
import os
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import yaml

REPO = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(REPO))

DATA = REPO / "tests" / "data"
DASK = REPO / ".venv" / "bin" / "dask"


# --------------------------------------------------------------------------------------------------- the cluster
@contextlib.contextmanager
def dask_cluster(n_workers: int, folder: Path, timeout_s: float = 120.0, pin: bool = False):
    """A ``dask scheduler`` and ``n_workers`` ``dask worker --nthreads 1`` processes (each in its own process
    group, logs in ``folder``), on the loopback; yields the scheduler's address; stops exactly those processes.
    ``pin``: worker k (its nanny and the worker process it starts) on CPU k of this process's CPUs (modulo their
    number): one core per one-thread worker, as on a cluster; the day's own threads (two for the stereo pairs
    where two CPUs are there) then share that core."""
    from dask.distributed import Client

    if not DASK.exists():
        raise SystemExit(f"{DASK} missing: distributed is in requirements.lock (make the venv: make test)")
    folder.mkdir(parents=True, exist_ok=True)
    sched_file = folder / "scheduler.json"
    sched_file.unlink(missing_ok=True)
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(REPO)] + ([os.environ["PYTHONPATH"]]
                                                                       if os.environ.get("PYTHONPATH") else []))}
    procs: list[subprocess.Popen] = []

    cpus = sorted(os.sched_getaffinity(0))
    pin = pin and shutil.which("taskset") is not None

    def start(args: list[str], log: str, cpu: int | None = None) -> subprocess.Popen:
        with open(folder / log, "wb") as f:
            pinned = [] if cpu is None else ["taskset", "-c", str(cpu)]  # util-linux; inherited by the worker
            p = subprocess.Popen([*pinned, str(DASK), *args], stdout=f, stderr=subprocess.STDOUT, env=env,
                                 cwd=str(REPO), start_new_session=True)
        procs.append(p)
        return p

    try:
        sched = start(["scheduler", "--host", "127.0.0.1", "--port", "0", "--no-dashboard",
                       "--scheduler-file", str(sched_file)], "scheduler.log")
        t0 = time.monotonic()
        while not sched_file.exists() or not sched_file.read_text().strip():
            if sched.poll() is not None or time.monotonic() - t0 > timeout_s:
                raise RuntimeError(f"dask scheduler did not start: {(folder / 'scheduler.log').read_text()[-2000:]}")
            time.sleep(0.1)
        address = json.loads(sched_file.read_text())["address"]
        for k in range(n_workers):
            start(["worker", address, "--nthreads", "1", "--nworkers", "1", "--no-dashboard", "--memory-limit", "0",
                   "--name", f"w{k}", "--local-directory", str(folder / f"w{k}")], f"worker{k}.log",
                  cpus[k % len(cpus)] if pin else None)
        with Client(address, timeout=timeout_s) as c:
            c.wait_for_workers(n_workers, timeout=timeout_s)
        yield address
    finally:
        for p in reversed(procs):  # only the processes started here, each by its own group
            with contextlib.suppress(ProcessLookupError):
                os.killpg(p.pid, signal.SIGTERM)
        for p in reversed(procs):
            try:
                p.wait(20)
            except subprocess.TimeoutExpired:
                with contextlib.suppress(ProcessLookupError):
                    os.killpg(p.pid, signal.SIGKILL)
                p.wait()


# ---------------------------------------------------------------------------------------------------- stations
def ring_scenario(n: int) -> dict:
    """``n`` stations on a ring of radius 5 m around the mini terrain's centre, each heading 20 deg off the
    centre, three pairs (40, 0, -40 deg yaw), a rock and a soil target each."""
    base = yaml.safe_load((DATA / "mini_scenario.yaml").read_text())
    stations, targets = [], []
    for k in range(n):
        a = 2 * math.pi * k / n
        sid = f"S{k}"
        stations.append({"id": sid, "sol": 10 + k, "ned_m": [round(5 * math.cos(a), 3), round(5 * math.sin(a), 3)],
                         "heading_deg": round((math.degrees(a) + 180 + 20) % 360, 3), "sun_azimuth_deg": 120.0,
                         "sun_elevation_deg": 40.0, "pan_yaw_deg": [40.0, 0.0, -40.0]})
        targets += [{"id": f"rock_{sid}", "station": sid, "kind": "rock", "range_m": 2.6, "bearing_deg": -15.0,
                     "size_m": 0.3, "allowed_range_m": [1.5, 6.0]},
                    {"id": f"soil_{sid}", "station": sid, "kind": "soil", "range_m": 3.4, "bearing_deg": 20.0,
                     "size_m": 0.25, "allowed_range_m": [1.5, 6.0]}]
    return {"seed": 31, "rover_config": str(DATA / "mini_rover.yaml"), "site_frame": "site_ring",
            "terrain": base["terrain"], "stations": stations, "targets": targets}


def build_ring(n: int, log=print) -> list[Path]:
    """The ring's station archives (each carrying the mini rover config), cached by scenario and code."""
    from pipeline.run.codehash import code_key, module_closure
    from pipeline.tools.simulator.traverse import TraverseScenario, build_traverse
    from tests.conftest import cached_build, carry_rover

    raw = ring_scenario(n)
    ids = [s["id"] for s in raw["stations"]]
    key = hashlib.sha256(json.dumps(raw, sort_keys=True).encode() + (DATA / "mini_rover.yaml").read_bytes()
                         + code_key(module_closure("pipeline.tools.simulator.traverse")).encode()).hexdigest()

    def build(dest: Path) -> Path:
        t0 = time.perf_counter()
        build_traverse(TraverseScenario.model_validate(raw), dest)
        log(f"built {n} ring stations ({time.perf_counter() - t0:.1f} s)")
        return carry_rover(dest, ids)

    root = cached_build(f"build_scaleout_{n}", key, build)
    return [root / sid for sid in ids]


def _cold_day(archive: str, ws: str) -> float:
    from pipeline.app.day import make_request, run_day
    from tests.conftest import MINI_SETTINGS

    t0 = time.perf_counter()
    run_day(make_request(Path(archive), settings_file=MINI_SETTINGS), Path(ws))
    return time.perf_counter() - t0


def cold_days(archives: list[Path], root: Path, jobs: int = 2) -> list[Path]:
    """Each station's day on its own (no previous station), ``jobs`` at a time; the workspaces."""
    from concurrent.futures import ProcessPoolExecutor

    wss = [root / a.name for a in archives]
    with ProcessPoolExecutor(jobs) as ex:
        list(ex.map(_cold_day, [str(a) for a in archives], [str(w) for w in wss]))
    return wss


def stereo_recalibration(rover_file: Path, out: Path, d_roll_deg: float = 0.02) -> Path:
    """The rover config with the right navcam rolled by ``d_roll_deg``: a stereo calibration change."""
    cfg = yaml.safe_load(rover_file.read_text())
    cfg["frames"]["navcam_right_optical"]["rpy_deg"][0] += d_roll_deg
    out.write_text(yaml.safe_dump(cfg, sort_keys=False))
    return out


# ---------------------------------------------------------------------------------------------------- replays
def sheets_of(results: list[dict]) -> dict[str, dict]:
    """Per replayed station: its sheet's commands and refusals (as JSON) and the stages that re-ran."""
    out = {}
    for r in results:
        sheet = json.loads((Path(r["workspace"]) / "sheet.json").read_text())
        out[Path(r["workspace"]).name] = {"commands": sheet["commands"], "refused": sheet["refused"],
                                          "reran": r["reran"]}
    return out


def timed_replay(archives: list[Path], out: Path, rover: str, scheduler: str | None = None) -> tuple[float, dict]:
    from pipeline.app.replay import replay

    t0 = time.perf_counter()
    res = replay(archives, out, rover=rover, jobs=1, scheduler=scheduler)
    return time.perf_counter() - t0, sheets_of(res)


def differences(a: dict[str, dict], b: dict[str, dict]) -> list[str]:
    """The stations (and parts) whose replayed sheets differ between two replays."""
    out = [f"{k}: only in one" for k in sorted(set(a) ^ set(b))]
    for k in sorted(set(a) & set(b)):
        out += [f"{k}: {part}" for part in ("commands", "refused", "reran") if a[k][part] != b[k][part]]
    return out


def main(n_stations: int = 8, rounds: int = 1, keep: Path | None = None, pin: bool = True, log=print) -> dict:
    import statistics

    ctx = tempfile.TemporaryDirectory(prefix="bench_scaleout-") if keep is None else contextlib.nullcontext(str(keep))
    with ctx as td:
        tmp = Path(td)
        archives = build_ring(n_stations, log)
        t0 = time.perf_counter()
        wss = cold_days(archives, tmp / "ws")
        log(f"{len(wss)} cold days ({time.perf_counter() - t0:.1f} s, two at a time)")
        rover = str(stereo_recalibration(archives[0] / "rover.yaml", tmp / "recal.yaml"))
        t_local, local = timed_replay(wss, tmp / "replay_local", rover)
        log(f"local replay: {t_local:.1f} s")
        secs: dict[int, list[float]] = {1: [], 2: []}
        diffs: dict[int, list[str]] = {1: [], 2: []}
        for k in range(rounds):
            for n in (1, 2):
                with dask_cluster(n, tmp / f"cluster{n}_{k}", pin=pin) as addr:
                    t, sheets = timed_replay(wss, tmp / f"replay_dask{n}_{k}", rover, scheduler=addr)
                secs[n].append(t)
                diffs[n] += differences(local, sheets)
                log(f"Dask replay, {n} worker(s): {t:.1f} s")
    reran = sorted({tuple(v["reran"]) for v in local.values()})
    t1, t2 = statistics.median(secs[1]), statistics.median(secs[2])
    n_cmd = sum(len(v["commands"]) for v in local.values())
    print(f"replay of {len(wss)} station workspaces after a stereo recalibration (re-ran per station: "
          f"{', '.join('/'.join(r) for r in reran)}; {n_cmd} commands):")
    print(f"  local, in this process: {t_local:.1f} s")
    print(f"  Dask cluster (dask scheduler + dask worker --nthreads 1 processes, "
          f"{'each worker pinned to its own CPU' if pin else 'workers not pinned'}), 1 worker: {t1:.1f} s; 2 workers: "
          f"{t2:.1f} s; speed-up {t1 / t2:.2f} (goal >= 1.7; same run"
          + (f", median of {rounds} alternating rounds: 1 worker {secs[1]}, 2 workers {secs[2]}" if rounds > 1 else "")
          + ")")
    for n in (1, 2):
        print(f"  {n}-worker cluster sheets == local replay's: {not diffs[n]}"
              + (f" (differ: {', '.join(diffs[n][:6])})" if diffs[n] else ""))
    return {"local_s": t_local, "dask1_s": t1, "dask2_s": t2, "speedup": t1 / t2,
            "same_sheets": not diffs[1] and not diffs[2]}


if __name__ == "__main__":
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--stations", type=int, default=8)
    ap.add_argument("--rounds", type=int, default=1)
    ap.add_argument("--keep", type=Path, help="work in this folder and keep it (default: a temporary one)")
    ap.add_argument("--no-pin", action="store_true", help="leave the workers on every CPU (default: worker k on CPU k)")
    a = ap.parse_args()
    main(a.stations, a.rounds, a.keep, pin=not a.no_pin)
