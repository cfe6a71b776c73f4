"""Stereo rectification from the camera models: the real Spirit Navcam CAHVOR pair, pinholes, CAHVORE."""

import json
from pathlib import Path

import cv2
import numpy as np
import pytest

from pipeline.cameras.cahvor import CahvoreCamera, cahvor_from_components
from pipeline.stereo.rectify import rectify_points, stereo_rectify
from tests.conftest import SHARED

MER = SHARED / "real/mer_navcam_sol767_cahvor.json"


def mer_pair():
    d = json.loads(MER.read_text())
    (_, ml), (_, mr) = d["models"].items()
    return (cahvor_from_components("l", "rover", (1024, 1024), ml), cahvor_from_components("r", "rover", (1024, 1024), mr))


def test_real_mer_pair_epipolar_rows_agree():
    cl, cr = mer_pair()
    for s in (1, 4):
        rect = stereo_rectify(cl, cr, np.eye(4), downscale=s)  # both models are in the same rover frame
        assert 0.19 < rect.baseline_m < 0.21  # Spirit Navcam baseline, about 0.20 m
        assert 1150 / s < rect.f_px < 1250 / s
        assert rect.residual.n_points > 300 and 0 <= rect.residual.rms_px < 1e-6
    # points seen by both eyes: same rectified row, disparity gives back the depth
    rect = stereo_rectify(cl, cr, np.eye(4))
    rng = np.random.default_rng(0)
    uv = rng.uniform(100, 900, (200, 2))
    P = cl.C + cl.unproject(uv) * rng.uniform(2, 20, (200, 1))
    a = rectify_points(rect, cl, "left", uv)
    b = rectify_points(rect, cr, "right", cr.project(P))
    assert np.abs(a[:, 1] - b[:, 1]).max() < 1e-6
    Z = rect.f_px * rect.baseline_m / (a[:, 0] - b[:, 0])
    z_true = (P - rect.origin_left_m) @ rect.R1[2]
    assert np.abs(Z - z_true).max() < 1e-6
    # without the CAHVOR distortion the rows would not agree (the test can fail)
    from dataclasses import replace

    b0 = rectify_points(rect, replace(cr, R=np.zeros(3)), "right", cr.project(P))
    assert np.abs(a[:, 1] - b0[:, 1]).max() > 0.05


def test_maps_invert_rectify_points():
    cl, cr = mer_pair()
    rect = stereo_rectify(cl, cr, np.eye(4), downscale=2)
    cl2 = cl.scaled(2)
    uv = np.array([[100.3, 200.7], [256.0, 256.0], [400.2, 50.9]])
    ru = rectify_points(rect, cl2, "left", uv)
    mx, my = rect.maps_left
    back = np.array([[cv2.getRectSubPix(m, (1, 1), tuple(p.astype(np.float32)))[0, 0] for m in (mx, my)] for p in ru])
    assert np.abs(back - uv).max() < 0.02


def _opencv_rectification(a, b, T):
    """OpenCV's stereoRectify of a pinhole pair: the independent reference (R1, f, cx, cy, baseline)."""
    from types import SimpleNamespace

    R1, R2, P1, P2, *_ = cv2.stereoRectify(a.K, a.dist, b.K, b.dist, (a.width_px, a.height_px), T[:3, :3].copy(),
                                           T[:3, 3].reshape(3, 1).copy(), flags=cv2.CALIB_ZERO_DISPARITY, alpha=0)
    return SimpleNamespace(R1=R1, f_px=float(P1[0, 0]), cx_px=float(P1[0, 2]), cy_px=float(P1[1, 2]),
                           baseline_m=float(-P2[0, 3] / P2[0, 0]), size=(a.width_px, a.height_px))


def test_pinhole_pair_matches_the_opencv_path(model):
    a, b = model.camera("navcam_left"), model.camera("navcam_right")
    rect = stereo_rectify(a, b, model.T(b.frame, a.frame), downscale=2)
    ref = _opencv_rectification(a.scaled(2), b.scaled(2), model.T(b.frame, a.frame))
    assert abs(rect.baseline_m - ref.baseline_m) < 1e-9 and 0 <= rect.residual.rms_px < 1e-6
    # the same rectified frame up to a rotation about the baseline: the row of a point is the same up to f and cy
    P = np.array([[0.4, 0.6, 9.0]])
    a2, b2 = a.scaled(2), b.scaled(2)
    T = model.T(b.frame, a.frame)
    ul, ur = a2.project(P), b2.project(P @ T[:3, :3].T + T[:3, 3])
    pl, pr = rectify_points(rect, a2, "left", ul), rectify_points(rect, b2, "right", ur)
    Pref = np.array([[ref.f_px, 0, ref.cx_px], [0, ref.f_px, ref.cy_px], [0, 0, 1.0]])
    ref_l = cv2.undistortPoints(ul.reshape(-1, 1, 2), a2.K, a2.dist, R=ref.R1, P=Pref).reshape(2)
    R2 = cv2.stereoRectify(a2.K, a2.dist, b2.K, b2.dist, ref.size, T[:3, :3].copy(), T[:3, 3].reshape(3, 1).copy(),
                           flags=cv2.CALIB_ZERO_DISPARITY, alpha=0)[1]
    ref_r = cv2.undistortPoints(ur.reshape(-1, 1, 2), b2.K, b2.dist, R=R2, P=Pref).reshape(2)

    def tri(R1, f, cx, cy, B, l, r):
        Z = f * B / (l[0] - r[0])
        return R1.T @ (np.array([(l[0] - cx) / f, (l[1] - cy) / f, 1.0]) * Z)

    ours = tri(rect.R1, rect.f_px, rect.cx_px, rect.cy_px, rect.baseline_m, pl[0], pr[0]) + rect.origin_left_m
    theirs = tri(ref.R1, ref.f_px, ref.cx_px, ref.cy_px, ref.baseline_m, ref_l, ref_r)
    assert np.abs(ours - P[0]).max() < 1e-6 and np.abs(theirs - P[0]).max() < 1e-4
    assert abs(pl[0, 1] - pr[0, 1]) < 1e-9 and abs(ref_l[1] - ref_r[1]) < 1e-3


def test_cahvore_pair_residual_is_reported():
    cl, cr = mer_pair()
    el = CahvoreCamera(**cl.__dict__, E=[0.01, 0.02, -0.01], linearity=0.8)
    er = CahvoreCamera(**cr.__dict__, E=[0.01, 0.02, -0.01], linearity=0.8)
    rect = stereo_rectify(el, er, np.eye(4), downscale=4)
    # non-central: rectified for points at infinity, a small row disagreement at 2-20 m
    assert 1e-6 < rect.residual.rms_px < 0.5


def test_the_stereo_stage_rectifies_pinholes_like_opencv_and_cahvor_from_the_models(model):
    from pipeline.stereo.rectify import rectify_pair_models

    a, b = model.camera("navcam_left"), model.camera("navcam_right")
    T = model.T(b.frame, a.frame)
    rect = rectify_pair_models(a, b, T, 2)
    ref = _opencv_rectification(a.scaled(2), b.scaled(2), T)
    assert np.allclose(rect.R1, ref.R1, atol=1e-12) and abs(rect.f_px - ref.f_px) < 1e-9
    assert 0 <= rect.residual.rms_px < 1e-6
    cl, cr = mer_pair()
    r2 = rectify_pair_models(cl, cr, np.eye(4), 4)
    assert r2.residual.rms_px < 1e-6 and abs(r2.baseline_m - 0.2003) < 1e-3


def test_matching_images_are_8_bit_at_the_rectifications_scale():
    from types import SimpleNamespace

    from pipeline.stereo.rectify import matching_image, to_u8

    assert to_u8(np.array([[0x1234, 0xFFFF]], np.uint16)).tolist() == [[0x12, 0xFF]]  # the high byte
    assert to_u8(np.array([[0.0, 0.5, 1.2, -0.1]])).tolist() == [[0, 128, 255, 0]]  # rint(255 x), clipped
    img = np.array([[10, 20, 30, 50], [30, 40, 70, 90]], np.uint8)
    half = SimpleNamespace(scale=2, size=(2, 1))
    assert matching_image(half, img).tolist() == [[25, 60]]  # the 2 x 2 means
    assert matching_image(SimpleNamespace(scale=1, size=(4, 2)), img) is img


def test_rectify_pair_remaps_both_images_and_leaves_a_missing_side_out():
    from types import SimpleNamespace

    from pipeline.stereo.rectify import rectify_pair

    h, w = 3, 4
    u, v = np.meshgrid(np.arange(w, dtype=np.float32), np.arange(h, dtype=np.float32))
    img = (np.arange(h * w, dtype=np.uint16).reshape(h, w) * 256 * 10)  # 8-bit values 0, 10, ..., 110
    rect = SimpleNamespace(scale=1, size=(w, h), maps_left=(u, v), maps_right=(u + 1.5, v))
    left, right = rectify_pair(rect, img, img)
    assert left.dtype == np.uint8 and left.tolist() == (np.arange(12).reshape(3, 4) * 10).tolist()
    # shifted 1.5 px: bilinear between the columns, 0 beyond the image
    assert right[:, 0].tolist() == [15, 55, 95] and right[:, 3].tolist() == [0, 0, 0]
    assert rectify_pair(rect, img, None)[1] is None


def test_the_rectification_of_a_rovers_pair_has_its_baseline_along_x(model):
    from pipeline.stereo.rectify import rectification

    rect = rectification(model, "navcam_left", "navcam_right", 2)
    # the nominal navcams sit 0.27 m apart, the right one on the left camera's +x (image right)
    assert rect.baseline_m == pytest.approx(0.27, abs=1e-12) and rect.scale == 2 and rect.size == (1024, 1024)
    assert rect.R1[0] @ [1.0, 0.0, 0.0] > 0.999
