"""The rover on the ground and the shared-ground test, by hand-computed cases (pipeline.geometry.ground)."""

import numpy as np
import pytest

from pipeline.geometry.frames import make_T
from pipeline.geometry.ground import camera_range_m, ground_views, rest_on_ground

CORNERS_YZ = np.array([[-1.0, 1.0], [1.0, 1.0], [-1.0, -1.0], [1.0, -1.0]])  # rover (Y right, Z forward) m


def test_on_level_ground_the_rover_stands_upright_above_it():
    g = rest_on_ground(lambda n, e: np.full(np.shape(n), 0.5), 2.0, 3.0, 90.0, CORNERS_YZ)
    R = g.T_site_rover[:3, :3]
    # rover X up = NED (0, 0, -1); Z forward = east; Y = Z x X = south (the right of a rover heading east)
    assert np.allclose(R, [[0, -1, 0], [0, 0, 1], [-1, 0, 0]], atol=1e-12)
    assert np.allclose(g.T_site_rover[:3, 3], [2.0, 3.0, -0.8], atol=1e-12)  # ground 0.5 m up, origin 0.3 m above
    assert g.slope_deg == pytest.approx(0.0, abs=1e-9) and g.rough_m == pytest.approx(0.0, abs=1e-12)


def test_on_a_slope_the_rover_pitches_with_it():
    # the ground rises 0.1 m per metre north: slope atan(0.1) = 5.711 deg; heading north, the nose up
    g = rest_on_ground(lambda n, e: 0.1 * np.asarray(n), 2.0, 3.0, 0.0, CORNERS_YZ, ground_x_m=-0.3)
    s = np.sqrt(1.01)
    up = np.array([-0.1, 0.0, -1.0]) / s
    assert np.allclose(g.T_site_rover[:3, 0], up, atol=1e-12)
    assert np.allclose(g.T_site_rover[:3, 2], np.array([1.0, 0.0, -0.1]) / s, atol=1e-12)  # forward climbs
    assert np.allclose(g.T_site_rover[:3, 3], np.array([2.0, 3.0, -0.2]) + 0.3 * up, atol=1e-12)
    assert g.slope_deg == pytest.approx(np.degrees(np.arctan(0.1)), abs=1e-9)
    assert g.rough_m == pytest.approx(0.0, abs=1e-12)


def test_roughness_is_the_largest_contact_residual_and_unknown_ground_gives_none():
    # the four corners and the centre, one corner 0.4 m up: the plane 0.1 n + 0.1 e + 0.08 (orthogonal design:
    # slopes 0.4 / 4, offset 0.4 / 5) misses that corner and the opposite one by 0.12 m, the others by 0.08 m
    g = rest_on_ground(lambda n, e: np.where((np.asarray(n) > 0) & (np.asarray(e) > 0), 0.4, 0.0), 0.0, 0.0, 0.0,
                       np.vstack([CORNERS_YZ, [0.0, 0.0]]))
    assert g.rough_m == pytest.approx(0.12, abs=1e-12)
    assert rest_on_ground(lambda n, e: np.where(np.asarray(n) > 0, np.nan, 0.0), 0.0, 0.0, 0.0, CORNERS_YZ) is None


def _looking_down_at_origin(height_m: float, tilt_deg: float = 0.0) -> np.ndarray:
    """T_cam_site of a camera ``height_m`` from the site origin, its axis at ``tilt_deg`` from the vertical in
    the north-down plane (south of the point looking north-down), image x = east."""
    t = np.radians(tilt_deg)
    z = np.array([np.sin(t), 0.0, np.cos(t)])  # toward the origin
    x = np.array([0.0, 1.0, 0.0])
    R_site_cam = np.column_stack([x, np.cross(z, x), z])
    return np.linalg.inv(make_T(R_site_cam, -height_m * z))


def test_views_from_above_at_two_heights_differ_in_scale_only():
    X = np.zeros((1, 3))
    a, b = _looking_down_at_origin(2.0), _looking_down_at_origin(4.0)
    assert camera_range_m(b, X) == pytest.approx([4.0], abs=1e-12)
    v = ground_views(a, 1000.0, b, 1000.0, X, near_m=1.0)
    # J = f / range times a rotation: b sees the patch at half the scale, no tilt; weight (1 / 4)^2
    assert v.tilt == pytest.approx([1.0], abs=1e-9) and v.scale == pytest.approx([0.5], abs=1e-12)
    assert v.weight == pytest.approx([1 / 16], abs=1e-12)
    assert not v.matchable(2.0, 1.5)[0] and v.matchable(2.0, 2.5)[0]  # the scale bound, both sides
    assert ground_views(b, 1000.0, a, 1000.0, X, 1.0).scale == pytest.approx([2.0], abs=1e-12)


def test_an_oblique_view_is_tilted_by_one_over_the_cosine_and_ranges_can_be_given():
    X = np.zeros((1, 3))
    v = ground_views(_looking_down_at_origin(2.0), 1000.0, _looking_down_at_origin(2.0, 60.0), 1000.0, X, 4.0)
    # same range, 60 deg from the vertical: singular values 1 and cos 60 = 0.5: tilt 2, scale sqrt(0.5)
    assert v.tilt == pytest.approx([2.0], abs=1e-9) and v.scale == pytest.approx([np.sqrt(0.5)], abs=1e-9)
    assert v.weight == pytest.approx([1.0])  # nearer than near_m: at most 1
    assert v.matchable(2.0 + 1e-6, 1.5)[0] and not v.matchable(1.9, 1.5)[0]
    w = ground_views(_looking_down_at_origin(2.0), 1000.0, _looking_down_at_origin(2.0), 1000.0, X, 1.0,
                     range_a_m=np.array([3.0]), range_b_m=np.array([5.0])).weight
    assert w == pytest.approx([1 / 25], abs=1e-12)  # the farther of the ranges given
