"""Vectorised kinematic chains: points from ``rover`` into any frame, with d/d(joint).

A chain from ``rover`` to an end frame is a list of segments.  Each segment is
the fixed part of one frame's ``T_parent_child`` (translation, rpy, joint zero
offset, fixed deploy angle) followed, for the commandable joints, by a rotation
``Rot(axis, q)``.  Mapping a point from ``rover`` into the end frame walks the
segments applying the inverses; the derivative of the end-frame point with
respect to joint angle q_j is ``R_end_j @ (-axis_j x p_j)`` where ``p_j`` is
the point in joint frame j.  All angles here are radians; callers convert.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from pipeline.geometry.frames import invert_T


def rot_T_apply(axis: np.ndarray, q: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Apply ``Rot(axis, q)^T`` to vectors ``v`` (N, 3) with per-row angles ``q`` (N,)."""
    c = np.cos(q)[:, None]
    s = np.sin(q)[:, None]
    axv = np.cross(axis, v)
    adv = (v @ axis)[:, None]
    return v * c - s * axv + (1.0 - c) * adv * axis


@dataclass(frozen=True)
class Segment:
    """``T_fixed`` (parent to pre-joint frame) then optional ``Rot(axis, q_joint)``."""

    frame: str
    T_fixed: np.ndarray
    axis: np.ndarray | None
    joint: str | None


class KinematicChain:
    """Batched map of ``rover`` points into ``end_frame`` for joint angles (radians)."""

    def __init__(self, end_frame: str, segments: list[Segment], joint_names: tuple[str, ...]):
        self.end_frame = end_frame
        self.joint_names = joint_names
        # merge runs of fixed segments so each joint is one step: p -> R^T (A p + b)
        steps: list[tuple[np.ndarray, np.ndarray, np.ndarray | None, int | None]] = []
        acc = np.eye(4)
        for seg in segments:
            acc = acc @ seg.T_fixed
            if seg.axis is not None:
                inv = invert_T(acc)
                steps.append((inv[:3, :3], inv[:3, 3], seg.axis, joint_names.index(seg.joint)))
                acc = np.eye(4)
        inv = invert_T(acc)
        steps.append((inv[:3, :3], inv[:3, 3], None, None))
        self._steps = steps

    def points(self, p_rover: np.ndarray, q: np.ndarray, with_jacobian: bool = False):
        """Map points ``p_rover`` (N, 3) into the end frame for joint angles ``q`` (N, J) rad.

        Returns ``p_end`` (N, 3) and, with ``with_jacobian``, ``dp_end/dq`` (N, 3, J).
        """
        p = np.asarray(p_rover, dtype=float)
        q = np.asarray(q, dtype=float)
        n = p.shape[0]
        nj = len(self.joint_names)
        derivs: list[np.ndarray] = []  # per joint, vector in the current frame
        jac_idx: list[int] = []
        for R, t, axis, j in self._steps:
            p = p @ R.T + t
            derivs = [d @ R.T for d in derivs]
            if axis is not None:
                p = rot_T_apply(axis, q[:, j], p)
                derivs = [rot_T_apply(axis, q[:, j], d) for d in derivs]
                if with_jacobian:
                    derivs.append(-np.cross(axis, p))
                    jac_idx.append(j)
        if not with_jacobian:
            return p
        J = np.zeros((n, 3, nj))
        for d, j in zip(derivs, jac_idx):
            J[:, :, j] = d
        return p, J
