"""Replay archived runs: re-run each station from its stored inputs and diff the sheets.

An archive is a workspace of an earlier run (``request.json`` + ``sheet.json``).
Each replay runs in a fresh workspace with the config the station names or a
newer one, and is compared command by command with the recorded sheet.
Stations run on a local process pool, or on a Dask cluster.
"""

from __future__ import annotations

import json
from pathlib import Path

from pipeline.command_sheet import write_sheet
from pipeline.errors import BadInput
from pipeline.settings import Settings


def diff_sheets(old: dict, new: dict) -> list[dict]:
    """Per target: angle changes (deg), window and predicted-pixel changes, refusals that appeared or went."""
    rows = []
    oc = {c["target_id"]: c for c in old["commands"]}
    nc = {c["target_id"]: c for c in (new or {}).get("commands", [])}
    orf = {r["target_id"]: r for r in old.get("refused", [])}
    nrf = {r["target_id"]: r for r in (new or {}).get("refused", [])}
    for tid in sorted(set(oc) | set(nc) | set(orf) | set(nrf)):
        a, b = oc.get(tid), nc.get(tid)
        row = {"target_id": tid}
        if a and b:
            row.update(status="commanded", d_yaw_deg=b["mast"]["yaw_deg"] - a["mast"]["yaw_deg"],
                       d_pitch_deg=b["mast"]["pitch_deg"] - a["mast"]["pitch_deg"],
                       windows_changed=a["mscam"]["roi_windows"] != b["mscam"]["roi_windows"],
                       d_predicted_px=[b["mscam"]["predicted_target_px"][k] - a["mscam"]["predicted_target_px"][k]
                                       for k in range(2)],
                       old=[a["mast"]["yaw_deg"], a["mast"]["pitch_deg"]], new=[b["mast"]["yaw_deg"], b["mast"]["pitch_deg"]])
        elif a and not b:
            row.update(status="now refused", reason=nrf.get(tid, {}).get("reason", "missing"))
        elif b and not a:
            row.update(status="now commanded", new=[b["mast"]["yaw_deg"], b["mast"]["pitch_deg"]])
        else:
            row.update(status="refused in both", reason=nrf[tid]["check"] if tid in nrf else "")
        rows.append(row)
    return rows


def replay_one(archive: str, out_root: str, rover: str | None = None) -> dict:
    """Re-run one archived workspace into ``out_root/<name>``; returns the diff (picklable, for pools)."""
    from stages.flows.daily import daily_run

    arch = Path(archive)
    req_f, sheet_f = arch / "request.json", arch / "sheet.json"
    if not req_f.exists() or not sheet_f.exists():
        raise BadInput("not an archived run: request.json and sheet.json are needed", file=str(arch))
    req = json.loads(req_f.read_text())
    old = json.loads(sheet_f.read_text())
    ws = Path(out_root) / arch.name
    res = daily_run(Path(req["station"]), ws, Path(req["targets"]) if req.get("targets") else None,
                    Path(req["previous"]) if req.get("previous") else None, settings=Settings.model_validate(req["settings"]),
                    rover=rover or req.get("rover"), force=bool(req.get("force", False)))
    if res["sheet"] is not None:
        write_sheet(res["sheet"], ws / "sheet.json")
    return {"archive": str(arch), "station": old["station"], "workspace": str(ws), "rover": rover or req.get("rover"),
            "rows": diff_sheets(old, res["sheet"])}


def replay(archives: list[Path], out_root: Path, rover: str | None = None, jobs: int = 2,
           scheduler: str | None = None) -> list[dict]:
    """Replay every archive; in parallel on a process pool (``jobs``) or a Dask cluster (``scheduler``)."""
    args = [(str(a), str(out_root), rover) for a in archives]
    if scheduler:
        from dask.distributed import Client

        with Client(scheduler) as client:
            futures = [client.submit(replay_one, *a, pure=False) for a in args]
            return client.gather(futures)
    if jobs <= 1 or len(args) == 1:
        return [replay_one(*a) for a in args]
    from concurrent.futures import ProcessPoolExecutor

    with ProcessPoolExecutor(max_workers=jobs) as pool:
        return list(pool.map(replay_one, *zip(*args)))
