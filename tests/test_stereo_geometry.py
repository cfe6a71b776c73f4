"""Rectified pixel + disparity -> 3-D point, by hand-computed cases (pipeline.stereo.points)."""

import numpy as np
import pytest

from pipeline.cameras.pinhole import PinholeCamera
from pipeline.geometry.frames import rot_z
from pipeline.stereo.points import _keeps_stride, disparity_at, pixel_rays, points_at_pixels, triangulate
from pipeline.stereo.rectify import Rectification


def rect(f=100.0, cx=10.0, cy=5.0, B=0.5, size=(20, 12), origin=(0.1, 0.2, 0.3), R1=None):
    R = np.eye(3) if R1 is None else R1
    return Rectification(R, R, f, cx, cy, B, (None, None), (None, None), size, 1, np.array(origin))


def d16(disp):
    """The stored form of a disparity image (px): 16 * d + 1, 0 where invalid."""
    d = np.asarray(disp, float)
    return np.where(np.isfinite(d), np.rint(d * 16) + 1, 0).astype(np.uint16)


def test_pixel_rays_have_unit_rectified_depth_and_turn_with_R1():
    r = rect()
    rays = pixel_rays(r)
    assert rays.shape == (12, 20, 3)
    assert np.allclose(rays[0, 0], [-0.1, -0.05, 1.0]) and np.allclose(rays[5, 10], [0, 0, 1])  # (u - cx) / f
    R1 = rot_z(np.deg2rad(10))
    assert np.allclose(pixel_rays(rect(R1=R1))[0, 0], R1.T @ [-0.1, -0.05, 1.0], atol=1e-6)


def test_triangulate_depth_point_and_sigma():
    r = rect()  # f B = 50
    p, v, u, s = triangulate(r, np.full((12, 20), 25.0, np.float32), None, 0.25, 10.0)  # Z = 50 / 25 = 2
    k = int(np.flatnonzero((v == 0) & (u == 0))[0])
    assert np.allclose(p[k], [-0.1 * 2 + 0.1, -0.05 * 2 + 0.2, 2 + 0.3], atol=1e-6)
    assert np.allclose(s, 4 * 0.25 / 50)  # Z^2 sigma_d / (f B)
    assert len(triangulate(r, np.full((12, 20), 50.0, np.float32), None, 0.25, 1.0)[0]) == 240  # Z = 1: kept at 1 m
    assert len(triangulate(r, np.full((12, 20), np.inf, np.float32), None, 0.25, 10.0)[0]) == 0  # Z = 0


def test_thinning_strides_and_bands():
    assert np.array_equal(_keeps_stride(8), [np.nan, 2, 4, 2, 8, 2, 4, 2], equal_nan=True)
    r = rect()
    _, v, u, _ = triangulate(r, np.full((12, 20), 25.0, np.float32), None, 0.25, 10.0, thin_near_m=(0.0, 10.0))
    assert len(v) == 60 and v.min() == 0 and set(np.unique(v) % 2) == {0} and set(np.unique(u) % 2) == {0}
    _, v, _, _ = triangulate(r, np.full((12, 20), 25.0, np.float32), None, 0.25, 10.0, thin_near_m=(0.5, 10.0))
    assert len(v) == 60  # Z = 2 is beyond the every-4th band (0.5 m)
    # by the surface step: f = 1, B = 1, Z = 1: ratio cell / (per * hypot(Z / f, 0)) = 2, exactly the odd threshold
    _, v, u, _ = triangulate(rect(f=1.0, cx=0.0, cy=0.0, B=1.0, size=(8, 2)), np.ones((2, 8), np.float32), None,
                             0.25, 10.0, thin=(2.0, 1.0))
    assert sorted(u.tolist()) == [0, 2, 4, 6] and set(v.tolist()) == {0}


def test_disparity_at_reads_the_3x3_median_at_the_nearest_pixel():
    disp = np.tile((10 + 0.25 * np.arange(12))[:, None], (1, 20))  # 10 + row / 4
    D = d16(disp)
    assert disparity_at(D, np.array([5.0]), np.array([2.6]))[0] == pytest.approx(10.75)  # row 3: rows 2-4
    flat = d16(np.full((12, 20), 10.0))
    assert np.isnan(disparity_at(flat, np.array([19.0, 0.0]), np.array([5.0, 5.0]))).all()  # no 3x3 at the edge
    assert disparity_at(flat, np.array([1.0]), np.array([5.0]))[0] == pytest.approx(10.0)
    five = np.full((12, 20), 10.0)
    five[4, 4:7] = np.nan
    five[5, 6] = np.nan  # 5 of the 3x3 around (5, 5) are valid: enough
    assert disparity_at(d16(five), np.array([5.0]), np.array([5.0]))[0] == pytest.approx(10.0)
    four = five.copy()
    four[6, 4] = np.nan
    assert np.isnan(disparity_at(d16(four), np.array([5.0]), np.array([5.0]))[0])
    step = np.tile(np.array([10.0, 10.5, 11.0] * 7)[None, :20], (12, 1))  # columns 10, 10.5, 11: spread 1.0
    assert np.isnan(disparity_at(d16(step), np.array([1.0]), np.array([5.0]))[0])  # must agree within < 1 px
    assert disparity_at(d16(step), np.array([1.0]), np.array([5.0]), max_spread_px=1.01)[0] == pytest.approx(10.5)


@pytest.mark.parametrize("deg", [0.0, 10.0])
def test_a_left_pixel_through_the_disparity_is_its_point_whatever_the_rectifying_rotation(deg):
    # a distortion-free left camera equal to the rectified pinhole: pixel (12, 6) looks along (0.02, 0.01, 1);
    # rectification only turns that ray (R1), so at Z = f B / d = 50 / 25 = 2 the point is 2 (0.02, 0.01, 1) + origin
    cam = PinholeCamera("l", "l_optical", 20, 12, 100.0, 100.0, 10.0, 5.0, (0, 0, 0, 0, 0))
    r = rect(R1=rot_z(np.deg2rad(deg)))
    p, ruvd, sigma = points_at_pixels(r, cam, d16(np.full((12, 20), 25.0)), np.array([[12.0, 6.0]]))
    assert np.allclose(p[0], [0.14, 0.22, 2.3], atol=1e-9)
    assert ruvd[0, 2] == 25.0 and np.allclose(ruvd[0, :2], [12, 6]) == (deg == 0.0)
    assert sigma[0] == pytest.approx(4 * 0.25 / 50)


def test_a_pairs_rectified_frame_in_rover_and_in_site(write_rover):
    from pipeline.rover.model import RoverModel
    from pipeline.stereo.points import T_base_rect

    m = RoverModel.load(write_rover())  # the hand-checkable rover of test_kinematics: mscam_optical at zero angles
    r = rect(origin=(0.1, 0.2, 0.3))  # R1 = I: p_left = p_rect + origin
    T = T_base_rect(m, r, "mscam_optical", 0.0, 0.0)
    # p_rect (0, 0, 2) -> p_left (0.1, 0.2, 2.3) -> rover: optical x = rover Y, y = -X, z = Z, plus (1.7, 0.1, 1.4)
    assert np.allclose(T[:3, :3] @ [0, 0, 2.0] + T[:3, 3], [1.5, 0.2, 3.7], atol=1e-12)
    T_site_rover = np.eye(4)
    T_site_rover[:3, 3] = [10.0, 20.0, 30.0]
    Ts = T_base_rect(m, r, "mscam_optical", 0.0, 0.0, T_site_rover)
    assert np.allclose(Ts[:3, :3] @ [0, 0, 2.0] + Ts[:3, 3], [11.5, 20.2, 33.7], atol=1e-12)
    # the mast angles are the pair's: at yaw 90 the camera sits at (1.7, -0.4, 1.1) looking at rover -Y
    T90 = T_base_rect(m, rect(origin=(0.0, 0.0, 0.0)), "mscam_optical", 90.0, 0.0)
    assert np.allclose(T90[:3, 3], [1.7, -0.4, 1.1], atol=1e-12) and np.allclose(T90[:3, 2], [0, -1, 0], atol=1e-12)
