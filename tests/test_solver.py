"""Mast solvers: accuracy bands on seeded targets, the paper's method, choice of solution, refusals."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from pipeline.errors import TargetRefused
from pipeline.pointing.naive import naive_angles_rad
from pipeline.pointing.paper import paper_solve
from pipeline.pointing.solve import aim_target, solve_batch
from pipeline.rover.model import RoverModel
from tests.targets_gen import ground_targets


@pytest.fixture(scope="module")
def aim_px(model):
    return model.mscam.grid.block(2, 3).centre_px


def _pixel(model, p, yaw, pitch):
    T = model.T("mscam_optical", "rover", yaw, pitch)
    return model.mscam.project((T[:3, :3] @ p + T[:3, 3])[None])[0]


def test_1000_ground_targets_within_001px_in_6_iterations(model, aim_px):
    P = ground_targets(model, 1000, seed=11)
    b = solve_batch(model, P, aim_px)
    reach = b.ok
    assert reach.mean() > 0.95  # all but the wedge behind the yaw limits
    assert b.residual_px[reach].max() < 0.01
    assert b.iterations[reach].max() <= 6
    # independent check through the 4x4 forward kinematics
    for i in np.flatnonzero(reach)[::50]:
        assert np.hypot(*(_pixel(model, P[i], b.yaw_deg[i], b.pitch_deg[i]) - aim_px)) < 0.01


def test_unreachable_are_behind_the_yaw_limits(model, aim_px):
    P = ground_targets(model, 1000, seed=11)
    b = solve_batch(model, P, aim_px)
    bad = ~b.ok
    # what fails is only the wedge behind the rover beyond +-175 deg yaw
    assert np.all(np.abs(b.yaw_deg[bad]) > 170)


def test_scalar_solver_agrees_with_batch(model, aim_px):
    P = ground_targets(model, 20, seed=5)
    b = solve_batch(model, P, aim_px)
    for i in np.flatnonzero(b.ok):
        s = aim_target(model, P[i], aim_px)
        assert abs(s.yaw_deg - b.yaw_deg[i]) < 1e-6 and abs(s.pitch_deg - b.pitch_deg[i]) < 1e-6
        assert s.residual_px < 1e-3


def test_paper_method_converges_to_the_same_solution(model, aim_px):
    P = ground_targets(model, 40, seed=2, r_max=12)
    for p in P:
        try:
            s = aim_target(model, p, aim_px)
        except TargetRefused:
            continue
        r = paper_solve(model, p, aim_px, eps_px=0.01)
        assert r.converged
        assert abs(np.rad2deg(r.pitch_rad) - s.pitch_deg) < 2e-3
        assert abs(((np.rad2deg(r.yaw_rad) - s.yaw_deg + 180) % 360) - 180) < 2e-3
        assert r.iterations >= s.iterations


def test_naive_misses_near_targets_by_many_pixels(model, aim_px):
    p = np.array([-0.3, 0.5, 3.0])
    yaw, pitch = np.rad2deg(naive_angles_rad(model, p, aim_px)[0])
    miss = np.hypot(*(_pixel(model, p, yaw, pitch) - aim_px))
    assert miss > 20  # camera offset and misalignments: tens of pixels at 2-3 m


@settings(max_examples=60, deadline=None)
@given(u=st.floats(100, 1948), v=st.floats(100, 1948), r=st.floats(2.0, 14.0), th=st.floats(-2.8, 2.8))
def test_any_aim_pixel(model, u, v, r, th):
    axis = model.T_rover("mast_yaw")[:3, 3]
    p = np.array([-0.3, axis[1] + r * np.sin(th), axis[2] + r * np.cos(th)])
    s = aim_target(model, p, (u, v))
    assert np.hypot(*(_pixel(model, p, s.yaw_deg, s.pitch_deg) - (u, v))) < 1e-3


def test_nearest_solution_to_current_state(write_rover):
    # with yaw limits wider than 360 deg two commands give the same pose
    m = RoverModel.load(write_rover(edit=lambda c: c["frames"]["mast_yaw"]["joint"].update(limits_deg=[-270, 270])))
    aim = m.mscam.grid.block(2, 3).centre_px
    p = np.array([-0.3, 0.5, -4.0])  # behind the rover, slightly right
    a = aim_target(m, p, aim, current_deg=(150, 0))
    b = aim_target(m, p, aim, current_deg=(-150, 0))
    assert a.yaw_deg > 0 and b.yaw_deg < 0
    assert abs(a.yaw_deg - b.yaw_deg - 360) < 1e-6
    assert a.alternatives and b.alternatives


def test_refuse_outside_joint_limits(model, aim_px):
    axis = model.T_rover("mast_yaw")[:3, 3]
    with pytest.raises(TargetRefused) as e:
        aim_target(model, axis + [-1.8, 0.0, -5.0], aim_px)  # straight behind: yaw 180
    assert e.value.check == "joint_limits" and "yaw" in e.value.reason


def test_refuse_behind_camera(model, aim_px):
    head = model.T_rover("mast_pitch")[:3, 3]
    with pytest.raises(TargetRefused) as e:
        aim_target(model, head, aim_px)  # on the pitch axis: behind the MSCam at any angle
    assert e.value.check == "behind_camera"


def test_refuse_nearer_than_min_range(model, aim_px):
    cam = model.T_rover("mscam_optical")
    p = cam[:3, 3] + 1.0 * cam[:3, 2]  # 1 m in front of the lens
    with pytest.raises(TargetRefused) as e:
        aim_target(model, p, aim_px)
    assert e.value.check == "min_range" and "1.5" in e.value.reason


def test_refuse_no_convergence(model, aim_px):
    from pipeline.inputs.settings import SolverSettings

    with pytest.raises(TargetRefused) as e:
        aim_target(model, [-0.3, 2.0, 6.0], aim_px, settings=SolverSettings(tol_px=1e-3, max_iter=1))
    assert e.value.check == "convergence"
