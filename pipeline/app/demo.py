"""``mastaim demo``: the daily run on the embedded sample (station A, then B with hand-off),
then every command run on the truth of the synthetic stations (closed loop)."""

from __future__ import annotations

import hashlib
import json
import multiprocessing
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

from pipeline.atomic import atomic_write_text
from stages.simulator.closed_loop import LoopResult, simulate_sheet
from stages.simulator.sample import ensure_sample

from .day import make_request, run_day


#: the demo's true-MSCam pictures at 1/4 size (512 px), pixel-aligned with the report's plain previews
#: (``mscam_ID.png``, the same scale): the plan and the truth side by side; the miss and the block are exact anyway
PREVIEW_SCALE = 4


def closed_loop_cached(sheet: dict, station_dir: Path, out_dir: Path) -> dict[str, LoopResult]:
    """Closed-loop results of a sheet on the truth, reused while the sheet's commands are unchanged."""
    key = hashlib.sha256(json.dumps([sheet["commands"], str(station_dir), PREVIEW_SCALE], sort_keys=True).encode()).hexdigest()
    cache = out_dir / "closed_loop.json"
    if cache.exists():
        data = json.loads(cache.read_text())
        if data.get("key") == key and all(Path(r["png"]).exists() for r in data["results"] if r["png"]):
            return {r["target_id"]: LoopResult(**r) for r in data["results"]}
    res = simulate_sheet(sheet, station_dir, out_dir, render=True, preview_scale=PREVIEW_SCALE)
    atomic_write_text(cache, json.dumps({"key": key, "results": [r.as_dict() for r in res]}, indent=2))
    return {r.target_id: r for r in res}


def demo(out_dir: Path, progress_factory=None, log=lambda m: None, build: Path | None = None,
         settings_file: Path | None = None) -> dict:
    """Runs both sample stations (or the stations A and B of ``build``, with ``settings_file``); returns
    {station: (DailyResult, closed-loop results)} and the seconds taken.

    Each station's closed loop (the true MSCam frames) renders in a second process while the next station's
    day runs here: the day's one-core stretches (the displacement, the DEM, aim, report) leave a core free.
    """
    t0 = time.perf_counter()
    build = ensure_sample(log=log) if build is None else Path(build)
    prev = None
    days, loops = {}, {}
    with ProcessPoolExecutor(1, mp_context=multiprocessing.get_context("spawn")) as loop:
        for sid in ("A", "B"):
            ws = Path(out_dir) / f"ws_{sid}"
            res = run_day(make_request(build / sid, settings_file=settings_file, previous=prev), ws, progress_factory=progress_factory, log=log)
            n_cmd, n_ref = len(res.sheet["commands"]), len(res.sheet["refused"])
            log(f"station {sid}: {n_cmd} commands, {n_ref} refused; sheet {res.sheet_path}, report "
                f"{ws}/stages/report/report.md ({time.perf_counter() - t0:.0f} s); rendering its true MSCam frames "
                "in the background")
            days[sid], loops[sid] = res, loop.submit(closed_loop_cached, res.sheet, build / sid, ws / "mscam")
            prev = ws
        out = {sid: (days[sid], loops[sid].result()) for sid in days}
    return {"stations": out, "seconds": time.perf_counter() - t0}
