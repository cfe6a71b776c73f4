"""Products in their field's tools: SPICE kernels against the rover FK, COG GeoTIFFs against plain ones.

SPICE: a sheet of 64 commands over the whole yaw/pitch range of zhurong-nominal
is written as FK/SCLK/CK/SPK; spiceypy's pxform/spkpos are compared with
RoverModel.T_rover for mscam_optical and both navcam optical frames at every
command.  Baselines measured in the same run: what a SPICE user would get
without the zero frames (the survey misalignment and zero offsets of the
joints left out, as the old FK did) and without the SPK (camera at the rover
origin: the lever arm the paper is about).

GeoTIFF: a DEM-sized float raster written as a COG (overviews, IFDs first) and
as the plain tiled GeoTIFF written before; seconds and bytes of each.

    .venv/bin/python benchmarks/bench_products.py
"""

from __future__ import annotations

import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import rasterio
from scipy.spatial.transform import Rotation

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from pipeline.formats.geotiff import GridSpec, cog_layout_errors, read_geotiff, write_geotiff  # noqa: E402
from pipeline.formats.spice import write_sheet_kernels  # noqa: E402
from pipeline.inputs.settings import Settings  # noqa: E402
from pipeline.products.sheet import build_sheet  # noqa: E402
from pipeline.rover.model import RoverModel  # noqa: E402

FRAMES = ("mscam_optical", "navcam_left_optical", "navcam_right_optical")


def _sheet(model, n: int, seed: int = 0) -> dict:
    """A sheet of n commands at random states inside the joint limits (only the mast states matter here)."""
    from pipeline.inputs.targets import Target
    from stages.aim.plan import plan_targets

    rng = np.random.default_rng(seed)
    ts = []
    for i in range(n):
        a, r, h = rng.uniform(-170, 170), rng.uniform(2.0, 15.0), rng.uniform(-0.5, 4.0)
        ts.append(Target(id=f"t{i:02d}", rover_m=(h, r * np.sin(np.deg2rad(a)), r * np.cos(np.deg2rad(a))),
                         range_m=(1.5, 30.0)))
    cmds, refused = plan_targets(model, ts, None, Settings())
    return build_sheet(station="bench", rover=model, inputs=[], settings=Settings(), rover_pose=None,
                       current_mast_deg=(0, 0), commands=cmds, refused=refused)


def _without_zero_frames(model, f, y, p):
    """T_rover of frame f if the joint frames carried only the joint rotation (no rpy, no zero offset)."""
    T = np.eye(4)
    for fr in model.chain(f):
        Tpc = model.T_parent_child(fr, yaw_deg=y, pitch_deg=p)
        j = model.config.frames[fr].joint
        if j is not None and j.name is not None:
            Tz = model.T_fixed(fr)
            Tj = np.linalg.inv(Tz) @ Tpc
            Tpc = Tj.copy()
            Tpc[:3, 3] = Tz[:3, 3]
        T = T @ Tpc
    return T


def bench_spice(tmp: Path) -> dict:
    model = RoverModel.load("zhurong-nominal")
    sheet = _sheet(model, 64)
    t0 = time.perf_counter()
    k = write_sheet_kernels(sheet, model, tmp / "spice")
    dt = time.perf_counter() - t0
    ang0 = pos0 = 0.0
    for c in sheet["commands"]:
        y, p = c["mast"]["yaw_deg"], c["mast"]["pitch_deg"]
        for f in FRAMES:
            T = model.T_rover(f, y, p)
            Tb = _without_zero_frames(model, f, y, p)
            ang0 = max(ang0, float(np.rad2deg(Rotation.from_matrix(T[:3, :3].T @ Tb[:3, :3]).magnitude())))
            pos0 = max(pos0, float(np.linalg.norm(T[:3, 3])))  # no SPK: the frame origin taken at the rover origin
    n = len(sheet["commands"])
    yaws = [c["mast"]["yaw_deg"] for c in sheet["commands"]]
    print(f"SPICE: {n} commands (yaw {min(yaws):.0f}..{max(yaws):.0f} deg), {len(k.check.frames)} frames, "
          f"kernels written and checked in {dt:.2f} s")
    print(f"  kernels vs RoverModel FK : {k.check.max_angle_deg:.2e} deg, {k.check.max_position_m:.2e} m (bound 1e-9)")
    print(f"  baseline, no zero frames : {ang0:.3f} deg  (ratio {ang0 / max(k.check.max_angle_deg, 1e-300):.1e})")
    print(f"  baseline, no SPK         : {pos0:.3f} m    (ratio {pos0 / max(k.check.max_position_m, 1e-300):.1e})")
    return {"commands": n, "seconds": dt, "max_angle_deg": k.check.max_angle_deg, "max_position_m": k.check.max_position_m,
            "baseline_no_zero_frames_deg": ang0, "baseline_no_spk_m": pos0}


def bench_geotiff(tmp: Path) -> dict:
    grid = GridSpec(-12.0, -12.0, 0.04, 600, 600)  # a 24 m x 24 m DEM at 4 cm
    rng = np.random.default_rng(0)
    dem = np.cumsum(rng.normal(0, 0.002, (600, 600)), axis=0).astype(np.float32)
    dem[:50] = np.nan
    t0 = time.perf_counter()
    cog = write_geotiff(tmp / "cog.tif", dem, grid, nodata=float("nan"), tags={"value": "height_up_m"})
    t_cog = time.perf_counter() - t0
    t0 = time.perf_counter()
    plain = tmp / "plain.tif"
    with rasterio.open(plain, "w", driver="GTiff", width=600, height=600, count=1, dtype="float32", tiled=True,
                       blockxsize=256, blockysize=256, compress="deflate", zlevel=1, predictor=3,
                       transform=grid.transform(), nodata=float("nan")) as ds:
        ds.write(dem[::-1][None])
    t_plain = time.perf_counter() - t0
    t0 = time.perf_counter()
    back, _, _ = read_geotiff(cog)
    t_read = time.perf_counter() - t0
    assert np.array_equal(back, dem, equal_nan=True)
    with rasterio.open(cog) as ds:
        ovr = ds.overviews(1)
        # a local site frame: no CRS, the frame and its metres in the tags (pipeline/formats/geotiff.py)
        crs_ok = ds.crs is None and ds.tags().get("site_frame") == "site" and ds.tags().get("xy_units") == "metre"
    s_cog, s_plain = cog.stat().st_size, plain.stat().st_size
    print(f"GeoTIFF 600x600 float32 DEM: COG {t_cog * 1e3:.0f} ms, {s_cog / 1e6:.2f} MB, overviews {ovr}, "
          f"COG errors {len(cog_layout_errors(cog))}, site frame {'ok' if crs_ok else 'MISSING'}")
    print(f"  baseline plain tiled GTiff: {t_plain * 1e3:.0f} ms, {s_plain / 1e6:.2f} MB, COG errors "
          f"{len(cog_layout_errors(plain))}  (COG / plain: time {t_cog / t_plain:.2f}, size {s_cog / s_plain:.2f}); "
          f"COG read back {t_read * 1e3:.0f} ms")
    return {"cog_s": t_cog, "plain_s": t_plain, "cog_bytes": s_cog, "plain_bytes": s_plain, "overviews": ovr}


def main() -> dict:
    with tempfile.TemporaryDirectory() as d:
        return {"spice": bench_spice(Path(d)), "geotiff": bench_geotiff(Path(d))}


if __name__ == "__main__":
    main()
