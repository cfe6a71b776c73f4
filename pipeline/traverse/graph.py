"""The pose graph of a traverse, solved with GTSAM (the one module that imports it).

Unknowns: every station's ``T_site_rover`` (``gtsam.Pose3``).  Factors: a prior on the first station (its
telemetry defines the site frame), and a ``BetweenFactorPose3`` per edge (each drive's odometry, each
registration between two stations that share ground, consecutive or not).  Levenberg-Marquardt, then the
marginal covariance of every station.

Conventions.  GTSAM's Pose3 tangent is ``xi = [omega, v]`` (rotation first, then translation), a *right*
perturbation in the body frame: ``T = T_est * Exp(xi)``, so to first order ``R = R_est exp(omega)`` and
``t = t_est + R_est v``.  The project's covariances (:data:`~pipeline.traverse.uncertain.COV_ORDER`) are a
*left* perturbation in the outer frame's axes: ``R = exp(d) R_est``, ``t = t_est + d_t``.  Hence
``d = R_est omega`` and ``d_t = R_est v``: ``cov_project = A cov_gtsam A^T`` with ``A = blockdiag(R_est, R_est)``,
and the inverse map for the noise models of the factors.
"""

from __future__ import annotations

from dataclasses import dataclass

import gtsam
import numpy as np


@dataclass(frozen=True)
class Between:
    """A measured ``T_i_j`` (station j's rover in station i's rover frame) with its covariance (project order,
    in i's rover axes)."""

    i: str
    j: str
    T_i_j: np.ndarray
    cov6: np.ndarray


@dataclass
class Solved:
    poses: dict[str, np.ndarray]  # T_site_rover per station
    covs: dict[str, np.ndarray]  # 6x6, project order, site axes
    joint: np.ndarray  # (6n, 6n) joint covariance of all stations in ``order``, project order, site axes
    error_before: float
    error_after: float
    iterations: int
    marginals: str = "gtsam.Marginals"  # how the covariances were computed


def _A(R: np.ndarray) -> np.ndarray:
    A = np.zeros((6, 6))
    A[:3, :3] = A[3:, 3:] = R
    return A


def to_gtsam_cov(T: np.ndarray, cov6: np.ndarray) -> np.ndarray:
    """Project covariance of pose ``T`` -> GTSAM tangent covariance at ``T``."""
    A = _A(T[:3, :3].T)
    return A @ cov6 @ A.T


def from_gtsam_cov(T: np.ndarray, cov_xi: np.ndarray) -> np.ndarray:
    """GTSAM tangent covariance at ``T`` -> project covariance of ``T``."""
    A = _A(T[:3, :3])
    return A @ cov_xi @ A.T


def _pose3(T: np.ndarray) -> gtsam.Pose3:
    return gtsam.Pose3(np.asarray(T, float))


def _noise(T: np.ndarray, cov6: np.ndarray, floor: float = 1e-10):
    c = to_gtsam_cov(T, cov6)
    c = 0.5 * (c + c.T) + floor * np.eye(6)  # an exact constraint as a very stiff one
    return gtsam.noiseModel.Gaussian.Covariance(c)


def _graph(order: list[str], T_site_first: np.ndarray, cov_first: np.ndarray, edges: list[Between],
           poses: dict[str, np.ndarray]):
    """(key per station, the factor graph: the first station's prior and every edge, the values ``poses``)."""
    key = {sid: k for k, sid in enumerate(order)}
    graph = gtsam.NonlinearFactorGraph()
    graph.add(gtsam.PriorFactorPose3(key[order[0]], _pose3(T_site_first), _noise(T_site_first, cov_first)))
    for e in edges:
        graph.add(gtsam.BetweenFactorPose3(key[e.i], key[e.j], _pose3(e.T_i_j), _noise(e.T_i_j, e.cov6)))
    values = gtsam.Values()
    for sid in order:
        values.insert(key[sid], _pose3(poses[sid]))
    return key, graph, values


def solve(order: list[str], T_site_first: np.ndarray, cov_first: np.ndarray, edges: list[Between],
          initial: dict[str, np.ndarray], max_iterations: int = 100) -> Solved:
    """Every station's pose in site and its marginal covariance (project order).

    ``order``: the stations (the first carries the prior ``T_site_first`` +- ``cov_first``); ``initial``: a
    starting pose per station (e.g. the odometry chain)."""
    key, graph, values = _graph(order, T_site_first, cov_first, edges, initial)
    params = gtsam.LevenbergMarquardtParams()
    params.setMaxIterations(max_iterations)
    params.setRelativeErrorTol(1e-12)
    params.setAbsoluteErrorTol(1e-14)
    opt = gtsam.LevenbergMarquardtOptimizer(graph, values, params)
    result = opt.optimize()
    poses = {sid: result.atPose3(key[sid]).matrix() for sid in order}
    keys = gtsam.KeyVector([key[sid] for sid in order])
    try:
        full = gtsam.Marginals(graph, result).jointMarginalCovariance(keys).fullMatrix()
        how = "gtsam.Marginals"
    except RuntimeError:  # GTSAM's Cholesky finds the system too poorly conditioned (stiff and loose edges mixed)
        full, how = _dense_covariance(graph, result, [key[sid] for sid in order]), "dense inverse of the information"
    A = np.zeros((6 * len(order), 6 * len(order)))
    for k, sid in enumerate(order):
        A[6 * k:6 * k + 6, 6 * k:6 * k + 6] = _A(poses[sid][:3, :3])
    joint = A @ full @ A.T  # the blocks in the order of ``keys``
    covs = {sid: joint[6 * k:6 * k + 6, 6 * k:6 * k + 6] for k, sid in enumerate(order)}
    return Solved(poses, covs, joint, float(graph.error(values)), float(graph.error(result)), int(opt.iterations()),
                  how)


def _dense_covariance(graph, result, keys: list[int]) -> np.ndarray:
    """The joint covariance (GTSAM tangent order, ``keys`` in order) as the inverse of the information matrix of
    the graph linearised at ``result`` (dense; a traverse has at most a few hundred stations)."""
    ordering = gtsam.Ordering()
    for k in keys:
        ordering.push_back(k)
    H, _ = graph.linearize(result).hessian(ordering)
    H = 0.5 * (H + H.T)
    w, V = np.linalg.eigh(H)
    return (V / w) @ V.T


def joint_marginal(order: list[str], T_site_first: np.ndarray, cov_first: np.ndarray, edges: list[Between],
                   poses: dict[str, np.ndarray], pair: tuple[str, str]) -> np.ndarray:
    """The 12x12 joint covariance of the two stations ``pair`` (project order, site axes; ``pair[0]``'s block
    first), GTSAM's ``Marginals.jointMarginalCovariance`` of the graph :func:`solve` builds, linearised at the
    solved ``poses`` (T_site_rover per station) -- not re-optimised.  The correlation of the two poses (the
    chain they share) is in it: the covariance of their relative pose follows from it exactly (to first order)."""
    key, graph, values = _graph(order, T_site_first, cov_first, edges, poses)
    ks = [key[pair[0]], key[pair[1]]]
    try:
        full = gtsam.Marginals(graph, values).jointMarginalCovariance(gtsam.KeyVector(ks)).fullMatrix()
    except RuntimeError:  # as in solve: too poorly conditioned for GTSAM's Cholesky
        full = _dense_covariance(graph, values, list(range(len(order))))
        idx = np.r_[6 * ks[0]:6 * ks[0] + 6, 6 * ks[1]:6 * ks[1] + 6]
        full = full[np.ix_(idx, idx)]
    A = np.zeros((12, 12))
    A[:6, :6] = _A(poses[pair[0]][:3, :3])
    A[6:, 6:] = _A(poses[pair[1]][:3, :3])
    return A @ full @ A.T
