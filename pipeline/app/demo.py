"""``mastaim demo``: the daily run on the embedded sample (station A, then B with hand-off),
then every command run on the truth of the synthetic stations (closed loop)."""

from __future__ import annotations

import hashlib
import json
import time
from pathlib import Path

from pipeline.atomic import atomic_write_text
from stages.simulator.closed_loop import LoopResult, simulate_sheet
from stages.simulator.sample import ensure_sample

from .day import make_request, run_day


#: the demo's true-MSCam pictures at half size (1024 px): a quarter of the rendering, the miss is exact anyway
PREVIEW_SCALE = 2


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


def demo(out_dir: Path, progress_factory=None, log=lambda m: None) -> dict:
    """Runs both sample stations; returns {station: (DailyResult, closed-loop results)} and the seconds taken."""
    t0 = time.perf_counter()
    build = ensure_sample(log=log)
    prev = None
    out = {}
    for sid in ("A", "B"):
        ws = Path(out_dir) / f"ws_{sid}"
        res = run_day(make_request(build / sid, previous=prev), ws, progress_factory=progress_factory, log=log)
        log(f"station {sid}: sheet {res.sheet_path}; rendering the true MSCam frames on the truth ...")
        out[sid] = (res, closed_loop_cached(res.sheet, build / sid, ws / "mscam"))
        prev = ws
    return {"stations": out, "seconds": time.perf_counter() - t0}
