"""Rigid motion from 3-D-3-D correspondences: a 4-DoF RANSAC and a weighted 6-DoF fit with its covariance.

The new station's points ``p`` (rover frame) map onto the previous station's
points ``q`` (site) by ``q = R p + t`` with ``R = R_site_rover``.  The IMU gives
pitch and roll, so the RANSAC samples only heading and translation: two
correspondences make a hypothesis.  Tolerances grow with each point's stereo
sigma (z^2 sigma_d / (f B)), so near and far points count alike.
Rotation perturbations are left ones in site axes: ``R = exp(skew(d)) R0``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial.transform import Rotation

from pipeline.geometry.frames import R_FRD_ROVER, make_T, rot_x, rot_y, skew


@dataclass
class MotionPrior:
    """Where the odometry puts the new station, and how far hypotheses may stray from it."""

    heading_rad: float
    pitch_rad: float
    roll_rad: float
    t: np.ndarray  # rover origin in site (m)
    max_heading_rad: float
    max_offset_m: float


def level_rotation(pitch_rad: float, roll_rad: float) -> np.ndarray:
    """R_site_rover without its heading: Ry(pitch) Rx(roll) R_frd_rover."""
    return rot_y(pitch_rad) @ rot_x(roll_rad) @ R_FRD_ROVER


def rot_z_batch(psi: np.ndarray) -> np.ndarray:
    c, s = np.cos(psi), np.sin(psi)
    R = np.zeros((len(psi), 3, 3))
    R[:, 0, 0], R[:, 0, 1], R[:, 1, 0], R[:, 1, 1], R[:, 2, 2] = c, -s, s, c, 1.0
    return R


def ransac_4dof(p: np.ndarray, q: np.ndarray, sigma: np.ndarray, prior: MotionPrior, iters: int, k: float,
                rng: np.random.Generator, chunk: int = 250) -> tuple[np.ndarray | None, np.ndarray]:
    """Best (T_site_rover, inlier mask) over ``iters`` two-point hypotheses of heading + translation.

    A correspondence is an inlier when |R p + t - q| < k sigma + 1 cm.  Hypotheses
    farther from ``prior`` than its bounds are not scored.
    """
    n = len(p)
    if n < 2:
        return None, np.zeros(n, bool)
    L = level_rotation(prior.pitch_rad, prior.roll_rad)
    pl = p @ L.T  # levelled: q = Rz(psi) pl + t
    tol = k * sigma + 0.01
    i = rng.integers(0, n, iters)
    j = rng.integers(0, n, iters)
    dq, dp = q[i] - q[j], pl[i] - pl[j]
    hlen_p, hlen_q = np.hypot(dp[:, 0], dp[:, 1]), np.hypot(dq[:, 0], dq[:, 1])
    # a usable sample: distinct, long enough horizontally, and rigid (same length in both stations)
    ok = (i != j) & (hlen_p > 0.3) & (np.abs(np.linalg.norm(dq, axis=1) - np.linalg.norm(dp, axis=1)) < tol[i] + tol[j])
    psi = np.arctan2(dq[:, 1], dq[:, 0]) - np.arctan2(dp[:, 1], dp[:, 0])
    Rz = rot_z_batch(psi)
    t = 0.5 * ((q[i] + q[j]) - np.einsum("hab,hb->ha", Rz, pl[i] + pl[j]))
    dpsi = (psi - prior.heading_rad + np.pi) % (2 * np.pi) - np.pi
    ok &= (np.abs(dpsi) <= prior.max_heading_rad) & (np.linalg.norm(t - prior.t, axis=1) <= prior.max_offset_m)
    hyp = np.flatnonzero(ok)
    best_score, best = -1.0, None
    for c0 in range(0, len(hyp), chunk):
        h = hyp[c0:c0 + chunk]
        r = np.linalg.norm(np.einsum("hab,nb->hna", Rz[h], pl) + t[h][:, None, :] - q[None], axis=2)
        # MSAC: inliers score by how well they fit, outliers not at all
        score = np.sum(np.clip(1.0 - (r / tol[None]) ** 2, 0, None), axis=1)
        m = int(np.argmax(score))
        if score[m] > best_score:
            best_score, best = float(score[m]), h[m]
    if best is None:
        return None, np.zeros(n, bool)
    R = Rz[best] @ L
    T = make_T(R, t[best])
    inl = np.linalg.norm(p @ R.T + t[best] - q, axis=1) < tol
    return T, inl


def fit_rigid(p: np.ndarray, q: np.ndarray, w: np.ndarray) -> np.ndarray:
    """T minimising sum w |R p + t - q|^2 (weighted Kabsch, scipy's align_vectors)."""
    w = w / w.sum()
    mp, mq = w @ p, w @ q
    R, _ = Rotation.align_vectors(q - mq, p - mp, weights=w)
    R = R.as_matrix()
    return make_T(R, mq - R @ mp)


def refine_rigid(T: np.ndarray, p: np.ndarray, q: np.ndarray, sigma: np.ndarray, k: float, rounds: int = 4):
    """Re-fit on the inliers with weights 1/sigma^2 and re-classify; (T, inlier mask)."""
    tol = k * sigma + 0.01
    inl = np.linalg.norm(p @ T[:3, :3].T + T[:3, 3] - q, axis=1) < tol
    for _ in range(rounds):
        if inl.sum() < 3:
            break
        T = fit_rigid(p[inl], q[inl], 1.0 / sigma[inl] ** 2)
        new = np.linalg.norm(p @ T[:3, :3].T + T[:3, 3] - q, axis=1) < tol
        if np.array_equal(new, inl):
            break
        inl = new
    return T, inl


def mahalanobis2(T: np.ndarray, p: np.ndarray, q: np.ndarray, cov_p: np.ndarray, cov_q: np.ndarray) -> np.ndarray:
    """Squared Mahalanobis distance of |R p + t - q| under both points' 3x3 covariances (p: rover, q: site)."""
    R = T[:3, :3]
    e = p @ R.T + T[:3, 3] - q
    C = cov_q + R @ cov_p @ R.T
    return np.einsum("ni,ni->n", e, np.linalg.solve(C, e[:, :, None])[:, :, 0])


def refine_rigid_cov(T: np.ndarray, p: np.ndarray, q: np.ndarray, cov_p: np.ndarray, cov_q: np.ndarray, k: float,
                     rounds: int = 4):
    """Like :func:`refine_rigid` with full stereo covariances: inliers have Mahalanobis distance < k."""
    inl = mahalanobis2(T, p, q, cov_p, cov_q) < k * k
    for _ in range(rounds):
        if inl.sum() < 3:
            break
        w = 3.0 / np.trace(cov_q[inl] + cov_p[inl], axis1=1, axis2=2)
        T = fit_rigid(p[inl], q[inl], w)
        new = mahalanobis2(T, p, q, cov_p, cov_q) < k * k
        if np.array_equal(new, inl):
            break
        inl = new
    return T, inl


def rigid_covariance(T: np.ndarray, p: np.ndarray, q: np.ndarray, sigma: np.ndarray) -> np.ndarray:
    """6x6 covariance of [left rotation (rad), translation (m)] of a fit with isotropic point sigmas.

    Scaled by the reduced chi-square when it exceeds 1.
    """
    Rp = p @ T[:3, :3].T
    r = Rp + T[:3, 3] - q
    W = 1.0 / sigma**2
    J = np.zeros((len(p), 3, 6))
    J[:, :, :3] = -np.array([skew(v) for v in Rp])
    J[:, :, 3:] = np.eye(3)
    H = np.einsum("n,nai,naj->ij", W, J, J)
    chi2 = float(np.sum(W * np.sum(r * r, axis=1)))
    s2 = max(1.0, chi2 / max(1, 3 * len(p) - 6))
    return np.linalg.pinv(H) * s2
