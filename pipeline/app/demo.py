"""``mastaim demo``: the daily run on the embedded sample (station A, then B with hand-off),
then every command run on the truth of the synthetic stations (closed loop)."""

from __future__ import annotations

import hashlib
import json
import multiprocessing
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

from pipeline.files.atomic import atomic_write_text
from pipeline.files.strict_io import read_data
from pipeline.products.artifacts import report_path
from pipeline.products.sheet_model import Sheet
from pipeline.run.memory import keep_freed_memory
from pipeline.tools.simulator.closed_loop import LoopResult, simulate_sheet
from pipeline.tools.simulator.sample import ensure_sample

from .day import make_request, run_day, run_stages

#: the demo's true-MSCam pictures at 1/4 size (512 px), pixel-aligned with the report's plain previews
#: (``mscam_ID.png``, the same scale): the plan and the truth side by side; the miss and the block are exact anyway
PREVIEW_SCALE = 4


def closed_loop_cached(sheet: Sheet, station_dir: Path, out_dir: Path) -> dict[str, LoopResult]:
    """Closed-loop results of a sheet on the truth, reused while the sheet's commands are unchanged."""
    key = hashlib.sha256(json.dumps([sheet.to_json_dict()["commands"], str(station_dir), PREVIEW_SCALE], sort_keys=True).encode()).hexdigest()
    cache = out_dir / "closed_loop.json"
    if cache.exists():
        data = read_data(cache)[0]
        if data.get("key") == key and all(Path(r["png"]).exists() for r in data["results"] if r["png"]):
            return {r["target_id"]: LoopResult(**r) for r in data["results"]}
    res = simulate_sheet(sheet, station_dir, out_dir, render=True, preview_scale=PREVIEW_SCALE)
    atomic_write_text(cache, json.dumps({"key": key, "results": [r.as_dict() for r in res]}, indent=2))
    return {r.target_id: r for r in res}


def terrain_only(station: Path, ws: Path, settings_file: Path | None) -> float:
    """A station's terrain stages (stereo, cloud, dem) into its workspace; seconds taken.  The day run later
    on the same workspace finds them fresh by their keys and goes on from the pick."""
    t0 = time.perf_counter()
    run_stages(make_request(station, settings_file=settings_file, until="dem"), ws)
    return time.perf_counter() - t0


def demo(out_dir: Path, progress_factory=None, log=lambda m: None, build: Path | None = None,
         settings_file: Path | None = None) -> dict:
    """Runs both sample stations (or the stations A and B of ``build``, with ``settings_file``); returns
    {station: (DailyResult, closed-loop results)} and the seconds taken.

    Three things at once where the work allows, each in its own process: B's terrain (it needs nothing of A)
    is built while A's day runs; each station's closed loop (the true MSCam frames) renders while the next
    work goes on.  The days' one-core stretches (the cloud and DEM, the displacement, aim, the report) leave
    a core free for them.  A's results are printed as soon as they exist.
    """
    t0 = time.perf_counter()
    build = ensure_sample(log=log) if build is None else Path(build)
    ws = {sid: Path(out_dir) / f"ws_{sid}" for sid in ("A", "B")}
    days, loops = {}, {}
    spawn = multiprocessing.get_context("spawn")
    # one process for B's terrain, one for the closed loops: the second closed loop finds the true terrain's
    # ray-casting scene the first one built (the stations share their terrain) instead of building it again
    with ProcessPoolExecutor(1, mp_context=spawn, initializer=keep_freed_memory) as bg, \
            ProcessPoolExecutor(1, mp_context=spawn, initializer=keep_freed_memory) as loop_bg:
        terrain_b = bg.submit(terrain_only, build / "B", ws["B"], settings_file)
        log("station B: its terrain builds in the background while A's day runs")
        prev = None
        for sid in ("A", "B"):
            if sid == "B":
                log(f"station B: terrain ready ({terrain_b.result():.0f} s in the background)")
                bg.shutdown()  # its process would keep its peak memory (pipeline/run/memory.py) for nothing
            res = run_day(make_request(build / sid, settings_file=settings_file, previous=prev), ws[sid],
                          progress_factory=progress_factory, log=log)
            n_cmd, n_ref = len(res.sheet.commands), len(res.sheet.refused)
            log(f"station {sid}: {n_cmd} commands, {n_ref} refused; sheet {res.sheet_path}, report "
                f"{report_path(ws[sid])} ({time.perf_counter() - t0:.0f} s); its true MSCam frames "
                "render in the background")
            days[sid], loops[sid] = res, loop_bg.submit(closed_loop_cached, res.sheet, build / sid, ws[sid] / "mscam")
            prev = ws[sid]
        out = {sid: (days[sid], loops[sid].result()) for sid in days}
    return {"stations": out, "seconds": time.perf_counter() - t0}
