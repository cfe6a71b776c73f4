"""Poses and points with covariance, in the project's one convention (the displacement's, SPEC §7).

A pose ``T_a_b`` (4x4) carries a 6x6 covariance over ``[rotation (rad), translation (m)]``, a left
perturbation in frame ``a``'s axes: ``R = exp(skew(d_rot)) R_est``, ``t = t_est + d_t``.  A point carries a
3x3 covariance (m^2) in its frame's axes.  First-order propagation through composition and inversion.
"""

from __future__ import annotations

import numpy as np

from pipeline.geometry.frames import invert_T, skew

#: the order of a 6x6 pose covariance everywhere in the traverse
COV_ORDER = ("rot_x_rad", "rot_y_rad", "rot_z_rad", "x_m", "y_m", "z_m")


def compose(T1: np.ndarray, C1: np.ndarray, T2: np.ndarray, C2: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``T1 @ T2`` and its covariance (T1, T2 independent): d = d1 + R1 d2, dt = dt1 + R1 dt2 - skew(R1 t2) d1."""
    R1 = T1[:3, :3]
    J1 = np.eye(6)
    J1[3:, :3] = -skew(R1 @ T2[:3, 3])
    J2 = np.zeros((6, 6))
    J2[:3, :3] = J2[3:, 3:] = R1
    return T1 @ T2, J1 @ C1 @ J1.T + J2 @ C2 @ J2.T


def invert(T: np.ndarray, C: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``inv(T)`` and its covariance: d' = -R^T d, dt' = -R^T skew(t) d - R^T dt."""
    R, t = T[:3, :3], T[:3, 3]
    J = np.zeros((6, 6))
    J[:3, :3] = -R.T
    J[3:, :3] = -R.T @ skew(t)
    J[3:, 3:] = -R.T
    return invert_T(T), J @ C @ J.T


def transform_point(T: np.ndarray, C: np.ndarray, p: np.ndarray, Cp: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``T @ p`` and its 3x3 covariance (pose and point independent): dp = dt - skew(R p) d + R dp_b."""
    R = T[:3, :3]
    q = R @ np.asarray(p, float)
    J = np.hstack([-skew(q), np.eye(3)])
    return q + T[:3, 3], J @ C @ J.T + R @ Cp @ R.T


def relative(T_a: np.ndarray, T_b: np.ndarray, C_b: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``inv(T_a) @ T_b`` with ``T_a`` exact and ``T_b`` of covariance ``C_b`` (in the common frame's axes): the
    relative pose and its covariance in ``T_a``'s axes (e.g. a displacement posed against a fixed station)."""
    Ra = T_a[:3, :3]
    A = np.zeros((6, 6))
    A[:3, :3] = A[3:, 3:] = Ra.T
    return invert_T(T_a) @ T_b, A @ C_b @ A.T


def pose_cov(position_sigma_m: float, heading_sigma_deg: float, attitude_sigma_deg: float) -> np.ndarray:
    """A telemetry pose's 6x6 covariance in site (NED) axes: tilt sigma about N and E, heading about D,
    the position sigma on each axis."""
    a, h = np.deg2rad(attitude_sigma_deg), np.deg2rad(heading_sigma_deg)
    return np.diag([a * a, a * a, h * h, *(3 * [position_sigma_m**2])])


def odometry_prior(T_site_prev: np.ndarray, C_drive_site: np.ndarray, T_tel_prev: np.ndarray,
                   T_tel_new: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Where a new station is before it is registered: the previous station's corrected pose ``T_site_prev``
    composed with the drive's odometry (the relative telemetry ``inv(T_tel_prev) T_tel_new``), never the new
    station's absolute telemetry (it carries every earlier drive's drift).  ``C_drive_site``: the drive's
    covariance as the new station's telemetry states it (site axes of the telemetry); returned in the corrected
    site axes, the previous pose taken as exact (it defines the frame the new one is measured in)."""
    Z, C = relative(T_tel_prev, T_tel_new, C_drive_site)
    return compose(T_site_prev, np.zeros((6, 6)), Z, C)
