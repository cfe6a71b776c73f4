"""Camera model against OpenCV, and its analytic Jacobian."""

import cv2
import numpy as np

from pipeline.cameras.pinhole import PinholeCamera

CAM = PinholeCamera("t", "t_optical", 2048, 2048, 2383.9, 2390.0, 1020.0, 1030.0, (-0.045, 0.018, 0.001, -0.002, 0.003))


def _pts(n=200, seed=0):
    rng = np.random.default_rng(seed)
    p = np.column_stack([rng.uniform(-0.4, 0.4, n), rng.uniform(-0.4, 0.4, n), np.ones(n)])
    return p * rng.uniform(1.5, 20, n)[:, None]


def test_project_matches_opencv():
    p = _pts()
    ref, _ = cv2.projectPoints(p, np.zeros(3), np.zeros(3), CAM.K, CAM.dist)
    assert np.abs(CAM.project(p) - ref.reshape(-1, 2)).max() < 1e-9


def test_principal_point_and_axes():
    cam = PinholeCamera("t", "f", 2048, 2048, 1000, 1000, 1023.5, 1023.5)
    assert np.allclose(cam.project([[0, 0, 5]]), [[1023.5, 1023.5]])
    assert cam.project([[0.1, 0, 1]])[0, 0] > 1023.5  # +x -> increasing column
    assert cam.project([[0, 0.1, 1]])[0, 1] > 1023.5  # +y -> increasing row


def test_unproject_round_trip():
    p = _pts()
    uv = CAM.project(p)
    rays = CAM.unproject(uv)
    assert np.abs(CAM.project(rays) - uv).max() < 1e-8
    assert np.allclose(rays, p / np.linalg.norm(p, axis=1, keepdims=True), atol=1e-10)


def test_jacobian_matches_finite_differences():
    p = _pts(20)
    _, J = CAM.project(p, jacobian=True)
    h = 1e-6
    for k in range(3):
        d = np.zeros(3)
        d[k] = h
        num = (CAM.project(p + d) - CAM.project(p - d)) / (2 * h)
        assert np.abs(J[:, :, k] - num).max() < 1e-4


def test_scaled_keeps_the_pixel_centre_convention():
    assert np.allclose(CAM.scaled(2).project(_pts(5)), (CAM.project(_pts(5)) + 0.5) / 2 - 0.5)


def test_in_image_edges_are_the_outer_pixel_edges():
    c = PinholeCamera("s", "s_optical", 4, 3, 100.0, 100.0, 1.5, 1.0, (0, 0, 0, 0, 0))  # u in [-0.5, 3.5], v in [-0.5, 2.5]
    uv = [[-0.5, 0], [3.5, 0], [0, -0.5], [0, 2.5], [-0.6, 0], [3.7, 0], [0, -1], [0, 2.6], [0, 3.0]]
    assert c.in_image(uv).tolist() == [True, True, True, True, False, False, False, False, False]
    assert c.in_image([[0.5, 0.5], [0.4, 0.5]], margin_px=1.0).tolist() == [True, False]
    assert PinholeCamera("s", "s_optical", 5, 3, 100.0, 100.0, 2.0, 1.0, (0, 0, 0, 0, 0)).scaled(2).width_px == 2


def test_unproject_converges_like_newton():
    """Strong distortion (k1 -0.3, tangential 0.01) to the image corners: five Newton steps already land within
    1e-6 px (quadratic convergence); a step with a wrong sign or a wrong Jacobian term still creeps there in
    twenty, but not in five."""
    cam = PinholeCamera("t", "t_optical", 2048, 2048, 2000.0, 2000.0, 1024.0, 1024.0, (-0.3, 0.08, 0.01, -0.01, 0.0))
    uv = np.array([[0.0, 0.0], [2047.0, 0.0], [0.0, 2047.0], [2047.0, 2047.0], [1500.0, 300.0], [1024.0, 1024.0]])
    rays = cam.unproject(uv, iterations=5)
    assert np.abs(cam.project(rays) - uv).max() < 1e-6
