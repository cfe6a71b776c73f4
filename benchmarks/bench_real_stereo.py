"""The real Curiosity Navcam B pair of sol 1431 through rectification and epipolar alignment.

Run: ``python benchmarks/bench_real_stereo.py`` (reads ../shared/real/msl_navcam_pair_sol1431; ~15 s).
Rectifies the pair with the config's left-B and right-B models (msl-curiosity, 256-px definitions upscaled to
the 1024-px frames), then prints per scale (full frame, 2x downsampled): the SIFT matches' vertical disparity
dy = y_left - y_right before and after stages/terrain/epipolar.py's correction (median, |dy| median and p90,
the fitted affine model), measured again on new matches of the corrected pair; and SGBM's valid fraction
(the project's stereo settings, flip pass included, before cleaning) on the pair as rectified and as corrected.
Then the pair as a station archive (pipeline.tools.labels.real_pair: no label, so the mast angles are
estimated) through the day's stereo, cloud and DEM stages (5 cm cells to 40 m), and the DEM's coverage per
range bin inside the left camera's horizontal field (+-22.5 deg about the rover's forward axis).
"""

from __future__ import annotations

import sys
import time
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(REPO))

import tempfile  # noqa: E402

import cv2  # noqa: E402
import numpy as np  # noqa: E402

from pipeline.inputs.settings import StereoSettings  # noqa: E402
from pipeline.rover.model import RoverModel  # noqa: E402
from pipeline.stereo.rectify import rectify_pair, stereo_rectify  # noqa: E402
from stages.terrain import epipolar as ep  # noqa: E402
from stages.terrain.stereo import match, sgbm  # noqa: E402

PAIR = REPO.parent / "shared" / "real" / "msl_navcam_pair_sol1431"
LEFT, RIGHT = "NLB_524534514EDR_F0562034NCAM00280M_.jpeg", "NRB_524534514EDR_F0562034NCAM00280M_.jpeg"


def main() -> int:
    if not (PAIR / LEFT).is_file():
        print(f"missing: {PAIR / LEFT} (the real data is read from ../shared/real beside the project)", file=sys.stderr)
        return 2
    m = RoverModel.load("msl-curiosity")
    cl, cr = m.camera("navcam_left_b").upscaled(4), m.camera("navcam_right_b").upscaled(4)
    T = m.T(cr.frame, cl.frame)
    L = cv2.imread(str(PAIR / LEFT), cv2.IMREAD_GRAYSCALE)
    R = cv2.imread(str(PAIR / RIGHT), cv2.IMREAD_GRAYSCALE)
    print(f"sol 1431 Navcam B pair {L.shape[1]}x{L.shape[0]}; models: msl-curiosity navcam_left_b (reference "
          f"temperature) and navcam_right_b, upscaled(4); baseline {np.linalg.norm(T[:3, 3]):.4f} m")
    for scale in (1, 2):
        t0 = time.perf_counter()
        rect = stereo_rectify(cl, cr, T, scale, check=False)
        lr, rr = rectify_pair(rect, L, R)
        fixed, al = ep.align_pair(rect, lr, rr, R)
        again, _, _ = ep.measure(lr, fixed)
        a, b, c = al.model_px
        print(f"\nscale 1/{scale} ({rect.size[0]} px, rectified px), {time.perf_counter() - t0:.1f} s")
        print(f"  before: {al.n_matches} matches, dy median {al.median_dy_px:+.3f}, |dy| median "
              f"{al.median_abs_dy_px:.3f}, p90 {al.p90_abs_dy_px:.3f}; model dy = {a:+.3f} {b:+.2e} x {c:+.2e} y "
              f"(rms {al.model_rms_px:.3f}) -> {'corrected' if al.corrected else 'not corrected'} "
              f"(threshold {ep.THRESHOLD_PX} px)")
        print(f"  after:  |dy| median {al.median_abs_dy_after_px:.3f}, p90 {al.p90_abs_dy_after_px:.3f} "
              f"(new matches of the corrected pair: {again.n_matches}, dy median {again.median_dy_px:+.3f}, "
              f"residual model rms {again.model_rms_px:.3f})")
        s = StereoSettings()
        mt = sgbm(s, scale)
        for name, right in (("as rectified", rr), ("corrected", fixed)):
            d = match(mt, lr, right, s)
            inside = lr > 0
            print(f"  SGBM ({name}): valid on {np.isfinite(d)[inside].mean():.1%} of the rectified left image")
    dem_coverage()
    return 0


SETTINGS = """terrain:
  stereo: {min_disparity_px: 0, num_disparities_px: 64}
  cloud: {max_range_m: 40.0}
  grid: {half_extent_m: 40.0, max_range_m: 40.0, cell_m: 0.05}
"""
BINS_M = ((5, 10), (10, 12), (12, 15), (15, 20), (20, 25), (25, 30), (30, 40))


def dem_coverage() -> None:
    from pipeline.app.day import make_request, run_stages
    from pipeline.formats.geotiff import read_geotiff
    from pipeline.tools.labels.real_pair import import_real_pair

    with tempfile.TemporaryDirectory(prefix="real_pair-") as tmp:
        tmp = Path(tmp)
        t0 = time.perf_counter()
        r = import_real_pair(PAIR / LEFT, PAIR / RIGHT, tmp / "station", sol=1431, station_id="sol1431")
        e = r.estimated
        print(f"\nstation archive (no label): azimuth {e.azimuth_deg:.2f}, elevation {e.elevation_deg:.2f}, rover roll "
              f"{e.rover_roll_deg:.2f} deg estimated (ground plane: {e.plane_inlier_fraction:.0%} of {e.n_points} "
              f"points, rms {e.plane_rms_m:.3f} m), {time.perf_counter() - t0:.1f} s")
        (tmp / "settings.yaml").write_text(SETTINGS)
        t0 = time.perf_counter()
        _, log = run_stages(make_request(tmp / "station", until="dem", settings_file=tmp / "settings.yaml"), tmp / "ws")
        figs = {s["stage"]: s["figures"] for s in log["stages"]}
        al = figs["stereo"]["epipolar_alignment"][0]
        print(f"stereo, cloud, dem in {time.perf_counter() - t0:.1f} s; stereo valid {figs['stereo']['valid_fraction'][0]:.1%}"
              f" (epipolar |dy| {al['median_abs_dy_px']:.2f} -> {al['median_abs_dy_after_px']:.2f} px, corrected "
              f"{al['corrected']}); DEM {figs['dem']['valid_cells']} valid cells")
        dem, g, _ = read_geotiff(tmp / "ws" / "stages" / "dem" / "dem.tif")
        d = dem[0] if dem.ndim == 3 else dem
        N, E = np.meshgrid(g.north, g.east, indexing="ij")
        rng, bearing = np.hypot(N, E), np.degrees(np.arctan2(E, N))
        valid = np.isfinite(d)
        print("  range bin      coverage  median height (m, up, site frame: the rover origin at 0)")
        for a, b in BINS_M:
            ring = (rng >= a) & (rng < b) & (np.abs(bearing) < 22.5)
            h = d[ring & valid]
            print(f"  {a:4.0f}-{b:<4.0f} m   {(valid & ring).sum() / ring.sum():7.1%}   "
                  f"{np.median(h) if h.size else float('nan'):+.2f}")


if __name__ == "__main__":
    raise SystemExit(main())
