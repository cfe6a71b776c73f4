"""Terrain stages against the truth, on station A of the sample and of the second scene (SPEC §6, issue #10).

Per range bin from the rover (2-4, 4-7, 7-10, 10-15 m), over the cells the true
navcams see: coverage (measured / filled), median |dz|, median dz (bias), RMSE,
the stereo sigma_z of the bin (z^2 sigma_d / (f B), sigma_d = 0.25 px) and
RMSE / sigma_z (goal <= 1.5), the fraction of cells within 3 of their own DEM
sigma_z; over every DEM cell: spike cells (outside the true heights of their
3x3 nodes by more than 5 stereo sigma_z, z^2 sigma_d / (f B), and more than 0.2 m;
goal: none within 10 m).  Over 200 random true surface points that the true MSCam sees and both
true navcams of a pair saw: the fraction pickable (goal >= 99 %), the fraction
of picked heights within 3 sigma of the truth (goal >= 99 %) and the fraction
whose line of sight over the DEM is clear; their height error (median |dz|, bias,
max) from the stereo points as the pick takes it, against the DEM's height of the
same picks (the baseline, same run), and the same for the station's own rock and
soil targets (a rock's truth is its top).  Speed: SGBM matching alone (the
station's pairs one after the other, same images, this run), the whole terrain
run, their ratio (goal <= 1.2), and the stage times; and SGBM alone as the stereo
stage schedules it (its threads, one OpenCV thread per pass, no I/O), the whole
run against that (the cost beyond the matcher, whatever OpenCV's own threading gives).  Pixel-locking: the density
of the stored disparities' fractional parts within 1/8 px of an integer over that within 1/8 px of a half (1: none;
SGBM's own sub-pixel step, before the stereo stage's refinement: 3-4 on sample and dunes A), over all pairs.

``--true-rover``: each scene a second time with the planning rover config replaced by the rendering
rover's (``truth/rover_true.yaml``), so that the median dz of the two runs separates the scene's
survey errors (the planning config's mast/camera offsets) from the pipeline's own height bias.

    .venv/bin/python benchmarks/bench_terrain.py [--true-rover] [--settings FILE] [sample|dunes ...]
"""

from __future__ import annotations

import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from pipeline.app.day import make_request, open_day, run_stages  # noqa: E402
from pipeline.errors import TargetRefused  # noqa: E402
from pipeline.formats.geotiff import read_geotiff  # noqa: E402
from pipeline.inputs.targets import Target  # noqa: E402
from pipeline.products.artifacts import load_disparity16, load_rectification  # noqa: E402
from pipeline.products.terrain import TerrainProducts  # noqa: E402
from pipeline.run.workspace import Workspace  # noqa: E402
from pipeline.stereo.points import disparity_px  # noqa: E402
from pipeline.tools.simulator.dem_check import (  # noqa: E402
    BINS_M,
    envelope_error,
    ground_points,
    mscam_centre,
    seen_nodes,
    truth_on_grid,
)
from pipeline.tools.simulator.sample import ensure_scene  # noqa: E402
from pipeline.tools.simulator.scene import Scene  # noqa: E402
from pipeline.tools.simulator.truth import StationTruth  # noqa: E402
from stages.pick.picking import pick  # noqa: E402
from stages.terrain.stereo import match, sgbm  # noqa: E402
from stages.terrain.subpixel import locking_ratio  # noqa: E402
from pipeline.stereo.rectify import rectification, rectify_pair  # noqa: E402

N_POINTS = 200


def sgbm_only_s(ctx) -> float:
    """Seconds of SGBM matching alone (both passes, as the stereo stage runs it) over the station's
    pairs, one after the other in this process (OpenCV's own threads on)."""
    s = ctx.settings.terrain.stereo
    nav = ctx.station.navcam
    rect = rectification(ctx.model, nav.camera_left, nav.camera_right, s.downscale)
    matcher = sgbm(s, s.downscale)
    total = 0.0
    for p in nav.pairs:
        lr, rr = rectify_pair(rect, ctx.station.read_image(p.id, "left", raw=True),
                              ctx.station.read_image(p.id, "right", raw=True))
        t0 = time.perf_counter()
        match(matcher, lr, rr, s)
        total += time.perf_counter() - t0
    return total


def sgbm_scheduled_s(ctx) -> float:
    """Wall seconds of the SGBM passes alone as the stereo stage schedules them: every pass of every pair
    on the stage's threads, one OpenCV thread each, the rectified images made beforehand (no I/O, no
    cleaning, no writing): the matcher's share of the stage, measured the way the stage runs it."""
    from concurrent.futures import ThreadPoolExecutor

    import cv2

    from stages.terrain.stereo import sgbm_pass
    from stages.terrain.stereo_stage import _Matcher
    from stages.terrain.threads import pair_threads

    s = ctx.settings.terrain.stereo
    nav = ctx.station.navcam
    rect = rectification(ctx.model, nav.camera_left, nav.camera_right, s.downscale)
    imgs = [rectify_pair(rect, ctx.station.read_image(p.id, "left", raw=True), ctx.station.read_image(p.id, "right", raw=True))
            for p in nav.pairs]
    passes = (False, True) if s.flip_pass else (False,)
    jobs = [(k, f) for k in range(len(imgs)) for f in passes]
    n = max(1, min(pair_threads(s.workers), len(jobs)))
    matcher = _Matcher(s)
    threads = cv2.getNumThreads()
    if n > 1:
        cv2.setNumThreads(1)
    try:
        t0 = time.perf_counter()
        with ThreadPoolExecutor(n) as ex:
            list(ex.map(lambda j: sgbm_pass(matcher.m, imgs[j[0]][0], imgs[j[0]][1], j[1]), jobs))
        return time.perf_counter() - t0
    finally:
        cv2.setNumThreads(threads)


def locking_table(ws: Path, ctx, figures: dict) -> dict:
    """Pixel-locking of the stereo stage's stored disparities (all pairs), and of SGBM's own before the refinement
    (the stage's figures: per pair, before its cleaning)."""
    d = np.concatenate([disparity_px(load_disparity16(ws, p.id)).ravel() for p in ctx.station.navcam.pairs])
    stored = locking_ratio(d)
    before = [f["locking_before"] for f in figures.get("subpixel", []) if f.get("locking_before") is not None]
    sgbm_own = float(np.mean(before)) if before else float("nan")
    print(f"pixel-locking (disparity fractions within 1/8 px of an integer / of a half; 1 = none): stored "
          f"{stored:.2f}, SGBM's own sub-pixel step {sgbm_own:.2f} (mean over pairs); refinement "
          f"{figures.get('subpixel_s', float('nan')):.1f} s summed over the pairs")
    return {"locking_stored": stored, "locking_sgbm": sgbm_own}


def dem_table(sdir: Path, ws: Path, ctx, scene: Scene) -> dict:
    d = ws / "stages" / "dem"
    dem, grid, _ = read_geotiff(d / "dem.tif")
    sig, _, _ = read_geotiff(d / "sigma_z.tif")
    filled, _, _ = read_geotiff(d / "filled.tif")
    dom, _, _ = read_geotiff(d / "dom.tif")
    truth = StationTruth.of(sdir)
    dem_true = truth_on_grid(sdir, grid)
    alb_true = truth_on_grid(sdir, grid, "albedo")
    vis = seen_nodes(truth, ctx.station, grid, dem_true, 15.0, scene)
    nn, ee = np.meshgrid(grid.north, grid.east, indexing="ij")
    rover = truth.T_site_rover[:3, 3]
    r = np.hypot(nn - rover[0], ee - rover[1])
    head = truth.T_site_rover @ np.r_[truth.rover.T_rover("mast_pitch")[:3, 3], 1.0]
    slant = np.sqrt((nn - head[0]) ** 2 + (ee - head[1]) ** 2 + (dem_true + head[2]) ** 2)
    rect = load_rectification(ws)
    fB = rect.f_px * rect.baseline_m  # of the matched images
    sd = ctx.settings.terrain.cloud.sigma_disparity_px
    dz = dem - dem_true
    env = envelope_error(dem, dem_true)
    have = np.isfinite(dem)
    meas = have & (filled == 0)
    # spikes judged against the stereo sigma_z of the cell (z^2 sigma_d / (f B)), not the DEM's own
    # sigma_z, which grows with the fit residual around a spike
    spike = have & (env > 5 * slant**2 * sd / fB) & (env > 0.2)
    print(f"{'range m':>9}{'seen':>9}{'measured':>10}{'filled':>8}{'med|dz|':>9}{'med dz':>8}{'RMSE':>7}"
          f"{'sz bin':>8}{'RMSE/sz':>8}{'<=3sz':>7}{'spikes':>8}   (mm, %)")
    rows = {}
    for lo, hi in BINS_M:
        b = (r >= lo) & (r < hi)
        m = vis & b
        h = m & have
        e = dz[h]
        rmse = float(np.sqrt(np.mean(e**2))) if e.size else float("nan")
        med = float(np.median(np.abs(e))) if e.size else float("nan")
        bias = float(np.median(e)) if e.size else float("nan")
        sz = float(np.median(slant[m] ** 2 * sd / fB)) if m.any() else float("nan")
        within = float(np.mean(np.abs(e) <= 3 * sig[h])) if e.size else float("nan")
        row = {"seen_cells": int(m.sum()), "measured": float((m & meas).sum() / max(m.sum(), 1)),
               "filled": float((m & have & ~meas).sum() / max(m.sum(), 1)), "median_abs_dz_m": med,
               "median_dz_m": bias, "rmse_m": rmse, "sigma_z_m": sz, "rmse_over_sigma": rmse / sz,
               "within_3sigma": within, "spikes": int((spike & b).sum()),
               "spikes_measured": int((spike & b & meas).sum())}
        rows[f"{lo:g}-{hi:g}"] = row
        print(f"{lo:>4g}-{hi:<4g}{m.sum():>9}{100 * row['measured']:>9.1f}%{100 * row['filled']:>7.1f}%"
              f"{1e3 * med:>9.1f}{1e3 * bias:>8.1f}{1e3 * rmse:>7.1f}{1e3 * sz:>8.1f}{rmse / sz:>8.2f}"
              f"{100 * within:>6.1f}%{row['spikes']:>8}")
    both = np.isfinite(dom) & np.isfinite(alb_true) & vis
    corr = float(np.corrcoef(dom[both], alb_true[both])[0, 1])
    print(f"DOM vs true albedo: correlation {corr:.3f} over {both.sum()} cells")
    return {"bins": rows, "dom_albedo_corr": corr}


def pick_table(sdir: Path, ws: Path, ctx, scene: Scene) -> dict:
    truth = StationTruth.of(sdir)
    station, model = ctx.station, ctx.model
    terrain = TerrainProducts.load(ws)
    pts = ground_points(truth, station, N_POINTS, seed=11, scene=scene)
    T_known, T_true = station.T_site_rover(), truth.T_site_rover
    picked = within = clear = 0
    refused: dict[str, int] = {}
    dz, dz_dem = [], []  # picked height - true height (m): as configured, and from the DEM alone (baseline)
    dem_only = ctx.settings.pick.model_copy(update={"stereo_height": False})
    for k, gp in enumerate(pts):
        p_known = transform(T_known, T_true, gp.site_ned_m)
        t = Target(id=f"p{k}", site_ned_m=tuple(float(x) for x in p_known), range_m=(1.0, 20.0))
        try:
            pt = pick(t, station, Workspace(ws), model, terrain, settings=ctx.settings.pick)
        except TargetRefused as exc:
            key = exc.reason.split(" at site")[0].split(":")[0][:70]
            refused[key] = refused.get(key, 0) + 1
            continue
        picked += 1
        sz = pt.detail.get("sigma_z_m", pt.sigma_m)
        dh = -pt.site_ned_m[2] - (-p_known[2])
        within += abs(dh) <= 3 * sz
        dz.append(dh)
        dz_dem.append(-pick(t, station, Workspace(ws), model, terrain, settings=dem_only).site_ned_m[2] + p_known[2])
        c = mscam_centre(model, T_known, pt.site_ned_m)
        clear += terrain.visibility(c, pt.site_ned_m, target_sigma_m=pt.sigma_m)[0]
    n = len(pts)
    out = {"points": n, "pickable": picked / n, "within_3sigma": within / max(picked, 1), "los_clear": clear / max(picked, 1),
           "refusals": refused}
    print(f"picks over {n} true surface points the MSCam sees and the navcams saw: pickable {100 * out['pickable']:.1f} % "
          f"(goal >= 99), heights within 3 sigma {100 * out['within_3sigma']:.1f} % (goal >= 99), "
          f"line of sight over the DEM clear {100 * out['los_clear']:.1f} %")
    for why, cnt in sorted(refused.items(), key=lambda kv: -kv[1]):
        print(f"  refused x{cnt}: {why}")
    out["height"] = _height_rows("surface points", np.array(dz), np.array(dz_dem))
    out["targets"] = target_table(truth, ws, ctx, terrain, dem_only)
    return out


def _height_rows(what: str, dz: np.ndarray, dz_dem: np.ndarray) -> dict:
    """Print the picked heights' error (mm) as configured against the DEM-only baseline of the same picks."""
    def row(x):
        return (f"median |dz| {1000 * np.median(np.abs(x)):5.1f}  median dz {1000 * np.median(x):+5.1f}  "
                f"max |dz| {1000 * np.max(np.abs(x)):5.1f} mm") if len(x) else "none"
    ratio = np.median(np.abs(dz)) / np.median(np.abs(dz_dem)) if len(dz) else float("nan")
    print(f"  {what} ({len(dz)}): height from the stereo points {row(dz)}")
    print(f"  {' ' * len(what)}       baseline, DEM height: {' ' * 6}{row(dz_dem)}   ratio of median |dz| {ratio:.2f}")
    return {"n": int(len(dz)), "median_abs_mm": 1000 * float(np.median(np.abs(dz))) if len(dz) else None,
            "median_abs_dem_mm": 1000 * float(np.median(np.abs(dz_dem))) if len(dz) else None, "ratio": float(ratio)}


def target_table(truth: StationTruth, ws: Path, ctx, terrain: TerrainProducts, dem_only) -> dict:
    """The station's own targets (a rock's truth is its top) picked at their true site point: height error by kind."""
    station, model = ctx.station, ctx.model
    T_known, T_true = station.T_site_rover(), truth.T_site_rover
    res = {}
    for kind in ("rock", "soil"):
        dz, dz_dem = [], []
        for tid, t in truth.targets.items():
            if t["kind"] != kind or t["station"] != station.id:
                continue
            p_known = transform(T_known, T_true, np.array(t["site_ned_m"], float))
            tg = Target(id=tid, site_ned_m=tuple(float(x) for x in p_known), range_m=(1.0, 20.0))
            try:
                h = -pick(tg, station, Workspace(ws), model, terrain, settings=ctx.settings.pick).site_ned_m[2]
                h_dem = -pick(tg, station, Workspace(ws), model, terrain, settings=dem_only).site_ned_m[2]
            except TargetRefused:
                continue
            dz.append(h + p_known[2])
            dz_dem.append(h_dem + p_known[2])
        res[kind] = _height_rows(f"{kind} targets", np.array(dz), np.array(dz_dem))
    return res


def transform(T_known, T_true, p_site_true):
    from pipeline.geometry.frames import invert_T, transform_points

    return transform_points(T_known, transform_points(invert_T(T_true), p_site_true))


def main(scene_name: str = "sample", station_id: str = "A", true_rover: bool = False,
         settings_file: Path | None = None) -> dict:
    build = ensure_scene(scene_name, log=lambda m: None)
    sdir = build / station_id
    with tempfile.TemporaryDirectory() as tmp:
        ws = Path(tmp) / "ws"
        rover = str(sdir / "truth" / "rover_true.yaml") if true_rover else None
        request = make_request(sdir, until="dem", rover=rover, settings_file=settings_file)
        ctx = open_day(request, ws)  # validates, writes nothing
        c0 = time.process_time()
        base = sgbm_only_s(ctx)
        base_cpu = time.process_time() - c0
        base_sched = sgbm_scheduled_s(ctx)
        t0, c0 = time.perf_counter(), time.process_time()
        ctx, log = run_stages(request, ws)  # the day's terrain stages: stereo -> cloud -> dem
        total, total_cpu = time.perf_counter() - t0, time.process_time() - c0
        stage_s = {s["stage"]: s["seconds"] for s in log["stages"]}
        sgbm_in = next(s for s in log["stages"] if s["stage"] == "stereo")["figures"]["sgbm_s"]
        print(f"terrain of {scene_name} station {station_id} vs truth ({len(ctx.station.navcam.pairs)} pairs"
              f"{'; planning config = the TRUE rover, no survey errors' if true_rover else ''})")
        scene = Scene(StationTruth.of(sdir).terrain)
        res = dem_table(sdir, ws, ctx, scene)
        res["locking"] = locking_table(ws, ctx, next(s for s in log["stages"] if s["stage"] == "stereo")["figures"])
        res["picks"] = pick_table(sdir, ws, ctx, scene)
    ratio = total / base
    print(f"speed: SGBM alone {base:.1f} s (both passes, pairs one after the other, OpenCV's threads); whole terrain "
          f"run {total:.1f} s (stereo {stage_s['stereo']:.1f}, cloud {stage_s['cloud']:.1f}, dem {stage_s['dem']:.1f}); "
          f"ratio {ratio:.2f} (goal <= 1.2); CPU seconds: SGBM alone {base_cpu:.1f}, terrain run {total_cpu:.1f}, "
          f"ratio {total_cpu / base_cpu:.2f}; SGBM inside the stereo stage {sgbm_in:.1f} s summed over its threads")
    print(f"       SGBM alone as the stereo stage schedules it (its threads, one OpenCV thread each, no I/O): "
          f"{base_sched:.1f} s; whole terrain run / that: {total / base_sched:.2f} (goal <= 1.2)")
    res.update({"sgbm_only_s": base, "total_s": total, "ratio": ratio, "stage_s": stage_s, "cpu_ratio": total_cpu / base_cpu,
                "sgbm_scheduled_s": base_sched, "ratio_scheduled": total / base_sched})
    return res


if __name__ == "__main__":
    args = sys.argv[1:]
    true_rover = "--true-rover" in args
    settings = Path(args[args.index("--settings") + 1]) if "--settings" in args else None  # a settings YAML
    names = [a for k, a in enumerate(args) if not a.startswith("--") and (k == 0 or args[k - 1] != "--settings")]
    for name in names or ["sample", "dunes"]:
        main(name, settings_file=settings)
        print()
        if true_rover:
            main(name, true_rover=True, settings_file=settings)
            print()
