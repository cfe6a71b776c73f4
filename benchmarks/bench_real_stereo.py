"""The real Curiosity Navcam B pair of sol 1431 through rectification and epipolar alignment.

Run: ``python benchmarks/bench_real_stereo.py`` (reads ../shared/real/msl_navcam_pair_sol1431; ~15 s).
Rectifies the pair with the config's left-B and right-B models (msl-curiosity, 256-px definitions upscaled to
the 1024-px frames), then prints per scale (full frame, 2x downsampled): the SIFT matches' vertical disparity
dy = y_left - y_right before and after stages/terrain/epipolar.py's correction (median, |dy| median and p90,
the fitted affine model), measured again on new matches of the corrected pair; and SGBM's valid fraction
(the project's stereo settings, flip pass included, before cleaning) on the pair as rectified and as corrected.
"""

from __future__ import annotations

import sys
import time
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(REPO))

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
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
