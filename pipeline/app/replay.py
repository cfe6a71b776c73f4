"""Replay archived workspaces by keys: only what the change touches is recomputed.

An archive (a workspace of an earlier run, read-only) is copied into
``OUT/<name>``: its committed stage folders by hard links (they are never
modified in place), its mutable files (catalogue, request, lock) by copy.
The day is then run again from the recorded request, with the new rover
config if one is given: every stage whose key is unchanged is reused, the
others re-run, and the new sheet is compared command by command with the
archived one.

A replayed sequence (A, then B whose previous station is A) keeps its order:
B's hand-off uses the *replayed* A, so a calibration change reaches B's
cross-station commands too.  Independent sequences run in parallel on a local
process pool, or on a Dask cluster.
"""

from __future__ import annotations

import os
import shutil
from functools import partial
from pathlib import Path

from pydantic import BaseModel

from pipeline.errors import BadInput
from pipeline.products.sheet import load_sheet
from pipeline.products.sheet_model import Sheet
from pipeline.products.terrain_warm import drop_warm, warm
from pipeline.run import idle

from .day import open_day, rebased_request, recorded_request, run_day


class ReplayResult(BaseModel):
    archive: str
    station: str
    workspace: str
    rover: str | None
    reran: list[str]
    reused: list[str]
    seconds: float
    rows: list[dict]


def diff_sheets(old: Sheet, new: Sheet) -> list[dict]:
    """Per target: angle changes (deg), window and predicted-pixel changes, refusals that appeared or went."""
    rows = []
    oc = {c.target_id: c for c in old.commands}
    nc = {c.target_id: c for c in new.commands}
    orf = {r.target_id: r for r in old.refused}
    nrf = {r.target_id: r for r in new.refused}
    for tid in sorted(set(oc) | set(nc) | set(orf) | set(nrf)):
        a, b = oc.get(tid), nc.get(tid)
        row = {"target_id": tid}
        if a and b:
            row.update(status="commanded", d_yaw_deg=b.mast.yaw_deg - a.mast.yaw_deg,
                       d_pitch_deg=b.mast.pitch_deg - a.mast.pitch_deg,
                       windows_changed=a.mscam.roi_windows != b.mscam.roi_windows,
                       d_predicted_px=[b.mscam.predicted_target_px[k] - a.mscam.predicted_target_px[k]
                                       for k in range(2)],
                       old=[a.mast.yaw_deg, a.mast.pitch_deg], new=[b.mast.yaw_deg, b.mast.pitch_deg])
        elif a and not b:
            row.update(status="now refused", reason=nrf[tid].reason if tid in nrf else "missing")
        elif b and not a:
            row.update(status="now commanded", new=[b.mast.yaw_deg, b.mast.pitch_deg])
        else:
            row.update(status="refused in both", reason=nrf[tid].check if tid in nrf else "")
        rows.append(row)
    return rows


def copy_archive(archive: Path, dest: Path) -> None:
    """Committed stage folders by hard link (copy if linking fails), everything else by copy; no partials."""
    if dest.exists():
        shutil.rmtree(dest)
    dest.mkdir(parents=True)
    for item in archive.iterdir():
        if item.name == "stages":
            for st in item.iterdir():
                if st.name.startswith(".") or not (st / "manifest.json").is_file():
                    continue  # a stage folder being written when the archive was made: never reused
                shutil.copytree(st, dest / "stages" / st.name, copy_function=_link_or_copy)
        elif item.name == ".lock":
            continue
        elif item.is_dir():
            shutil.copytree(item, dest / item.name)
        else:
            shutil.copy2(item, dest / item.name)


def _link_or_copy(src, dst):
    try:
        os.link(src, dst)
    except OSError:
        shutil.copy2(src, dst)


def replay_one(archive: str, out_root: str, rover: str | None = None, previous_map: dict[str, str] | None = None,
               traverse: str | None = None) -> dict:
    """Replay one archive into ``out_root/<name>``; returns the ReplayResult as a dict (picklable for pools).
    ``traverse``: the traverse folder a day recorded with one is posed from (None: as recorded)."""
    import time

    arch = Path(archive).resolve()
    if not arch.is_dir():
        raise BadInput("no such workspace folder" if not arch.exists() else "is a file; an archived run is a folder",
                       file=str(arch), field="ARCHIVES")
    if not (arch / "sheet.json").is_file():
        raise BadInput("not an archived run: request.json and sheet.json are needed", file=str(arch), field="ARCHIVES")
    req = recorded_request(arch, "ARCHIVES")
    old = load_sheet(arch / "sheet.json")
    ws = Path(out_root).resolve() / arch.name
    if ws == arch or arch in ws.parents:
        raise BadInput("the replay folder is inside the archive; archives are read-only", field="--out")
    previous = req.previous
    if previous is not None and previous_map and str(previous) in previous_map:
        previous = Path(previous_map[str(previous)])
    changes = {"traverse": Path(traverse)} if traverse is not None and req.traverse is not None else {}
    new_req = rebased_request(req, rover=rover or req.rover, previous=previous, **changes)
    open_day(new_req, ws)  # every input validated before the copy: a bad archive writes nothing
    copy_archive(arch, ws)
    t0 = time.perf_counter()
    res = run_day(new_req, ws)
    stages = res.run_log["stages"]
    return ReplayResult(archive=str(arch), station=res.station, workspace=str(ws), rover=new_req.rover,
                        reran=[s["stage"] for s in stages if s["status"] == "ran"],
                        reused=[s["stage"] for s in stages if s["status"] == "fresh"],
                        seconds=round(time.perf_counter() - t0, 3), rows=diff_sheets(old, res.sheet)).model_dump()


def _chains(archives: list[Path]) -> list[list[Path]]:
    """Archives ordered so that a station comes after the previous station it hands over from."""
    by_path = {str(Path(a).resolve()): Path(a).resolve() for a in archives}
    prev = {}
    for key, a in by_path.items():
        p = recorded_request(a, "ARCHIVES").previous
        prev[key] = str(p) if p is not None and str(p) in by_path else None
    chains, placed = [], set()
    for key in by_path:
        if prev[key] is not None:
            continue
        chain, cur = [], key
        while cur is not None:
            chain.append(by_path[cur])
            placed.add(cur)
            cur = next((k for k, v in prev.items() if v == cur and k not in placed), None)
        chains.append(chain)
    for key in by_path:  # cycles cannot arise from real runs; keep anything left in its own chain
        if key not in placed:
            chains.append([by_path[key]])
    return chains


def _replay_chain(chain: list[str], out_root: str, rover: str | None,
                  traverses: dict[str, str] | None = None) -> list[dict]:
    """The archives of one chain in order.  While a station's report waits on its drawing processes (when it
    has two: :func:`stages.sheet.report.report_workers`), the next station's terrain is loaded and its
    ray-casting scene built (:mod:`pipeline.run.idle`, :mod:`pipeline.products.terrain_warm`): from the archive, whose dem
    outputs the replay's copy shares byte for byte unless its dem stage re-runs (then it is not taken)."""
    mapping: dict[str, str] = {}
    out = []
    try:
        for k, a in enumerate(chain):
            if k + 1 < len(chain):
                idle.when_idle(partial(warm, chain[k + 1]))
            try:
                r = replay_one(a, out_root, rover, mapping, (traverses or {}).get(a))
            finally:
                idle.clear()
            mapping[str(Path(a).resolve())] = r["workspace"]
            out.append(r)
    finally:
        drop_warm()  # nothing stays held after the chain
    return out


def replay(archives: list[Path], out_root: Path, rover: str | None = None, jobs: int = 2,
           scheduler: str | None = None) -> list[dict]:
    """Replay every archive (sequences in order, independent ones in parallel); results in input order."""
    chains = [[str(a) for a in c] for c in _chains(archives)]
    args = [(c, str(out_root), rover) for c in chains]
    if scheduler:
        from dask.distributed import Client

        with Client(scheduler) as client:
            results = client.gather([client.submit(_replay_chain, *a, pure=False) for a in args])
    elif jobs <= 1 or len(args) == 1:
        results = [_replay_chain(*a) for a in args]
    else:
        from concurrent.futures import ProcessPoolExecutor

        with ProcessPoolExecutor(max_workers=jobs) as pool:
            results = list(pool.map(_replay_chain, *zip(*args)))
    flat = {r["archive"]: r for chain in results for r in chain}
    return [flat[str(Path(a).resolve())] for a in archives]


# ------------------------------------------------------------------------------------------ a whole traverse
#: where replay_traverse puts the replayed station workspaces, inside its out folder (the traverse beside them)
STATIONS_DIR = "stations"
#: the traverses the replayed days are posed from (a day recorded with ``--traverse``), remapped, by station
POSED_FROM_DIR = "posed_from"


def replay_traverse(traverse_dir: str | Path, out_dir: str | Path, rover: str | None = None, jobs: int = 1,
                    scheduler: str | None = None, log=lambda m: None) -> dict:
    """Replay every station workspace of the traverse in ``traverse_dir`` in its order (into
    ``out_dir/stations/<name>``; each day's previous station remapped to the replayed one, as :func:`replay`
    does; a day recorded with ``--traverse`` posed from that traverse with its workspaces remapped to the
    replayed ones, ``out_dir/posed_from/<name>``), then rebuild the traverse once in ``out_dir`` with the options
    it was built with (the graph solved once, the products written).  The stations are one sequence: on
    ``scheduler`` (a Dask scheduler address) it runs as one task there; locally in this process (``jobs`` is
    accepted for the command line's sake: one chain has nothing to run side by side).  Returns
    ``{"stations": [ReplayResult dicts], "traverse": path, "seconds": float}``."""
    import time

    from pipeline.traverse.model import Traverse

    from .traverse import build_traverse

    t0 = time.perf_counter()
    src = Path(traverse_dir).resolve()
    tr = Traverse.load(src, "--traverse")
    out = Path(out_dir).resolve()
    if out == src:
        raise BadInput("the replay would overwrite the traverse it replays; give another folder", file=str(out),
                       field="--out")
    names = [Path(s.workspace).name for s in tr.stations]
    dup = sorted({n for n in names if names.count(n) > 1})
    if dup:
        raise BadInput(f"two station workspaces are named {dup[0]!r}; a replay keeps them by name",
                       file=str(src / "traverse.json"), field="stations")
    root = out / STATIONS_DIR
    root.mkdir(parents=True, exist_ok=True)
    replayed = {str(Path(s.workspace).resolve()): root / n for s, n in zip(tr.stations, names)}
    # a day posed from a traverse is posed from the same traverse, its workspaces those of the replay
    traverses: dict[str, str] = {}
    for s, n in zip(tr.stations, names):
        rec = recorded_request(Path(s.workspace), "--traverse").traverse
        if rec is None:
            continue
        posed = Traverse.load(rec, "--traverse").model_copy(deep=True)
        for t in posed.stations:
            t.workspace = replayed.get(str(Path(t.workspace).resolve()), t.workspace)
        traverses[str(Path(s.workspace).resolve())] = str(posed.save(out / POSED_FROM_DIR / n).parent)
    chain = [str(Path(s.workspace).resolve()) for s in tr.stations]
    if scheduler:
        from dask.distributed import Client

        with Client(scheduler) as client:
            results = client.submit(_replay_chain, chain, str(root), rover, traverses, pure=False).result()
    else:
        results = _replay_chain(chain, str(root), rover, traverses)
    for r in results:
        log(f"{r['station']}: reran {', '.join(r['reran']) or 'nothing'} ({r['seconds']:.1f} s)")
    opts = dict(tr.solver.get("options") or {})
    if not opts:  # a traverse built before its options were recorded: what its edges show
        opts = {"new_frames": [f.origin_station for f in tr.frames[1:]],
                "loop_closures": any(e.detail.get("loop_closure") for e in tr.edges),
                "register_drives": any(e.detail.get("made_by") == "traverse" for e in tr.edges)}
    build_traverse([Path(r["workspace"]) for r in results], out, log=log, **opts)
    return {"stations": results, "traverse": str(out / "traverse.json"),
            "seconds": round(time.perf_counter() - t0, 3)}


def replay_any(archives: list[Path], out_root: Path, rover: str | None = None, jobs: int = 2,
               scheduler: str | None = None, log=lambda m: None) -> tuple[list[dict], Path | None]:
    """What ``mastaim replay`` replays: one traverse folder (``traverse.json`` inside: every station in order, then
    the graph once, :func:`replay_traverse`) or station workspaces (:func:`replay`).  Returns (the stations'
    results, the replayed traverse folder or None)."""
    if len(archives) == 1 and (Path(archives[0]) / "traverse.json").is_file():
        res = replay_traverse(archives[0], out_root, rover, jobs, scheduler, log=log)
        return res["stations"], Path(res["traverse"])
    if any((Path(a) / "traverse.json").is_file() for a in archives):
        raise BadInput("a traverse folder is replayed alone (it names its stations); give it without workspaces",
                       field="WS...")
    return replay(archives, out_root, rover, jobs, scheduler), None
