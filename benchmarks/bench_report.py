"""The report stage on the sample (stations A and B, 1601 x 1601 DEM): how long it takes, and where it goes.

The report runs every day, so it has a budget: a few seconds on the sample.
Measured, per station, in this process (median of ``--repeat`` runs):

- the stage as the day runs it: ``run_day(..., rerun_from="report")``, the
  seconds the run log records (terrain load, scene, every picture, Markdown);
- its parts, called one by one on the same workspace: the raycasting scene of
  the DEM (built once per day, shared with the aim stage's code paths), the
  ROI footprints, the two site maps (draw + PNG), the MSCam renders (raycasts),
  the annotated MSCam figures (draw + PNG) and the plain previews (OpenCV);
- baseline, measured in the same run: the work the report did before the
  annotated figures (the MSCam renders and the plain OpenCV previews); the
  ratio says what the annotated figures cost on top.

Also printed: importing matplotlib's figure machinery in a fresh process
(paid once per ``mastaim`` process), and the load average (2 shared cores:
figures are inflated when other work runs).

    .venv/bin/python benchmarks/bench_report.py [--repeat 3]
"""

from __future__ import annotations

import argparse
import os
import statistics
import subprocess
import sys
import time
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(REPO))

from pipeline.app.day import make_request, open_day, recorded_request, run_day  # noqa: E402
from pipeline.products import load_sheet  # noqa: E402
from pipeline.terrain_products import TerrainProducts  # noqa: E402
from stages.sheet.mscam_figure import draw_mscam_figure  # noqa: E402
from stages.sheet.mscam_view import footprint, mscam_preview, mscam_render  # noqa: E402
from stages.sheet.report import _cv_png, _png_bytes, build_scene  # noqa: E402
from stages.sheet.report_stage import refused_positions  # noqa: E402
from stages.sheet.site_map import draw_site_map  # noqa: E402

OUT = REPO / "out" / "bench_report"


def workspaces() -> dict[str, Path]:
    from stages.simulator.sample import ensure_sample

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
    a = ap.parse_args()
    wss = workspaces()
    print(f"load average {os.getloadavg()[0]:.2f} on {os.cpu_count()} cores")
    print(f"import of matplotlib's figure machinery (fresh process): {import_seconds():.2f} s")
    for name, ws in wss.items():
        st = statistics.median(stage_seconds(ws) for _ in range(a.repeat))
        runs = [parts(ws) for _ in range(a.repeat)]
        med = {k: statistics.median(r[k] for r in runs) for k in runs[0] if not k.startswith("_")}
        base = med["MSCam renders (raycasts)"] + med["plain previews (OpenCV)"]
        print(f"\nstation {name}: {runs[0]['_commands']} commands; report stage {st:.2f} s (run log, median of {a.repeat})")
        for k, v in med.items():
            print(f"  {k:30s} {v:6.2f} s")
        figs = med["site maps (2, draw + PNG)"] + med["MSCam figures (draw + PNG)"]
        print(f"  baseline (renders + plain previews, the report before) {base:.2f} s; annotated figures {figs:.2f} s; "
              f"stage / baseline = {st / base:.2f}")


if __name__ == "__main__":
    main()
