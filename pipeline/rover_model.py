"""The rover model: kinematic tree, forward kinematics, URDF and SPICE export (SPEC §3).

Joint angles at this API are the *commanded* mast angles in degrees
(``yaw_deg``, ``pitch_deg``); the joint rotation applied is
``q + zero_offset_deg``.  Frames are those of the config plus the root ``rover``.
"""

from __future__ import annotations

from functools import cached_property
from pathlib import Path

import numpy as np

from .camera import PinholeCamera
from .errors import FrameError
from .frames import invert_T, make_T, rot_axis_angle, rot_rpy_deg, rpy_deg_from_matrix
from .kinematics import KinematicChain, Segment
from .rover_config import ROOT_FRAME, RoverConfig, load_rover_config

JOINTS = ("yaw", "pitch")


class RoverModel:
    """A loaded, validated rover: ``T_rover_<frame>(yaw_deg, pitch_deg)`` and its cameras."""

    def __init__(self, config: RoverConfig, path: Path | None = None, sha256: str | None = None):
        self.config = config
        self.path = path
        self.sha256 = sha256
        self.name = config.name
        self._frames = config.frames

    @classmethod
    def load(cls, name_or_path: str | Path) -> "RoverModel":
        """Load ``configs/rovers/<name>.yaml`` or a file path; bad files raise BadInput."""
        cfg, path, digest = load_rover_config(name_or_path)
        return cls(cfg, path, digest)

    # ----------------------------------------------------------------- tree
    @property
    def frame_names(self) -> list[str]:
        return [ROOT_FRAME, *self._frames]

    def parent(self, frame: str) -> str:
        self._check_frame(frame)
        return self._frames[frame].parent

    def _check_frame(self, frame: str) -> None:
        if frame != ROOT_FRAME and frame not in self._frames:
            raise FrameError(f"unknown frame {frame!r}; rover {self.name!r} has {', '.join(self.frame_names)}")

    def chain(self, frame: str) -> list[str]:
        """Frames from just below ``rover`` down to ``frame`` (root excluded)."""
        self._check_frame(frame)
        out = []
        cur = frame
        while cur != ROOT_FRAME:
            out.append(cur)
            cur = self._frames[cur].parent
        return out[::-1]

    def joint_spec(self, joint: str):
        frame = {"yaw": "mast_yaw", "pitch": "mast_pitch"}[joint]
        return self._frames[frame].joint

    def limits_deg(self, joint: str) -> tuple[float, float]:
        """Commanded-angle limits of ``yaw`` or ``pitch`` in degrees."""
        return tuple(self.joint_spec(joint).limits_deg)

    # ------------------------------------------------------- transforms
    def T_fixed(self, frame: str) -> np.ndarray:
        """Joint-independent part of ``T_parent_frame``: Trans . Rot(rpy) . Rot(axis, offset or fixed)."""
        spec = self._frames[frame]
        T = make_T(rot_rpy_deg(spec.rpy_deg), spec.xyz_m)
        j = spec.joint
        if j is not None:
            ang = j.fixed_deg if j.fixed_deg is not None else j.zero_offset_deg
            T = T @ make_T(rot_axis_angle(np.array(j.axis), np.deg2rad(ang)))
        return T

    def T_parent_child(self, frame: str, yaw_deg: float = 0.0, pitch_deg: float = 0.0) -> np.ndarray:
        """``T_parent_frame`` at the commanded joint angles (degrees)."""
        self._check_frame(frame)
        T = self.T_fixed(frame)
        j = self._frames[frame].joint
        if j is not None and j.name is not None:
            q = {"yaw": yaw_deg, "pitch": pitch_deg}[j.name]
            T = T @ make_T(rot_axis_angle(np.array(j.axis), np.deg2rad(q)))
        return T

    def T_rover(self, frame: str, yaw_deg: float = 0.0, pitch_deg: float = 0.0) -> np.ndarray:
        """``T_rover_frame``: maps ``frame`` coordinates to ``rover`` (metres)."""
        T = np.eye(4)
        for f in self.chain(frame):
            T = T @ self.T_parent_child(f, yaw_deg, pitch_deg)
        return T

    def T(self, a: str, b: str, yaw_deg: float = 0.0, pitch_deg: float = 0.0) -> np.ndarray:
        """``T_a_b`` between any two frames of the tree at the given mast angles."""
        return invert_T(self.T_rover(a, yaw_deg, pitch_deg)) @ self.T_rover(b, yaw_deg, pitch_deg)

    def kinematic_chain(self, frame: str) -> KinematicChain:
        """Batched ``rover`` -> ``frame`` point map with joint derivatives (joints: yaw, pitch)."""
        segs = []
        for f in self.chain(frame):
            j = self._frames[f].joint
            movable = j is not None and j.name is not None
            segs.append(Segment(f, self.T_fixed(f), np.array(j.axis, dtype=float) if movable else None, j.name if movable else None))
        return KinematicChain(frame, segs, JOINTS)

    @cached_property
    def mscam_chain(self) -> KinematicChain:
        return self.kinematic_chain(self.config.cameras["mscam"].frame)

    # ----------------------------------------------------------- cameras
    def camera(self, name: str) -> PinholeCamera:
        if name not in self.config.cameras:
            raise FrameError(f"unknown camera {name!r}; rover {self.name!r} has {', '.join(self.config.cameras)}")
        return PinholeCamera.from_spec(name, self.config.cameras[name])

    @cached_property
    def mscam(self) -> PinholeCamera:
        return self.camera("mscam")

    # ------------------------------------------------------------ export
    def to_urdf(self) -> str:
        """URDF of the tree: a link per frame; yaw/pitch revolute (zero offset folded into origin)."""
        lines = ['<?xml version="1.0"?>', f'<robot name="{self.name}">', f'  <link name="{ROOT_FRAME}"/>']
        for f, spec in self._frames.items():
            lines.append(f'  <link name="{f}"/>')
        for f, spec in self._frames.items():
            j = spec.joint
            T = self.T_fixed(f)
            xyz = " ".join(f"{v:.12g}" for v in T[:3, 3])
            rpy = " ".join(f"{v:.15g}" for v in np.deg2rad(rpy_deg_from_matrix(T[:3, :3])))
            if j is not None and j.name is not None:
                lo, hi = np.deg2rad(j.limits_deg)
                ax = " ".join(f"{v:.12g}" for v in j.axis)
                lines += [
                    f'  <joint name="{j.name}" type="revolute">',
                    f'    <parent link="{spec.parent}"/>',
                    f'    <child link="{f}"/>',
                    f'    <origin xyz="{xyz}" rpy="{rpy}"/>',
                    f'    <axis xyz="{ax}"/>',
                    f'    <limit lower="{lo:.12g}" upper="{hi:.12g}" effort="0" velocity="0"/>',
                    "  </joint>",
                ]
            else:
                lines += [
                    f'  <joint name="{spec.parent}_to_{f}" type="fixed">',
                    f'    <parent link="{spec.parent}"/>',
                    f'    <child link="{f}"/>',
                    f'    <origin xyz="{xyz}" rpy="{rpy}"/>',
                    "  </joint>",
                ]
        lines.append("</robot>")
        return "\n".join(lines) + "\n"

    def to_spice_fk(self, naming=None) -> str:
        """SPICE frames-kernel text of the tree (see :mod:`pipeline.spice`; ``naming``: a SpiceNaming)."""
        from .spice import fk_kernel

        return fk_kernel(self, naming)
