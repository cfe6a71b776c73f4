"""The pose graph (GTSAM behind pipeline/traverse/graph.py): the tangent-order mapping on a one-edge graph
computed by hand, and a two-path loop whose fused estimate is the inverse-covariance-weighted mean."""

from __future__ import annotations

import ast

import numpy as np
import pytest

from pipeline.geometry.frames import make_T, rot_x, rot_z
from pipeline.traverse.graph import Between, from_gtsam_cov, solve, to_gtsam_cov
from tests.conftest import REPO

STIFF = 1e-12  # variance of an axis held (practically) exact


def test_one_edge_graph_gives_the_edge_covariance_in_the_project_order():
    """Station a exact at the origin; b measured 10 m north of a, turned 90 deg (heading) and rolled 0.5 rad, with an anisotropic
    covariance in a's axes: 2 mrad about north, 0.5 mrad about down, 3 cm north, 1 cm east, 2 cm down.

    By hand: b's pose is the edge and b's covariance, in the project's order and site axes, the edge's own.  Read
    in GTSAM's body order without the mapping (or with the rotation transposed), the sigmas would differ."""
    R = rot_z(np.pi / 2) @ rot_x(0.5)
    assert not np.allclose(R**2, (R**2).T)  # R and R^T move a diagonal covariance differently
    Z = make_T(R, [10.0, 0.0, 0.0])
    Cz = np.diag([2e-3**2, STIFF, 0.5e-3**2, 0.03**2, 0.01**2, 0.02**2])
    s = solve(["a", "b"], np.eye(4), np.eye(6) * STIFF, [Between("a", "b", Z, Cz)], {"a": np.eye(4), "b": np.eye(4)})
    assert np.allclose(s.poses["b"], Z, atol=1e-9)
    sig = np.sqrt(np.diag(s.covs["b"]))
    assert np.allclose(sig, np.sqrt(np.diag(Cz)), rtol=2e-3, atol=2e-5)
    # what GTSAM keeps internally is in b's body axes, rotation first: the site north sigma (3 cm) is along
    # body axis R^T e_north
    xi = to_gtsam_cov(Z, s.covs["b"])
    assert np.allclose(np.diag(xi)[3:], (R.T**2) @ np.diag(Cz)[3:], rtol=2e-3, atol=1e-9)
    assert np.allclose(from_gtsam_cov(Z, xi), s.covs["b"])


def test_a_heading_prior_swings_the_next_station_by_its_lever():
    """The first station's heading sigma 1 deg, all else exact; b 10 m ahead (north) by an exact edge: b's east
    sigma is 10 m x 1 deg = 0.1745 m and its heading sigma 1 deg (hand-computed)."""
    C0 = np.eye(6) * STIFF
    C0[2, 2] = np.deg2rad(1.0) ** 2
    Z = make_T(None, [10.0, 0.0, 0.0])
    s = solve(["a", "b"], np.eye(4), C0, [Between("a", "b", Z, np.eye(6) * 1e-8)], {"a": np.eye(4), "b": Z})
    sig = np.sqrt(np.diag(s.covs["b"]))
    assert sig[4] == pytest.approx(10 * np.deg2rad(1.0), rel=1e-3)
    assert sig[2] == pytest.approx(np.deg2rad(1.0), rel=1e-3)
    assert 0 < sig[3] < 1e-3  # along the lever nothing


def test_two_paths_fuse_to_the_inverse_covariance_weighted_mean():
    """a exact; b measured directly (path 1: ta +- Sa) and through c (path 2: a->c, c->b, covariances adding).
    Rotations exact: the translations are linear, so b = (Sa^-1 + Sb^-1)^-1 (Sa^-1 ta + Sb^-1 tb)."""
    ta, Sa = np.array([10.0, 0.2, 0.0]), np.diag([0.04, 0.09, 0.01])
    t_ac, S_ac = np.array([5.0, 3.0, 0.1]), np.diag([0.02, 0.01, 0.004])
    t_cb, S_cb = np.array([5.3, -2.6, -0.05]), np.diag([0.03, 0.02, 0.002])

    def C(S):
        c = np.eye(6) * STIFF
        c[3:, 3:] = S
        return c

    edges = [Between("a", "b", make_T(None, ta), C(Sa)), Between("a", "c", make_T(None, t_ac), C(S_ac)),
             Between("c", "b", make_T(None, t_cb), C(S_cb))]
    s = solve(["a", "b", "c"], np.eye(4), np.eye(6) * STIFF, edges,
              {"a": np.eye(4), "b": make_T(None, ta), "c": make_T(None, t_ac)})
    tb, Sb = t_ac + t_cb, S_ac + S_cb
    W = np.linalg.inv(np.linalg.inv(Sa) + np.linalg.inv(Sb))
    fused = W @ (np.linalg.solve(Sa, ta) + np.linalg.solve(Sb, tb))
    assert 0 < np.abs(fused - ta).max()  # the two paths disagree, so the test can tell
    assert np.allclose(s.poses["b"][:3, 3], fused, atol=1e-6)
    assert np.allclose(s.covs["b"][3:, 3:], W, rtol=1e-3, atol=1e-9)
    assert s.error_after < s.error_before


def test_gtsam_is_imported_by_the_adapter_alone():
    users = []
    for f in [*(REPO / "pipeline").rglob("*.py"), *(REPO / "stages").rglob("*.py")]:
        for node in ast.walk(ast.parse(f.read_text())):
            names = [a.name for a in node.names] if isinstance(node, ast.Import) else \
                [node.module or ""] if isinstance(node, ast.ImportFrom) else []
            if any(n.split(".")[0] == "gtsam" for n in names):
                users.append(str(f.relative_to(REPO)))
    assert users == ["pipeline/traverse/graph.py"]


def test_the_dense_marginals_equal_gtsams(monkeypatch):
    """When GTSAM's Cholesky refuses a badly conditioned graph, the covariance comes from the dense inverse of the
    linearised information: on a well-conditioned loop both ways give the same joint covariance."""
    import pipeline.traverse.graph as g

    Z1, Z2 = make_T(rot_z(0.5) @ rot_x(0.2), [5.0, 1.0, 0.0]), make_T(rot_z(-0.3), [4.0, -2.0, 0.1])
    C = np.diag([1e-4, 2e-4, 3e-4, 0.01, 0.02, 0.03])
    edges = [Between("a", "b", Z1, C), Between("b", "c", Z2, 2 * C), Between("a", "c", Z1 @ Z2, 3 * C)]
    args = (["a", "b", "c"], np.eye(4), np.eye(6) * 1e-6, edges, {"a": np.eye(4), "b": Z1, "c": Z1 @ Z2})
    ref = solve(*args)
    assert ref.marginals == "gtsam.Marginals"

    def refuse(*a):
        raise RuntimeError("Indeterminate linear system")

    monkeypatch.setattr(g.gtsam, "Marginals", refuse)
    dense = solve(*args)
    assert dense.marginals.startswith("dense")
    assert 0 < np.abs(ref.joint).max() and np.allclose(dense.joint, ref.joint, rtol=1e-6, atol=1e-12)
