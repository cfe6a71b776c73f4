"""Epipolar alignment: the residual row offset of a rectified pair, measured on SIFT matches and corrected."""

import cv2
import numpy as np
import pytest

from pipeline.stereo.rectify import Rectification, rectify_pair, stereo_rectify
from stages.terrain import epipolar as ep
from tests.conftest import SHARED

PAIR = SHARED / "real/msl_navcam_pair_sol1431"


def _identity_rect(w: int, h: int) -> Rectification:
    X, Y = np.meshgrid(np.arange(w, dtype=np.float32), np.arange(h, dtype=np.float32))
    return Rectification(np.eye(3), np.eye(3), 500.0, w / 2, h / 2, 0.4, (X, Y), (X.copy(), Y.copy()), (w, h), 1,
                         np.zeros(3))


def _texture(w=640, h=480, seed=0):
    rng = np.random.default_rng(seed)
    img = cv2.GaussianBlur(rng.uniform(0, 255, (h, w)).astype(np.float32), (0, 0), 2.0)
    img = cv2.normalize(img, None, 10, 245, cv2.NORM_MINMAX)
    return img


def _pair(dy_px: float, disparity_px: float = 12.0):
    """left and a right view of the same texture: features at left (x, y) sit at right (x - d, y - dy)."""
    base = _texture()
    h, w = base.shape
    X, Y = np.meshgrid(np.arange(w, dtype=np.float32), np.arange(h, dtype=np.float32))
    left = base.astype(np.uint8)
    right = cv2.remap(base, X + disparity_px, Y + dy_px, cv2.INTER_LINEAR).astype(np.uint8)
    return left, right


def test_fit_dy_recovers_an_affine_offset_through_outliers():
    rng = np.random.default_rng(1)
    pl = rng.uniform(0, 1000, (400, 2))
    dy = 0.8 + 1e-3 * pl[:, 0] - 5e-4 * pl[:, 1]  # hand model: a = 0.8, b = 1e-3, c = -5e-4
    dy[:40] += rng.uniform(3, 6, 40)  # 10 % mismatches
    pr = pl - np.column_stack([np.full(400, 20.0), dy])
    c, keep = ep.fit_dy(pl, pr)
    assert np.allclose(c, [0.8, 1e-3, -5e-4], atol=1e-9) and not keep[:40].any() and keep[40:].all()


def test_an_aligned_pair_is_left_exactly_as_it_was():
    left, right = _pair(0.0)
    out, al = ep.align_pair(_identity_rect(*left.shape[::-1]), left, right, right)
    assert out is right and not al.corrected and al.n_matches > 200
    assert 0 <= al.model_rms_px < 0.05 and al.median_abs_dy_after_px == al.median_abs_dy_px


def test_a_row_offset_is_measured_and_corrected():
    left, right = _pair(0.6)  # right features 0.6 px higher: dy = y_left - y_right = +0.6
    out, al = ep.align_pair(_identity_rect(*left.shape[::-1]), left, right, right)
    assert al.corrected and 0.55 < al.median_dy_px < 0.65 and 0.55 < al.model_px[0] < 0.65
    assert 0 <= al.median_abs_dy_after_px < 0.05 and out.shape == right.shape and out is not right
    # below the threshold (0.15 px) nothing fires
    l2, r2 = _pair(0.15)
    out2, al2 = ep.align_pair(_identity_rect(*l2.shape[::-1]), l2, r2, r2)
    assert out2 is r2 and not al2.corrected and 0.1 < al2.median_dy_px < 0.2


@pytest.fixture(scope="module")
def real_pair():
    from pipeline.rover.model import RoverModel

    if not PAIR.is_dir():
        pytest.skip(f"the real Navcam pair is not there: {PAIR} (../shared/real beside the repository)")
    m = RoverModel.load("msl-curiosity")
    cl, cr = m.camera("navcam_left_b").upscaled(4), m.camera("navcam_right_b").upscaled(4)
    rect = stereo_rectify(cl, cr, m.T(cr.frame, cl.frame), 1, check=False)
    L = cv2.imread(str(PAIR / "NLB_524534514EDR_F0562034NCAM00280M_.jpeg"), cv2.IMREAD_GRAYSCALE)
    R = cv2.imread(str(PAIR / "NRB_524534514EDR_F0562034NCAM00280M_.jpeg"), cv2.IMREAD_GRAYSCALE)
    lr, rr = rectify_pair(rect, L, R)
    return rect, lr, rr, R


def test_real_sol1431_pair_is_aligned_to_a_third_of_a_pixel(real_pair):
    """Curiosity Navcam B, sol 1431, full frame, rectified with the config's left-B and right-B models:
    the rows disagree by ~1.5 px (models of another epoch); after the correction the new matches agree to 0.1 px."""
    rect, lr, rr, R = real_pair
    assert abs(rect.baseline_m - 0.4232) < 1e-3
    out, al = ep.align_pair(rect, lr, rr, R)
    assert al.n_matches > 300 and 1.3 < al.median_abs_dy_px < 1.8 and -1.8 < al.median_dy_px < -1.3
    assert al.corrected and 0 < al.median_abs_dy_after_px <= 0.3 and al.p90_abs_dy_after_px < 0.5
    # measured independently on the corrected pair
    again, _, _ = ep.measure(lr, out)
    assert 0 <= abs(again.median_dy_px) < 0.1 and again.model_rms_px < 0.2


def test_the_stereo_stage_measures_every_pair_and_corrects_an_offset_pair(mini_build, tmp_path):
    """The mini station as simulated: every pair measured, none corrected (~0.01 px); the same station with its
    right images moved 0.6 px up: the stage corrects every pair and reports it."""
    import shutil

    from pipeline.app.day import make_request, run_stages
    from tests.conftest import MINI_SETTINGS

    st = tmp_path / "A"
    shutil.copytree(mini_build / "A", st, ignore=shutil.ignore_patterns("truth"))
    figs = {}
    for case in ("as_built", "moved"):
        if case == "moved":
            for p in sorted((st / "navcam").glob("*_right.png")):
                img = cv2.imread(str(p), cv2.IMREAD_UNCHANGED)
                M = np.float32([[1, 0, 0], [0, 1, -0.6]])
                cv2.imwrite(str(p), cv2.warpAffine(img, M, img.shape[::-1], flags=cv2.INTER_LINEAR))
        _, log = run_stages(make_request(st, settings_file=MINI_SETTINGS, until="stereo"), tmp_path / f"ws_{case}")
        (stereo,) = [s for s in log["stages"] if s["stage"] == "stereo"]
        figs[case] = stereo["figures"]["epipolar_alignment"]
    assert len(figs["as_built"]) == 3 and not any(a["corrected"] for a in figs["as_built"])
    assert all(0 <= a["model_rms_px"] < 0.05 for a in figs["as_built"])
    for a in figs["moved"]:  # the rectified right rows move by the original's 0.6 px (a pinhole pair, no scale)
        assert a["corrected"] and 0.45 < a["median_dy_px"] < 0.75 and 0 <= a["median_abs_dy_after_px"] < 0.1
    # and the matcher used the corrected images: the moved station's disparities are the as-built ones
    from pipeline.stereo.points import disparity_px

    for pid in ("000", "001", "002"):
        d0, d1 = (disparity_px(np.load(tmp_path / f"ws_{c}" / "stages" / "stereo" / f"disp_{pid}.npy"))
                  for c in ("as_built", "moved"))
        both = np.isfinite(d0) & np.isfinite(d1)
        # corrected: 0.7-1.9 % of the matches move by more than 0.25 px (SGBM's own, pixel-locked: 0.1-0.3 %; the
        # sub-pixel refinement follows the right image's extra interpolation); matched on the moved rows: 6-13 %
        assert both.mean() > 0.8 and 0 <= np.mean(np.abs(d0 - d1)[both] > 0.25) < 0.03
    # the features stage rectifies the pair as the stereo stage matched it: the right image with the correction
    from pipeline.inputs.station import Station
    from pipeline.products.features import FeatureMaker
    from pipeline.products.keypoints import FeatureParams
    from pipeline.rover.model import RoverModel
    from pipeline.run.workspace import Workspace
    from stages.terrain.epipolar import align_pair

    station, ws = Station.open(st), Workspace(tmp_path / "ws_moved")
    fm = FeatureMaker(station, ws, RoverModel.load(st / "rover.yaml"), FeatureParams())
    for pid in ("000", "001", "002"):
        lr, rr = fm.rectify(pid)
        plain_l, plain_r = rectify_pair(fm.rectifier, station.read_image(pid, "left", raw=True),
                                        station.read_image(pid, "right", raw=True))
        fixed, al = align_pair(fm.rectifier, plain_l, plain_r, station.read_image(pid, "right", raw=True))
        assert al.corrected and np.array_equal(lr, plain_l) and np.array_equal(rr, fixed)
        assert not np.array_equal(rr, plain_r)


def test_a_wide_pair_is_measured_on_a_summed_copy_in_full_pixels():
    base = _texture(2400, 600, seed=2)  # 2400 px wide: measured on a 3x3 area-averaged copy
    h, w = base.shape
    X, Y = np.meshgrid(np.arange(w, dtype=np.float32), np.arange(h, dtype=np.float32))
    left = base.astype(np.uint8)
    right = cv2.remap(base, X + 30.0, Y + 0.9, cv2.INTER_LINEAR).astype(np.uint8)
    al, pl, pr = ep.measure(left, right)
    assert al.n_matches > 100 and 0.8 < al.median_dy_px < 1.0 and 0.8 < al.model_px[0] + al.model_px[2] * 300 < 1.0
    assert 29.0 < np.median(pl[:, 0] - pr[:, 0]) < 31.0  # disparities in full pixels too
