"""Forward kinematics: hand-computed cases, pytransform3d cross-checks, Jacobians, exports."""

import numpy as np
import pytest

from pipeline.formats.spice import fk_kernel
from pipeline.geometry.frames import rot_rpy_deg
from pipeline.rover.model import RoverModel


@pytest.fixture
def simple(write_rover):
    return RoverModel.load(write_rover())


def test_zero_pose_by_hand(simple):
    T = simple.T_rover("mscam_optical")
    # offsets add up: base (0.5,0,1) + yaw (1,0,0) + pitch (0.2,0,0.1) + mscam (0,0.1,0.3)
    assert np.allclose(T[:3, 3], [1.7, 0.1, 1.4], atol=1e-12)
    # optical x = rover Y (right), optical y = -X (down), optical z = rover Z (forward)
    assert np.allclose(T[:3, :3], [[0, -1, 0], [1, 0, 0], [0, 0, 1]], atol=1e-12)


def test_yaw_90_by_hand(simple):
    T = simple.T_rover("mscam_optical", yaw_deg=90)
    # head offset (0.2, 0.1, 0.4) in the yaw frame, rotated +90 about X: (0.2, -0.4, 0.1)
    assert np.allclose(T[:3, 3], [1.7, -0.4, 1.1], atol=1e-12)
    assert np.allclose(T[:3, 2], [0, -1, 0], atol=1e-12)  # looks left (rover -Y)


def test_pitch_90_by_hand(simple):
    T = simple.T_rover("mscam_optical", pitch_deg=90)
    # camera offset (0, 0.1, 0.3) in the pitch frame, rotated +90 about Y: (0.3, 0.1, 0)
    assert np.allclose(T[:3, 3], [2.0, 0.1, 1.1], atol=1e-12)
    assert np.allclose(T[:3, 2], [1, 0, 0], atol=1e-12)  # looks up (rover X)


def test_zero_offset_adds_to_the_command(write_rover):
    m0 = RoverModel.load(write_rover(name="a.yaml"))
    m1 = RoverModel.load(write_rover(edit=lambda c: c["frames"]["mast_pitch"]["joint"].update(zero_offset_deg=5.0),
                                     name="b.yaml"))
    assert np.allclose(m1.T_rover("mscam_optical", 10, 20), m0.T_rover("mscam_optical", 10, 25), atol=1e-12)


def _tm_from_model(model, yaw, pitch):
    from pytransform3d.transform_manager import TransformManager

    tm = TransformManager()
    for f in model.frame_names[1:]:
        tm.add_transform(f, model.parent(f), model.T_parent_child(f, yaw, pitch))
    return tm


def test_against_pytransform3d_transform_manager(model):
    rng = np.random.default_rng(7)
    for _ in range(25):
        yaw, pitch = rng.uniform(-175, 175), rng.uniform(-80, 80)
        tm = _tm_from_model(model, yaw, pitch)
        for f in ("mscam_optical", "navcam_left_optical", "navcam_right_optical", "mast_pitch"):
            ours = model.T_rover(f, yaw, pitch)
            ref = tm.get_transform(f, "rover")
            assert np.abs(ours - ref).max() < 1e-12


def test_urdf_export_loads_in_pytransform3d(model):
    from pytransform3d.urdf import UrdfTransformManager

    utm = UrdfTransformManager()
    utm.load_urdf(model.to_urdf())
    rng = np.random.default_rng(3)
    for _ in range(25):
        yaw, pitch = rng.uniform(-175, 175), rng.uniform(-80, 80)
        utm.set_joint("yaw", np.deg2rad(yaw))
        utm.set_joint("pitch", np.deg2rad(pitch))
        for f in ("mscam_optical", "navcam_left_optical"):
            assert np.abs(utm.get_transform(f, "rover") - model.T_rover(f, yaw, pitch)).max() < 1e-9


def test_spice_fk_matrices_are_parent_from_frame(model):
    import re

    text = fk_kernel(model)
    assert text.startswith("KPL/FK")
    m = re.search(r"FRAME_ZHURONG_MSCAM_OPT +=\s*(-?\d+)", text)
    fid = m.group(1)
    vals = re.search(rf"TKFRAME_{fid}_MATRIX +=\s*\( ([^)]*) \)", text).group(1).split()
    M = np.array(vals, float).reshape(3, 3).T  # listed column by column
    assert np.allclose(M, model.T_fixed("mscam_optical")[:3, :3], atol=1e-12)
    assert re.search(rf"TKFRAME_{fid}_RELATIVE +=\s*'ZHURONG_MSCAM'", text)
    assert "FRAME_ZHURONG_MAST_YAW " in text and re.search(r"CLASS +=\s*3", text)


def test_batched_chain_equals_fk_and_its_jacobian(model):
    rng = np.random.default_rng(0)
    n = 64
    P = rng.uniform(-5, 5, (n, 3))
    q = np.deg2rad(np.column_stack([rng.uniform(-175, 175, n), rng.uniform(-80, 80, n)]))
    pc, J = model.mscam_chain.points(P, q, with_jacobian=True)
    for i in range(0, n, 9):
        T = model.T("mscam_optical", "rover", *np.rad2deg(q[i]))
        assert np.allclose(pc[i], T[:3, :3] @ P[i] + T[:3, 3], atol=1e-12)
    h = 1e-7
    for j in range(2):
        d = np.zeros(2)
        d[j] = h
        num = (model.mscam_chain.points(P, q + d) - model.mscam_chain.points(P, q - d)) / (2 * h)
        assert np.abs(J[:, :, j] - num).max() < 1e-6


def test_unknown_frame_names_the_frame(model):
    from pipeline.errors import FrameError

    with pytest.raises(FrameError, match="mast_head"):
        model.T_rover("mast_head")


def test_rpy_of_config_enters_as_urdf(simple, write_rover):
    m = RoverModel.load(write_rover(edit=lambda c: c["frames"]["mscam"].update(rpy_deg=[1, 2, 3]), name="r.yaml"))
    R = m.T_parent_child("mscam")[:3, :3]
    assert np.allclose(R, rot_rpy_deg([1, 2, 3]))


def test_the_batch_chain_is_the_single_chain():
    m = RoverModel.load("zhurong-nominal")
    yaw, pitch = np.array([30.0, -120.0, 0.0]), np.array([-20.0, 10.0, 0.0])
    for frame in ("mscam_optical", "navcam_left_optical"):
        Tb = m.T_rover_batch(frame, yaw, pitch)
        for k in range(3):
            assert np.allclose(Tb[k], m.T_rover(frame, yaw[k], pitch[k]), atol=1e-12)
