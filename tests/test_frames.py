"""Frame conventions pinned by hand-computed cases (SPEC §2)."""

import numpy as np
import pytest

from pipeline.geometry.frames import (
    R_FRD_ROVER,
    T_site_rover_from_pose,
    hpr_deg_from_T_site_rover,
    invert_T,
    make_T,
    rot_rpy_deg,
    rot_x,
    rot_y,
    rot_z,
    rpy_deg_from_matrix,
    transform_points,
)


def test_elementary_rotations_are_right_handed():
    # +90 about Z takes X to Y; about X takes Y to Z; about Y takes Z to X
    assert np.allclose(rot_z(np.pi / 2) @ [1, 0, 0], [0, 1, 0])
    assert np.allclose(rot_x(np.pi / 2) @ [0, 1, 0], [0, 0, 1])
    assert np.allclose(rot_y(np.pi / 2) @ [0, 0, 1], [1, 0, 0])


def test_urdf_rpy_order_is_z_then_y_then_x():
    R = rot_rpy_deg([90, 0, 90])  # roll 90 then yaw 90 (fixed axes): X->X->Y, Y->Z->Z
    assert np.allclose(R @ [1, 0, 0], [0, 1, 0])
    assert np.allclose(R @ [0, 1, 0], [0, 0, 1])
    rng = np.random.default_rng(1)
    for _ in range(50):
        rpy = rng.uniform([-180, -89, -180], [180, 89, 180])
        assert np.allclose(rpy_deg_from_matrix(rot_rpy_deg(rpy)), rpy, atol=1e-9)


def test_T_a_b_maps_b_to_a_and_composes_left_to_right():
    T_a_b = make_T(rot_z(np.pi / 2), [1, 0, 0])
    T_b_c = make_T(None, [0, 2, 0])
    p_c = np.array([0.0, 0.0, 3.0])
    p_b = transform_points(T_b_c, p_c)
    assert np.allclose(p_b, [0, 2, 3])
    assert np.allclose(transform_points(T_a_b, p_b), [1 - 2, 0, 3])
    assert np.allclose(transform_points(T_a_b @ T_b_c, p_c), [-1, 0, 3])
    assert np.allclose(invert_T(T_a_b) @ T_a_b, np.eye(4))


def test_rover_axes_from_frd():
    # rover X = up = -D, Y = right, Z = forward
    assert np.allclose(R_FRD_ROVER @ [1, 0, 0], [0, 0, -1])
    assert np.allclose(R_FRD_ROVER @ [0, 1, 0], [0, 1, 0])
    assert np.allclose(R_FRD_ROVER @ [0, 0, 1], [1, 0, 0])
    assert np.isclose(np.linalg.det(R_FRD_ROVER), 1.0)


def test_level_rover_heading_north():
    T = T_site_rover_from_pose([10, 20, -1], 0, 0, 0)
    assert np.allclose(transform_points(T, [0, 0, 1]), [11, 20, -1])  # forward = north
    assert np.allclose(transform_points(T, [0, 1, 0]), [10, 21, -1])  # right = east
    assert np.allclose(transform_points(T, [1, 0, 0]), [10, 20, -2])  # up = -down


def test_heading_east_pitch_up_roll_right():
    T = T_site_rover_from_pose([0, 0, 0], 90, 0, 0)
    assert np.allclose(T[:3, :3] @ [0, 0, 1], [0, 1, 0])  # forward = east
    assert np.allclose(T[:3, :3] @ [0, 1, 0], [-1, 0, 0])  # right = south
    s, c = np.sin(np.deg2rad(10)), np.cos(np.deg2rad(10))
    T = T_site_rover_from_pose([0, 0, 0], 0, 10, 0)  # nose up 10 deg
    assert np.allclose(T[:3, :3] @ [0, 0, 1], [c, 0, -s])
    T = T_site_rover_from_pose([0, 0, 0], 0, 0, 10)  # right side down 10 deg
    assert np.allclose(T[:3, :3] @ [0, 1, 0], [0, c, s])


def test_pose_round_trip_and_rejects_non_finite():
    T = T_site_rover_from_pose([1, 2, 3], 123.0, -4.0, 7.5)
    pos, hpr = hpr_deg_from_T_site_rover(T)
    assert np.allclose(pos, [1, 2, 3]) and np.allclose(hpr, [123.0, -4.0, 7.5])
    with pytest.raises(ValueError):
        T_site_rover_from_pose([np.nan, 0, 0], 0, 0, 0)


def test_rpy_at_gimbal_lock_puts_everything_in_yaw():
    # pitch +90: Ry(90) Rx(r) = Rz(-r) Ry(90), so Rz(y) Ry(90) Rx(r) is yaw y - r; pitch -90: yaw y + r
    assert np.allclose(rpy_deg_from_matrix(rot_rpy_deg([20, 90, 50])), [0, 90, 30], atol=1e-9)
    assert np.allclose(rpy_deg_from_matrix(rot_rpy_deg([20, -90, 50])), [0, -90, 70], atol=1e-9)
    assert np.allclose(rpy_deg_from_matrix(rot_rpy_deg([0, 90, 30])), [0, 90, 30], atol=1e-9)
