"""Hand-made cases that pin the mast solver where a wrong token only slows it or drops a check (issue 34).

* Newton's 2x2 step: on a problem whose residual is linear in the angles one step is exact; on the real chain
  convergence is quadratic (2 iterations from the naive seed, residual 1e-6 px), which a wrong Jacobian
  term (say an off-diagonal sign) loses while still converging.
* Both limits of both joints: targets built from chosen angles just inside / just outside each limit.
"""

from __future__ import annotations

import numpy as np
import pytest

from pipeline.errors import TargetRefused
from pipeline.inputs.settings import SolverSettings
from pipeline.pointing.newton import newton_solve
from pipeline.pointing.solve import aim_target, solve_batch
from tests.targets_gen import ground_targets


class LinearChain:
    """p_cam = p + M q (M 3x2 constant): a chain whose camera point is linear in the angles."""

    def __init__(self, M):
        self.M = np.asarray(M, float)

    def points(self, p, q, with_jacobian=False):
        pc = p + q @ self.M.T
        return (pc, np.broadcast_to(self.M, (len(p), 3, 2)).copy()) if with_jacobian else pc


class AffineCamera:
    """(u, v) = A p_cam + c: a camera whose pixel is linear in the camera point (z kept > 0 by the test)."""

    def __init__(self, A, c):
        self.A, self.c = np.asarray(A, float), np.asarray(c, float)

    def project(self, pc, jacobian=False):
        uv = pc @ self.A.T + self.c
        return (uv, np.broadcast_to(self.A, (len(pc), 2, 3)).copy()) if jacobian else uv


def test_a_linear_residual_is_solved_in_one_newton_step_exactly():
    # J = A M = [[2, 1], [-1, 3]] (det 7): hand-computed; every off-diagonal term matters
    chain = LinearChain([[1.0, 0.0], [0.0, 1.0], [0.0, 0.0]])
    cam = AffineCamera([[2.0, 1.0, 0.0], [-1.0, 3.0, 0.0]], [100.0, 50.0])
    p = np.array([[0.0, 0.0, 5.0]])
    q_true = np.array([0.3, -0.2])  # (u, v) at q_true: (100 + 0.6 - 0.2, 50 - 0.3 - 0.6) = (100.4, 49.1)
    aim = np.array([100.4, 49.1])
    nb = newton_solve(chain, cam, p, aim, np.zeros((1, 2)), tol_px=1e-9, max_iter=5, max_step_rad=10.0)
    assert nb.converged[0] and nb.iterations[0] == 1
    assert 0 <= nb.residual_px[0] < 1e-12 and np.abs(nb.q[0] - q_true).max() < 1e-12


def test_newton_on_the_chain_converges_quadratically_in_two_iterations(model):
    aim = model.mscam.grid.block(2, 3).centre_px
    P = ground_targets(model, 300, seed=11)
    b = solve_batch(model, P, aim)
    ok = b.ok
    assert ok.mean() > 0.95
    assert np.all(b.iterations[ok] == 2)  # measured: 977 of 977 reachable ground targets of 1000 in 2
    e = [solve_batch(model, P, aim, settings=SolverSettings(tol_px=1e-14, max_iter=k)).residual_px[ok] for k in (1, 2)]
    assert 0 < e[1].max() < 1e-5  # measured 4.6e-6 px (a flipped off-diagonal: 1e-3 px in 3 iterations)
    assert np.all(e[1] <= 1e-4 * e[0] ** 2 + 1e-9)  # e2 / e1^2 measured <= 1e-5 /px: quadratic


def _target_at(model, yaw_deg, pitch_deg, aim, range_m=5.0):
    """The rover-frame point imaged at ``aim`` at range ``range_m`` when the mast is at (yaw, pitch)."""
    ray = model.mscam.unproject(np.asarray(aim, float)[None])[0]
    p_cam = range_m * ray / np.linalg.norm(ray)
    T = model.T("rover", "mscam_optical", yaw_deg, pitch_deg)
    return T[:3, :3] @ p_cam + T[:3, 3]


# limits of zhurong-nominal: yaw [-175, 175], pitch [-80, 80] deg; 3 deg inside / outside each
LIMIT_CASES = {
    "yaw upper": ((172.0, 0.0), (178.0, 0.0)),
    "yaw lower": ((-172.0, 0.0), (-178.0, 0.0)),
    "pitch lower (under the mast head)": ((30.0, -77.0), (30.0, -83.0)),
    "pitch upper": ((30.0, 77.0), (30.0, 83.0)),
}


@pytest.mark.parametrize("case", list(LIMIT_CASES))
def test_both_limits_of_both_joints(case, model):
    assert model.limits_deg("yaw") == (-175.0, 175.0) and model.limits_deg("pitch") == (-80.0, 80.0)
    aim = model.mscam.grid.block(2, 3).centre_px
    (yi, pi_), (yo, po) = LIMIT_CASES[case]
    inside = aim_target(model, _target_at(model, yi, pi_, aim), aim)
    assert abs(inside.yaw_deg - yi) < 1e-3 and abs(inside.pitch_deg - pi_) < 1e-3 and inside.residual_px < 1e-3
    with pytest.raises(TargetRefused) as e:
        aim_target(model, _target_at(model, yo, po, aim), aim)
    assert e.value.check == "joint_limits"
    assert f"yaw {yo:.3f} deg, pitch {po:.3f} deg" in e.value.reason  # the out-of-limits solution it found
    b = solve_batch(model, np.array([_target_at(model, yi, pi_, aim), _target_at(model, yo, po, aim)]), aim)
    assert b.converged.all() and b.within_limits.tolist() == [True, False]
    assert np.abs(b.yaw_deg[0] - yi) < 1e-3 and np.abs(b.pitch_deg[0] - pi_) < 1e-3


def test_a_pitch_range_past_vertical_on_one_side_only_tries_the_flipped_branch(write_rover):
    """Pitch limits [-130, 80], yaw [-30, 30]: a target behind the rover is reachable only over the top
    (yaw 0, pitch -120), the flipped branch of (yaw 180, pitch -60); one limit past 90 deg is enough to try it."""
    def edit(c):
        c["frames"]["mast_yaw"]["joint"].update(limits_deg=[-30, 30])
        c["frames"]["mast_pitch"]["joint"].update(limits_deg=[-130, 80])

    from pipeline.rover.model import RoverModel

    m = RoverModel.load(write_rover(edit=edit))
    aim = m.mscam.grid.block(2, 3).centre_px
    s = aim_target(m, _target_at(m, 0.0, -120.0, aim), aim)
    assert abs(s.yaw_deg) < 1e-3 and abs(s.pitch_deg + 120.0) < 1e-3 and s.residual_px < 1e-3
