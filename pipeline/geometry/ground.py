"""The rover and the ground: resting the rover on terrain, and whether two views of the ground can be matched.

Frames: ``site`` is NED (north, east, down; heights are up, m); the rover frame has X up, Y right,
Z forward (its origin ``-ground_x_m`` above the ground along the ground's normal).

* :func:`rest_on_ground` puts the rover on the plane fitted (least squares) to the ground's height at
  contact points of its footprint, from any height source (the simulator's true terrain under the six
  wheels, the DEM under a grid of the footprint for the advice).
* :func:`ground_views` is the shared-ground test: a level ground patch seen by two cameras is
  SIFT-matchable when the affine map of the patch from one image to the other has a tilt (ratio of its
  singular values) of at most ``max_tilt`` and a scale within ``max_scale_ratio`` (Morel & Yu, ASIFT);
  its weight is the stereo precision of the farther view, (near_m / range)^2 <= 1.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import numpy as np

from .frames import make_T


@dataclass(frozen=True)
class RoverOnGround:
    """The rover resting on a ground plane: its pose, the plane's slope (deg) and the largest height residual
    of the contact points from the plane (m, the ground's roughness under the footprint)."""

    T_site_rover: np.ndarray
    slope_deg: float
    rough_m: float


def rest_on_ground(height_up_m: Callable[[np.ndarray, np.ndarray], np.ndarray], north_m: float, east_m: float,
                   heading_deg: float, contacts_yz_m: np.ndarray, ground_x_m: float = -0.3) -> RoverOnGround | None:
    """The rover at site (``north_m``, ``east_m``) heading ``heading_deg`` resting on the ground; None where a
    height is unknown (not finite).

    ``height_up_m(north, east)`` gives the ground's height up (m) at site points (arrays); ``contacts_yz_m``
    (K, 2) are the rover's (Y right, Z forward) ground contacts (m) whose heights the plane is fitted to.  Rover X
    (up) is the plane's normal, rover Z (forward) the heading projected onto it, and the plane lies at rover
    X = ``ground_x_m`` below the given (north, east).
    """
    h = np.deg2rad(heading_deg)
    fwd, right = np.array([np.cos(h), np.sin(h)]), np.array([-np.sin(h), np.cos(h)])
    c_yz = np.asarray(contacts_yz_m, float)
    ne = np.array([north_m, east_m]) + c_yz[:, 1:2] * fwd + c_yz[:, 0:1] * right
    hh = np.asarray(height_up_m(ne[:, 0], ne[:, 1]), float)
    if not np.all(np.isfinite(hh)):
        return None
    A = np.column_stack([ne[:, 0] - north_m, ne[:, 1] - east_m, np.ones(len(hh))])
    (a, b, c), *_ = np.linalg.lstsq(A, hh, rcond=None)
    rough = float(np.max(np.abs(A @ [a, b, c] - hh)))
    up = np.array([-a, -b, -1.0])
    up /= np.linalg.norm(up)  # NED, pointing up (negative D)
    f = np.array([fwd[0], fwd[1], 0.0])
    f -= (f @ up) * up
    f /= np.linalg.norm(f)
    R = np.column_stack([up, np.cross(f, up), f])  # rover Y = Z x X
    slope = float(np.degrees(np.arccos(abs(up[2]))))
    return RoverOnGround(make_T(R, np.array([north_m, east_m, -c]) - ground_x_m * up), slope, rough)


def ground_affine(T_cam_site: np.ndarray, f_px: float, X: np.ndarray, tangents: np.ndarray | None = None) -> np.ndarray:
    """(K, 2, 2): d(image px)/d(north, east) of level ground at site points ``X`` (K, 3) seen by a pinhole camera;
    with ``tangents`` (K, 3, 2: two unit site vectors per point), d(image px)/d(plane coordinates) of the plane
    they span instead (sloped ground)."""
    R, t = T_cam_site[:3, :3], T_cam_site[:3, 3]
    Xc = X @ R.T + t
    z = np.maximum(Xc[:, 2], 1e-3)
    P = np.zeros((len(X), 2, 3))
    P[:, 0, 0] = P[:, 1, 1] = f_px / z
    P[:, 0, 2] = -f_px * Xc[:, 0] / z**2
    P[:, 1, 2] = -f_px * Xc[:, 1] / z**2
    return P @ R[:, :2] if tangents is None else P @ (R[None] @ tangents)


def view_change(Ja: np.ndarray, Jb: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Tilt (singular-value ratio >= 1) and scale (sqrt of their product) of the affine image a -> image b.

    ``Ja``, ``Jb`` (K, 2, 2) map the same ground patches into each image (see ``ground_affine``).
    SIFT matches reliably up to a tilt of about 2 and a scale change of a few (Morel & Yu, ASIFT);
    degenerate views give an infinite tilt.
    """
    a, b, c, d = Ja[:, 0, 0], Ja[:, 0, 1], Ja[:, 1, 0], Ja[:, 1, 1]
    det = a * d - b * c
    ok = np.abs(det) > 1e-9
    inv_det = np.where(ok, 1.0 / np.where(ok, det, 1.0), 0.0)
    # M = Jb Ja^-1 in closed form (Ja^-1 = [[d, -b], [-c, a]] / det), then its singular values in closed form:
    # Q = |((m00 + m11) / 2, (m10 - m01) / 2)|, R = |((m00 - m11) / 2, (m10 + m01) / 2)|, s1 = Q + R, s2 = |Q - R|
    p, q, r, s = Jb[:, 0, 0], Jb[:, 0, 1], Jb[:, 1, 0], Jb[:, 1, 1]
    m00, m01 = (p * d - q * c) * inv_det, (q * a - p * b) * inv_det
    m10, m11 = (r * d - s * c) * inv_det, (s * a - r * b) * inv_det
    Q = np.hypot(0.5 * (m00 + m11), 0.5 * (m10 - m01))
    R = np.hypot(0.5 * (m00 - m11), 0.5 * (m10 + m01))
    s1, s2 = Q + R, np.abs(Q - R)
    tilt = np.where(ok, s1 / np.maximum(s2, 1e-12), np.inf)
    return tilt, np.sqrt(s1 * s2)


@dataclass(frozen=True)
class GroundViews:
    """Level ground points seen by two cameras a and b: the view change a -> b and the precision weight."""

    tilt: np.ndarray  # (K,) singular-value ratio >= 1 (inf: degenerate)
    scale: np.ndarray  # (K,)
    weight: np.ndarray  # (K,) (near_m / farther range)^2, at most 1

    def matchable(self, max_tilt: float, max_scale_ratio: float) -> np.ndarray:
        """(K,) bool: SIFT can match the point's patch between the two views."""
        sc = (self.scale <= max_scale_ratio) & (self.scale >= 1.0 / max_scale_ratio)
        return sc & (self.tilt <= max_tilt)


def camera_range_m(T_cam_site: np.ndarray, X: np.ndarray) -> np.ndarray:
    """(K,) distance (m) of site points ``X`` (K, 3) from the camera posed ``T_cam_site``."""
    return np.linalg.norm(X @ T_cam_site[:3, :3].T + T_cam_site[:3, 3], axis=1)


def ground_views(T_cam_site_a: np.ndarray, f_a_px: float, T_cam_site_b: np.ndarray, f_b_px: float, X: np.ndarray,
                 near_m: float, range_a_m: np.ndarray | None = None,
                 range_b_m: np.ndarray | None = None) -> GroundViews:
    """The shared-ground test of site points ``X`` (K, 3) seen by pinhole cameras a and b (poses ``T_cam_site``,
    focal lengths px); their ranges (m) default to the distances from each camera."""
    tilt, scale = view_change(ground_affine(T_cam_site_a, f_a_px, X), ground_affine(T_cam_site_b, f_b_px, X))
    ra = camera_range_m(T_cam_site_a, X) if range_a_m is None else range_a_m
    rb = camera_range_m(T_cam_site_b, X) if range_b_m is None else range_b_m
    return GroundViews(tilt, scale, np.minimum(1.0, (near_m / np.maximum(ra, rb)) ** 2))
