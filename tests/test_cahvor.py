"""CAHVOR / CAHVORE against hand-computed cases (Gennery 2001, 2006; Di & Li 2004), round trips, Jacobians, OpenCV."""

import json
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from pipeline.cameras.cahvor import CahvorCamera, CahvoreCamera, cahvor_from_components, from_opencv, to_opencv
from pipeline.cameras.pinhole import PinholeCamera
from tests.conftest import SHARED

MER = SHARED / "real/mer_navcam_sol767_cahvor.json"


def mer_pair():
    d = json.loads(MER.read_text())
    (_, ml), (_, mr) = d["models"].items()
    return (cahvor_from_components("l", "rover", (1024, 1024), ml), cahvor_from_components("r", "rover", (1024, 1024), mr))


def simple(**kw):
    base = dict(name="t", frame="f", width_px=200, height_px=200, C=[0, 0, 0], A=[0, 0, 1], H=[100, 0, 50],
                V=[0, 100, 40], O=[0, 0, 1], R=[0, 0.1, 0])
    base.update(kw)
    return CahvorCamera(**base)


def test_cahvor_hand_case_on_axis_distortion():
    # P = (0.2, 0.1, 1): zeta = 1, lambda = (0.2, 0.1, 0), tau = 0.05, mu = 0.1 * 0.05 = 0.005,
    # p' = (0.201, 0.1005, 1); x = 100*0.201 + 50 = 70.1, y = 100*0.1005 + 40 = 50.05
    assert np.allclose(simple().project([[0.2, 0.1, 1.0]]), [[70.1, 50.05]], atol=1e-12)


def test_cahvor_hand_case_offset_centre_tilted_o_and_r0():
    # C = (1, 2, 3) (only P - C matters); O = (0.6, 0, 0.8); R = (0.01, 0.2, 0)
    # P - C = (0.5, 0.25, 2): zeta = 0.3 + 1.6 = 1.9; lambda = (0.5 - 1.14, 0.25, 2 - 1.52) = (-0.64, 0.25, 0.48)
    # |lambda|^2 = 0.4096 + 0.0625 + 0.2304 = 0.7025; tau = 0.7025 / 3.61 = 0.194598338
    # mu = 0.01 + 0.2 tau = 0.048919668; p' = (0.5, 0.25, 2) + mu lambda = (0.468691413, 0.262229917, 2.023481440)
    # x = (100 * 0.468691413 + 50 * 2.023481440) / 2.023481440 = 73.162625, y = (100 * 0.262229917 + 40 * 2.02348144) / 2.02348144
    cam = simple(C=[1, 2, 3], O=[0.6, 0, 0.8], R=[0.01, 0.2, 0.0])
    tau = 0.7025 / 3.61
    mu = 0.01 + 0.2 * tau
    pd = np.array([0.5, 0.25, 2.0]) + mu * np.array([-0.64, 0.25, 0.48])
    assert abs(pd[0] - 0.468691413) < 1e-8 and abs(pd[2] - 2.023481440) < 1e-8
    expect = [100 * pd[0] / pd[2] + 50, 100 * pd[1] / pd[2] + 40]
    assert np.allclose(cam.project([[1.5, 2.25, 5.0]]), [expect], atol=1e-10)
    assert abs(expect[0] - 73.162625) < 1e-5


def test_cahvore_reduces_to_cahvor():
    for cam in mer_pair():
        e = CahvoreCamera(**cam.__dict__, E=[0, 0, 0], linearity=1.0)
        P = cam.C + cam.unproject(np.random.default_rng(0).uniform(0, 1023, (300, 2))) * 7.0
        assert np.abs(e.project(P) - cam.project(P)).max() < 1e-9


def test_cahvore_hand_case_fisheye():
    # L = 0 (equidistant), E = 0, R = 0, O = A: P = (1, 0, 1) is at theta = 45 deg, chi = theta,
    # p' = (l / chi) O + lambda, so x = hs * chi + hc = 100 * pi/4 + 50
    cam = CahvoreCamera(**simple(R=[0, 0, 0]).__dict__, E=[0, 0, 0], linearity=0.0)
    assert np.allclose(cam.project([[1.0, 0.0, 1.0]]), [[100 * np.pi / 4 + 50, 40.0]], atol=1e-10)


def test_cahvore_hand_case_moving_pupil():
    # L = 1, R = 0, E = (0.1, 0, 0): the ray at theta = 45 deg enters on the axis at
    # Delta = (theta / sin(theta) - 1) * e0 = (1.110720735 - 1) * 0.1 = 0.0110720735 m.
    # P = Delta O + (sin, 0, cos)(theta): chi = tan(theta) = 1, p' = l O + lambda -> x = hs + hc = 150
    cam = CahvoreCamera(**simple(R=[0, 0, 0]).__dict__, E=[0.1, 0.0, 0.0], linearity=1.0)
    th = np.pi / 4
    delta = (th / np.sin(th) - 1.0) * 0.1
    assert abs(delta - 0.0110720735) < 1e-9
    P = np.array([[np.sin(th), 0.0, delta + np.cos(th)]])
    assert np.allclose(cam.project(P), [[150.0, 40.0]], atol=1e-10)
    # and its ray starts there
    assert np.allclose(cam.ray_origins([[150.0, 40.0]]), [[0, 0, delta]], atol=1e-10)
    # without the pupil motion the same point lands elsewhere (a test that can fail)
    cam0 = CahvoreCamera(**simple(R=[0, 0, 0]).__dict__, E=[0, 0, 0], linearity=1.0)
    assert np.abs(cam0.project(P) - [[150.0, 40.0]]).max() > 0.5


def test_label_consistency_mer():
    """hc = A.H, vc = A.V, hs = |A x H|, vs = |A x V|: the axis lands on (hc, vc), H = hs H' + hc A."""
    for cam in mer_pair():
        assert abs(cam.hc - cam.A @ cam.H) < 1e-12 and abs(cam.vs - np.linalg.norm(np.cross(cam.A, cam.V))) < 1e-12
        cahv = replace(cam, R=np.zeros(3))  # the linear part: the axis lands on (hc, vc)
        assert np.allclose(cahv.project(cam.C + cam.A)[0], [cam.hc, cam.vc], atol=1e-9)
        # the radial distortion is about O: a point on O is not displaced
        assert np.allclose(cam.project(cam.C + cam.O), cahv.project(cam.C + cam.O), atol=1e-9)
        assert np.allclose(cam.hs * cam.Hp + cam.hc * cam.A, cam.H, atol=1e-9)
        assert abs(cam.Hp @ cam.A) < 1e-12 and abs(np.linalg.norm(cam.Vp) - 1) < 1e-12
        # a real 1024-px Navcam: about 45 deg field, principal point near the centre
        fov = np.degrees(2 * np.arctan(512 / cam.hs))
        assert 40 < fov < 50 and 400 < cam.hc < 620 and 400 < cam.vc < 620


@pytest.mark.parametrize("lin", [1.0, 0.6, 0.0, -0.4])
def test_round_trip_below_1e_9_px(lin):
    rng = np.random.default_rng(1)
    uv = rng.uniform(-0.5, 1023.5, (2000, 2))
    for cam in mer_pair():
        for c in (cam, CahvoreCamera(**{**cam.__dict__, "R": cam.R * 3}, E=[0.004, 0.01, -0.006], linearity=lin)):
            P = c.ray_origins(uv) + c.unproject(uv) * rng.uniform(0.5, 50, (len(uv), 1))
            err = np.abs(c.project(P) - uv).max()
            assert 0 <= err < 1e-9


def test_jacobians_match_finite_differences():
    l, _ = mer_pair()
    rng = np.random.default_rng(2)
    for c in (l, CahvoreCamera(**l.__dict__, E=[0.004, 0.01, -0.006], linearity=0.5)):
        P = c.C + c.unproject(rng.uniform(0, 1023, (50, 2))) * rng.uniform(1, 20, (50, 1))
        _, J = c.project(P, jacobian=True)
        h = 1e-6
        num = np.stack([(c.project(P + h * e) - c.project(P - h * e)) / (2 * h) for e in np.eye(3)], axis=-1)
        assert np.abs(J - num).max() < 1e-4 * np.abs(J).max()


def test_scaled_keeps_pixel_centre_convention():
    l, _ = mer_pair()
    P = l.C + l.unproject([[100.0, 900.0], [511.5, 511.5]]) * 5
    assert np.allclose(l.scaled(4).project(P), (l.project(P) + 0.5) / 4 - 0.5, atol=1e-10)


def test_opencv_conversion_and_residual():
    l, r = mer_pair()
    for cam in (l, r):
        fit, T = to_opencv(cam)
        assert 0 < fit.rms_px < 0.3 and fit.max_px < 1.5  # Spirit Navcam CAHVOR -> k1,k2,p1,p2
        uv = np.array([[300.0, 700.0], [900.0, 100.0]])
        P_frame = cam.C + cam.unproject(uv) * 6.0
        P_opt = (P_frame - T[:3, 3]) @ T[:3, :3]
        assert np.abs(fit.camera.project(P_opt) - uv).max() < 3 * fit.max_px
    # a pinhole with radial k1, k2 only is exactly a CAHVOR (r1 = k1, r2 = k2, O = A)
    pin = PinholeCamera("p", "p", 1024, 1024, 1200.0, 1201.0, 511.0, 515.0, (-0.01, 0.02, 0.0, 0.0, 0.0))
    back = from_opencv(pin)
    assert back.rms_px < 1e-6 and np.allclose(back.camera.R, [0, -0.01, 0.02], atol=1e-6)
    # tangential terms are not CAHVOR terms: a residual that the conversion reports
    pin_t = PinholeCamera("p", "p", 1024, 1024, 1200.0, 1201.0, 511.0, 515.0, (-0.01, 0.02, 5e-4, -5e-4, 0.0))
    assert 1e-3 < from_opencv(pin_t).rms_px < 1.0


def test_transformed_moves_the_centre_and_turns_every_vector():
    from pipeline.geometry.frames import make_T, rot_z

    c = simple().transformed(make_T(None, [1.0, 2.0, 3.0]), "g")
    assert c.frame == "g" and np.allclose(c.C, [1, 2, 3])
    # the point (0.2, 0.1, 1) of the old frame: mu = 0.1 * 0.05, p' = (0.201, 0.1005, 1): u = 70.1, v = 50.05
    assert np.allclose(c.project([[1.2, 2.1, 4.0]]), [[70.1, 50.05]], atol=1e-12)
    c0 = simple(O=[0.6, 0.0, 0.8], R=[0, 0.2, 0])  # O off the axis: it must turn with the rest
    Rz = rot_z(np.pi / 2)
    P = np.array([[0.2, 0.1, 1.0], [-0.3, 0.25, 2.0], [0.05, -0.4, 1.5]])
    assert np.allclose(c0.transformed(make_T(Rz), "g").project(P @ Rz.T), c0.project(P), atol=1e-10)


@pytest.mark.parametrize("lin", [1.0, -0.4])
def test_cahvore_jacobians_with_strong_pupil_terms(lin):
    c = CahvoreCamera(**simple().__dict__, E=[0.0, 0.5, 0.0], linearity=lin)
    P = np.array([[1.0, 0.0, 1.0], [0.3, -0.2, 1.0], [-0.5, 0.4, 2.0]])
    _, J = c.project(P, jacobian=True)
    h = 1e-6
    num = np.stack([(c.project(P + h * e) - c.project(P - h * e)) / (2 * h) for e in np.eye(3)], axis=-1)
    assert 0 < np.abs(J - num).max() < 1e-6 * np.abs(J).max()


def test_cahvore_refuses_a_point_beyond_its_field():
    c = CahvoreCamera(**simple().__dict__, E=[0.0, 0.0, 0.0], linearity=1.0)
    c.project([[1.0, 0.0, 0.2]])  # 79 deg off the axis: inside
    with pytest.raises(ValueError, match="beyond the model's field"):
        c.project([[1.0, 0.0, -0.2]])  # 101 deg: behind the perspective model's 90 deg


def test_cahvore_label_type_sets_the_linearity():
    comps = dict(C=(0, 0, 0), A=(0, 0, 1), H=(100, 0, 50), V=(0, 100, 40), O=(0, 0, 1), R=(0, 0, 0), E=(0, 0, 0))
    lin = {t: cahvor_from_components("c", "f", (200, 200), {**comps, "T": (t,), "P": (0.3,)}, kind="CAHVORE").linearity
           for t in (1, 2, 3)}
    assert lin == {1: 1.0, 2: 0.0, 3: 0.3}  # perspective, fisheye, general (its parameter P)


def test_unproject_faces_forward_left_of_the_first_pixel_centre():
    # u = -0.25: (V - 40 A) x (H + 0.25 A) = (5025, 0, -10000), which points behind: it is flipped toward +A
    c = simple()
    d = c.unproject([[-0.25, 40.0]])
    assert d[0, 2] > 0 and np.allclose(c.project(d), [[-0.25, 40.0]], atol=1e-9)


def test_cahvor_undistortion_converges_like_newton(monkeypatch):
    """A strongly distorted CAHVOR (R = 0, -0.2, 0.05; the corners up to 65 deg off its axis): five Newton
    steps already give the ray to 1e-9 px (quadratic convergence from k = |lambda'| / zeta); with a wrong derivative
    term (2 r1 for 3 r1, or 4 r2 for 5 r2) five steps leave 0.04 px or more, though sixty still creep there."""
    import pipeline.cameras.cahvor as cahvor

    monkeypatch.setattr(cahvor, "NEWTON_MAX", 5)
    cam = simple(R=[0.0, -0.2, 0.05])
    uv = np.array([[-0.5, -0.5], [199.5, -0.5], [-0.5, 199.5], [199.5, 199.5], [150.0, 20.0], [60.0, 60.0]])
    err = np.abs(cam.project(cam.ray_origins(uv) + cam.unproject(uv) * 7.0) - uv).max()
    assert 0 <= err < 1e-9


def test_image_grid_spans_the_pixel_edges():
    """The fit grid of to_opencv runs from the first pixel's outer edge (-0.5) to the last one's (w - 0.5),
    ``margin_px`` inside it."""
    from pipeline.cameras.cahvor import _image_grid

    g = _image_grid(100, 50, n=3)
    assert np.allclose(np.unique(g[:, 0]), [-0.5, 49.5, 99.5]) and np.allclose(np.unique(g[:, 1]), [-0.5, 24.5, 49.5])
    g = _image_grid(100, 50, n=2, margin_px=2.0)
    assert np.allclose(np.unique(g[:, 0]), [1.5, 97.5]) and np.allclose(np.unique(g[:, 1]), [1.5, 47.5])
