"""Rotations, homogeneous transforms and the rover pose (SPEC §2).

Conventions (pinned by tests/test_frames.py):

* ``T_a_b`` is a 4x4 homogeneous matrix mapping coordinates in frame ``b`` to
  frame ``a``: ``p_a = T_a_b @ p_b``.  Compose left to right:
  ``T_site_rover @ T_rover_x = T_site_x``.
* ``site``: X north, Y east, Z down (NED), metres.
* ``rover``: X up, Y right, Z forward, metres.  FRD body (forward, right,
  down) relates by rover X = -D, Y = R, Z = F.
* Telemetry attitude: heading, pitch, roll in degrees, aerospace Z-Y-X Euler
  angles of FRD relative to ``site``: R_site_frd = Rz(heading) Ry(pitch) Rx(roll).
* URDF rpy: Rot(rpy) = Rz(yaw) Ry(pitch) Rx(roll) (fixed axes X, Y, Z).
"""

from __future__ import annotations

import numpy as np

#: R_frd_rover: rover axes expressed in FRD.  Columns are rover X, Y, Z in FRD.
#: rover X = up = -D, rover Y = right = R, rover Z = forward = F.
R_FRD_ROVER = np.array(
    [
        [0.0, 0.0, 1.0],  # F component of (X, Y, Z)_rover
        [0.0, 1.0, 0.0],  # R component
        [-1.0, 0.0, 0.0],  # D component
    ]
)


def rot_x(angle_rad: float) -> np.ndarray:
    """Active rotation about X by ``angle_rad`` (right-handed), 3x3."""
    c, s = np.cos(angle_rad), np.sin(angle_rad)
    return np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])


def rot_y(angle_rad: float) -> np.ndarray:
    """Active rotation about Y by ``angle_rad`` (right-handed), 3x3."""
    c, s = np.cos(angle_rad), np.sin(angle_rad)
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


def rot_z(angle_rad: float) -> np.ndarray:
    """Active rotation about Z by ``angle_rad`` (right-handed), 3x3."""
    c, s = np.cos(angle_rad), np.sin(angle_rad)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def skew(a: np.ndarray) -> np.ndarray:
    """Cross-product matrix: ``skew(a) @ b == np.cross(a, b)``."""
    return np.array([[0.0, -a[2], a[1]], [a[2], 0.0, -a[0]], [-a[1], a[0], 0.0]])


def rot_axis_angle(axis: np.ndarray, angle_rad: float) -> np.ndarray:
    """Rodrigues rotation about unit ``axis`` by ``angle_rad``, 3x3."""
    a = np.asarray(axis, dtype=float)
    k = skew(a)
    return np.eye(3) + np.sin(angle_rad) * k + (1.0 - np.cos(angle_rad)) * (k @ k)


def rot_rpy_deg(rpy_deg) -> np.ndarray:
    """URDF fixed-axis rpy in degrees: Rz(yaw) Ry(pitch) Rx(roll)."""
    r, p, y = np.deg2rad(np.asarray(rpy_deg, dtype=float))
    return rot_z(y) @ rot_y(p) @ rot_x(r)


def rpy_deg_from_matrix(R: np.ndarray) -> np.ndarray:
    """Inverse of :func:`rot_rpy_deg` (roll, pitch, yaw in degrees); pitch in [-90, 90]."""
    R = np.asarray(R, dtype=float)
    pitch = np.arctan2(-R[2, 0], np.hypot(R[0, 0], R[1, 0]))
    if np.hypot(R[0, 0], R[1, 0]) < 1e-12:  # gimbal lock: put everything in yaw
        roll = 0.0
        yaw = np.arctan2(-R[0, 1], R[1, 1])
    else:
        roll = np.arctan2(R[2, 1], R[2, 2])
        yaw = np.arctan2(R[1, 0], R[0, 0])
    return np.rad2deg([roll, pitch, yaw])


def make_T(R: np.ndarray | None = None, t=None) -> np.ndarray:
    """4x4 homogeneous transform from a 3x3 rotation and a translation (metres)."""
    T = np.eye(4)
    if R is not None:
        T[:3, :3] = R
    if t is not None:
        T[:3, 3] = np.asarray(t, dtype=float)
    return T


def invert_T(T: np.ndarray) -> np.ndarray:
    """Inverse of a rigid transform: ``invert_T(T_a_b) == T_b_a``."""
    R = T[:3, :3]
    t = T[:3, 3]
    out = np.eye(4)
    out[:3, :3] = R.T
    out[:3, 3] = -R.T @ t
    return out


def transform_points(T_a_b: np.ndarray, p_b: np.ndarray) -> np.ndarray:
    """Apply ``T_a_b`` to points ``p_b`` of shape (3,) or (N, 3); returns frame-a points."""
    p = np.asarray(p_b, dtype=float)
    return p @ T_a_b[:3, :3].T + T_a_b[:3, 3]


def R_site_frd_from_hpr_deg(heading_deg: float, pitch_deg: float, roll_deg: float) -> np.ndarray:
    """Body FRD attitude relative to site NED from aerospace Z-Y-X Euler angles (degrees)."""
    h, p, r = np.deg2rad([heading_deg, pitch_deg, roll_deg])
    return rot_z(h) @ rot_y(p) @ rot_x(r)


def T_site_rover_from_pose(position_ned_m, heading_deg: float, pitch_deg: float, roll_deg: float) -> np.ndarray:
    """``T_site_rover`` from telemetry: rover origin in site NED (m) and heading/pitch/roll (deg)."""
    vals = [*np.asarray(position_ned_m, dtype=float).ravel(), heading_deg, pitch_deg, roll_deg]
    if len(vals) != 6 or not np.all(np.isfinite(vals)):
        raise ValueError(f"rover pose must be 3 finite NED coordinates and 3 finite angles, got {vals}")
    R = R_site_frd_from_hpr_deg(heading_deg, pitch_deg, roll_deg) @ R_FRD_ROVER
    return make_T(R, position_ned_m)


def hpr_deg_from_T_site_rover(T_site_rover: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Inverse of :func:`T_site_rover_from_pose`: (position_ned_m, [heading, pitch, roll] deg)."""
    R_site_frd = T_site_rover[:3, :3] @ R_FRD_ROVER.T
    roll, pitch, yaw = rpy_deg_from_matrix(R_site_frd)
    return T_site_rover[:3, 3].copy(), np.array([yaw, pitch, roll])
