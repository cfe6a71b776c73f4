"""The report stage on the sample (stations A and B, 1601 x 1601 DEM): how long it takes, and where it goes.

The report runs every day, so it has a budget: a few seconds on the sample.
Measured, per station, in this process (median of ``--repeat`` runs):

- the stage as the day runs it: ``run_day(..., rerun_from="report")``, the
  seconds the run log records (terrain load, scene, every picture, Markdown);
- the report itself (``build_scene`` + ``write_report`` on freshly loaded
  terrain), wall and CPU seconds of this process (open3d's threads included);
- baseline, measured in the same run and alternating with it: the report as it
  was before the annotated figures (``stages/sheet`` at commit BASELINE_COMMIT,
  loaded from git), on the same workspace and freshly loaded terrain;
- the parts of the new report one by one: the DEM's raycasting scene (mesh; the
  BVH is built by the first cast, inside "ROI footprints"), the footprints, the
  two site maps (draw + PNG), the MSCam renders (raycasts), the annotated MSCam
  figures (draw + PNG) and the plain previews (OpenCV).

Also printed: importing matplotlib's figure machinery in a fresh process (paid
once per ``mastaim`` process) and the load average: the machine's 2 cores are
shared, so wall seconds grow with the load; CPU seconds less so.

    .venv/bin/python benchmarks/bench_report.py [--repeat 3]
"""

from __future__ import annotations

import argparse
import importlib
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(REPO))

from pipeline.app.day import make_request, open_day, recorded_request, run_day  # noqa: E402
from pipeline.products.artifacts import load_sheet  # noqa: E402
from pipeline.products.terrain import TerrainProducts  # noqa: E402
from stages.sheet.mscam_figure import draw_mscam_figure  # noqa: E402
from stages.sheet.mscam_view import footprint, mscam_preview, mscam_render  # noqa: E402
from stages.sheet.report import _cv_png, _png_bytes, build_scene, write_report  # noqa: E402
from stages.sheet.report_stage import refused_positions  # noqa: E402
from stages.sheet.site_map import draw_site_map  # noqa: E402

OUT = REPO / "out" / "bench_report"
BASELINE_COMMIT = "8872896"  # main before the annotated report


def workspaces() -> dict[str, Path]:
    from pipeline.tools.simulator.sample import ensure_sample

    build = ensure_sample(log=lambda m: print(f"  sample: {m}"))
    t0 = time.perf_counter()
    run_day(make_request(build / "A"), OUT / "A")
    run_day(make_request(build / "B", previous=OUT / "A"), OUT / "B")
    print(f"sample workspaces in {OUT} ready ({time.perf_counter() - t0:.1f} s; fresh stages reused)")
    return {"A": OUT / "A", "B": OUT / "B"}


def _t(f):
    t0 = time.perf_counter()
    v = f()
    return time.perf_counter() - t0, v


def stage_seconds(ws: Path) -> float:
    log = run_day(recorded_request(ws), ws, rerun_from="report").run_log
    (s,) = [s for s in log["stages"] if s["stage"] == "report"]
    assert s["status"] == "ran"
    return float(s["seconds"])


def baseline_module():
    """``stages/sheet`` of BASELINE_COMMIT as package ``baseline_sheet`` (its report.py and mscam_view.py)."""
    d = Path(tempfile.mkdtemp(prefix="bench_report-")) / "baseline_sheet"
    d.mkdir()
    for f in ("__init__.py", "report.py", "mscam_view.py"):
        src = subprocess.run(["git", "show", f"{BASELINE_COMMIT}:stages/sheet/{f}"], cwd=REPO, capture_output=True,
                             text=True, check=True).stdout
        (d / f).write_text(src)
    sys.path.insert(0, str(d.parent))
    return importlib.import_module("baseline_sheet.report")


def report_once(ws: Path, ctx, sheet, new: bool, old_mod) -> tuple[float, float]:
    """(wall, cpu) seconds of one report into a temporary folder, terrain loaded afresh."""
    T = ctx.station.T_site_rover()
    with tempfile.TemporaryDirectory() as tmp:
        w0, c0 = time.perf_counter(), time.process_time()
        ter = TerrainProducts.load(ws)
        if new:
            scene = build_scene(sheet, ctx.model, ter, T, ctx.station.info.site_frame, refused_positions(ctx, sheet))
            write_report(Path(tmp), ter, sheet, ctx.model, T, scene)
        else:
            old_mod.write_report(Path(tmp), ter, sheet, ctx.model, T)
        return time.perf_counter() - w0, time.process_time() - c0


def parts(ws: Path) -> dict[str, float]:
    ctx = open_day(recorded_request(ws), ws)
    sheet = load_sheet(ctx.ws)
    T = ctx.station.T_site_rover()
    out = {}
    out["terrain load"], ter = _t(lambda: TerrainProducts.load(ws))
    out["DEM raycasting scene"], _ = _t(lambda: ter.scene)
    out["ROI footprints"], _ = _t(lambda: [footprint(ctx.model, ter, T, c) for c in sheet["commands"]])
    _, scene = _t(lambda: build_scene(sheet, ctx.model, ter, T, ctx.station.info.site_frame,
                                      refused_positions(ctx, sheet)))
    out["site maps (2, draw + PNG)"], _ = _t(lambda: [_png_bytes(draw_site_map(scene, ter, k)) for k in ("dom", "hillshade")])
    out["MSCam renders (raycasts)"], imgs = _t(lambda: [mscam_render(ctx.model, ter, T, c) for c in sheet["commands"]])
    out["MSCam figures (draw + PNG)"], _ = _t(lambda: [_png_bytes(draw_mscam_figure(ctx.model, c, i))
                                                        for c, i in zip(sheet["commands"], imgs)])
    out["plain previews (OpenCV)"], _ = _t(lambda: [_cv_png(mscam_preview(ctx.model, ter, T, c, render=i))
                                                     for c, i in zip(sheet["commands"], imgs)])
    out["_commands"] = len(sheet["commands"])
    return out


def import_seconds() -> float:
    code = ("import time; t = time.perf_counter(); import matplotlib.figure, matplotlib.colors, "
            "mpl_toolkits.axes_grid1.anchored_artists; print(time.perf_counter() - t)")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    return float(r.stdout.strip())


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--repeat", type=int, default=3)
    a = ap.parse_args([] if __name__ != "__main__" else None)
    wss = workspaces()
    old_mod = baseline_module()
    print(f"load average {os.getloadavg()[0]:.2f} on {os.cpu_count()} cores")
    print(f"import of matplotlib's figure machinery (fresh process): {import_seconds():.2f} s")
    for name, ws in wss.items():
        ctx = open_day(recorded_request(ws), ws)
        sheet = load_sheet(ctx.ws)
        new, old = [], []
        for _ in range(a.repeat):  # alternating, so that both see the same load
            new.append(report_once(ws, ctx, sheet, True, old_mod))
            old.append(report_once(ws, ctx, sheet, False, old_mod))
        st = statistics.median(stage_seconds(ws) for _ in range(a.repeat))
        runs = [parts(ws) for _ in range(a.repeat)]
        med = {k: statistics.median(r[k] for r in runs) for k in runs[0] if not k.startswith("_")}
        nw, nc = (statistics.median(x[i] for x in new) for i in (0, 1))
        ow, oc = (statistics.median(x[i] for x in old) for i in (0, 1))
        print(f"\nstation {name}: {runs[0]['_commands']} commands, {len(sheet['refused'])} refused "
              f"(medians of {a.repeat}; load now {os.getloadavg()[0]:.2f})")
        print(f"  report stage (run log)             {st:6.2f} s")
        print(f"  report (scene + pictures + md)     {nw:6.2f} s wall, {nc:6.2f} s CPU")
        print(f"  baseline: the report at {BASELINE_COMMIT}     {ow:6.2f} s wall, {oc:6.2f} s CPU")
        print(f"  ratio new / baseline               {nw / ow:6.2f} wall, {nc / oc:6.2f} CPU")
        for k, v in med.items():
            print(f"    {k:32s} {v:6.2f} s")


if __name__ == "__main__":
    main()
