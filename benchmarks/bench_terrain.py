"""Terrain stage on sample station A against its truth (SPEC §6, issue [terrain]).

Prints, per range bin from the rover (2-4, 4-7, 7-10, 10-15 m): median |dz|,
RMSE, the stereo sigma_z for the bin (z^2 sigma_d / (f B), sigma_d = 0.25 px,
z the distance from the navcams) and RMSE / sigma_z (target <= 1.5), and the
coverage of the cells the navcams truly see (target >= 90 % in 2-10 m); the
DOM's correlation with the true albedo; and the speed: SGBM matching alone,
the whole terrain run for the same station in the same run, their ratio
(target <= 1.5) and absolute seconds.

    .venv/bin/python benchmarks/bench_terrain.py
"""

from __future__ import annotations

import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from pipeline.frames import invert_T, transform_points  # noqa: E402
from pipeline.geotiff import read_geotiff  # noqa: E402
from pipeline.wiring import open_terrain_run  # noqa: E402
from stages.simulator.sample import ensure_sample  # noqa: E402
from stages.simulator.scene import Scene  # noqa: E402
from stages.simulator.truth import StationTruth  # noqa: E402

BINS = [(2, 4), (4, 7), (7, 10), (10, 15)]


def visible_cells(truth: StationTruth, station, grid, dem_true: np.ndarray, max_range: float) -> np.ndarray:
    """Grid nodes that at least one true left navcam sees (in its image and not occluded)."""
    scene = Scene(truth.terrain)
    nn, ee = np.meshgrid(grid.north, grid.east, indexing="ij")
    rover = truth.T_site_rover[:3, 3]
    cand = np.isfinite(dem_true) & (np.hypot(nn - rover[0], ee - rover[1]) <= max_range)
    idx = np.flatnonzero(cand)
    P = np.column_stack([nn.ravel()[idx], ee.ravel()[idx], -dem_true.ravel()[idx]])
    seen = np.zeros(idx.size, bool)
    cam = truth.rover.camera(station.navcam.camera_left)
    for p in station.navcam.pairs:
        yaw, pitch = truth.mast[p.id]
        T = truth.T_site_rover @ truth.rover.T_rover(cam.frame, yaw, pitch)
        pc = transform_points(invert_T(T), P)
        front = pc[:, 2] > 0.5
        uv = np.full((idx.size, 2), -1e9)
        uv[front] = cam.project(pc[front])
        inimg = front & cam.in_image(uv, 2.0)
        sel = np.flatnonzero(inimg & ~seen)
        if sel.size == 0:
            continue
        o = T[:3, 3]
        d = P[sel] - o
        dist = np.linalg.norm(d, axis=1)
        t, _, _ = scene.cast(o[None], (d / dist[:, None]).astype(np.float32))
        seen[sel[t >= dist - 0.02]] = True
    out = np.zeros(dem_true.size, bool)
    out[idx[seen]] = True
    return out.reshape(dem_true.shape)


def main(station_id: str = "A") -> dict:
    build = ensure_sample(log=lambda m: None)
    sdir = build / station_id
    with tempfile.TemporaryDirectory() as ws:
        runner = open_terrain_run(sdir, ws)
        t0 = time.perf_counter()
        runner.ctx.check_inputs()
        log = runner.run()
        total = time.perf_counter() - t0
        sgbm_s = next(s for s in log["stages"] if s["stage"] == "stereo")["figures"]["sgbm_s"]
        dem, grid, _ = read_geotiff(Path(ws) / "stages" / "dem" / "dem.tif")
        dom, _, _ = read_geotiff(Path(ws) / "stages" / "dem" / "dom.tif")
        stage_s = {s["stage"]: s["seconds"] for s in log["stages"]}
    truth = StationTruth.of(sdir)
    dem_t, grid_t, _ = read_geotiff(sdir / "truth" / "dem.tif")
    alb_t, _, _ = read_geotiff(sdir / "truth" / "albedo.tif")
    if abs(grid.cell_m - grid_t.cell_m) > 1e-9:
        raise SystemExit("the DEM grid is not aligned with the truth grid")
    # truth on the DEM grid (nodes on the same multiples of the cell; NaN outside the truth)
    i0 = int(round((grid.north0_m - grid_t.north0_m) / grid.cell_m))
    j0 = int(round((grid.east0_m - grid_t.east0_m) / grid.cell_m))
    dem_true = np.full(dem.shape, np.nan, np.float32)
    alb_true = np.full(dem.shape, np.nan, np.float32)
    a0, b0 = max(0, -i0), max(0, -j0)
    a1 = min(grid.n_north, grid_t.n_north - i0)
    b1 = min(grid.n_east, grid_t.n_east - j0)
    dem_true[a0:a1, b0:b1] = dem_t[a0 + i0:a1 + i0, b0 + j0:b1 + j0]
    alb_true[a0:a1, b0:b1] = alb_t[a0 + i0:a1 + i0, b0 + j0:b1 + j0]
    station = runner.ctx.station
    vis = visible_cells(truth, station, grid, dem_true, 15.0)
    nn, ee = np.meshgrid(grid.north, grid.east, indexing="ij")
    rover = truth.T_site_rover[:3, 3]
    r = np.hypot(nn - rover[0], ee - rover[1])
    head = transform_points(truth.T_site_rover, truth.rover.T_rover("mast_pitch")[:3, 3])
    slant = np.sqrt((nn - head[0]) ** 2 + (ee - head[1]) ** 2 + (dem_true + head[2]) ** 2)
    cam = runner.ctx.model.camera(station.navcam.camera_left)
    fB = cam.fx_px * 0.27
    sd = runner.ctx.settings.terrain.cloud.sigma_disparity_px
    dz = dem - dem_true
    print(f"terrain of sample station {station_id} vs truth (cells {grid.cell_m * 100:.0f} cm, "
          f"visible cells from the true navcams)")
    print(f"{'range m':>9}{'cells':>9}{'coverage':>10}{'median|dz| mm':>15}{'RMSE mm':>9}{'sigma_z mm':>12}{'RMSE/sz':>9}")
    rows = {}
    for lo, hi in BINS:
        m = vis & (r >= lo) & (r < hi)
        have = m & np.isfinite(dem)
        cov = have.sum() / max(m.sum(), 1)
        e = dz[have]
        rmse = float(np.sqrt(np.mean(e**2))) if e.size else float("nan")
        med = float(np.median(np.abs(e))) if e.size else float("nan")
        sz = float(np.median(slant[m] ** 2 * sd / fB)) if m.any() else float("nan")
        rows[f"{lo}-{hi}"] = {"cells": int(m.sum()), "coverage": float(cov), "median_abs_dz_m": med, "rmse_m": rmse,
                              "sigma_z_m": sz, "rmse_over_sigma": rmse / sz}
        print(f"{lo:>4}-{hi:<4}{m.sum():>9}{100 * cov:>9.1f}%{1e3 * med:>15.1f}{1e3 * rmse:>9.1f}{1e3 * sz:>12.1f}"
              f"{rmse / sz:>9.2f}")
    both = np.isfinite(dom) & np.isfinite(alb_true) & vis
    corr = float(np.corrcoef(dom[both], alb_true[both])[0, 1])
    print(f"DOM vs true albedo: correlation {corr:.3f} over {both.sum()} cells")
    print(f"speed: SGBM matching {sgbm_s:.1f} s; whole terrain run {total:.1f} s "
          f"(stereo {stage_s['stereo']:.1f}, cloud {stage_s['cloud']:.1f}, dem {stage_s['dem']:.1f}); "
          f"ratio {total / sgbm_s:.2f} (target <= 1.5)")
    return {"bins": rows, "dom_albedo_corr": corr, "sgbm_s": sgbm_s, "total_s": total, "ratio": total / sgbm_s}


if __name__ == "__main__":
    main(*(sys.argv[1:2] or []))
