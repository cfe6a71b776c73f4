"""The rover model: kinematic tree, forward kinematics, URDF and SPICE export (SPEC §3).

Joint angles at this API are the mast angles in degrees: ``yaw_deg`` drives the
mast's pan joint and ``pitch_deg`` its tilt joint (``mast.pan_joint`` /
``mast.tilt_joint`` of the config: ``yaw``/``pitch`` on zhurong-nominal,
``azimuth``/``elevation`` on msl-curiosity); the joint rotation applied is
``q + zero_offset_deg``.  Frames are those of the config plus the root ``rover``.
"""

from __future__ import annotations

from functools import cached_property
from pathlib import Path

import numpy as np

from pipeline.cameras.factory import camera_from_spec
from pipeline.cameras.model import CameraModel
from pipeline.errors import FrameError
from pipeline.geometry.frames import invert_T, make_T, rot_axis_angle, rot_rpy_deg, rpy_deg_from_matrix, skew
from pipeline.geometry.kinematics import KinematicChain, Segment
from pipeline.rover.config import ROOT_FRAME, RoverConfig, load_rover_config

JOINTS = ("yaw", "pitch")  #: the roles of the two commandable joints (pan, tilt), as this API names them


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

    # ----------------------------------------------------------- joints
    @cached_property
    def joint_names(self) -> tuple[str, str]:
        """The config's names of the (pan, tilt) joints, e.g. ``("azimuth", "elevation")``."""
        return (self.config.mast.pan_joint, self.config.mast.tilt_joint)

    def _joint_name(self, joint: str) -> str:
        """A joint's config name from its role (``yaw`` = pan, ``pitch`` = tilt) or its own name."""
        if joint in self.joint_names:
            return joint
        if joint in JOINTS:
            return self.joint_names[JOINTS.index(joint)]
        raise FrameError(f"unknown joint {joint!r}; rover {self.name!r} has {', '.join(self.joint_names)} (or yaw, pitch)")

    def joint_frame(self, joint: str) -> str:
        """The frame that carries ``joint`` (a role ``yaw``/``pitch`` or a joint name)."""
        jn = self._joint_name(joint)
        for f, spec in self._frames.items():
            if spec.joint is not None and spec.joint.name == jn:
                return f
        raise FrameError(f"no frame carries joint {jn!r}")  # check_tree makes this unreachable

    @property
    def pan_frame(self) -> str:
        return self.joint_frame("yaw")

    @property
    def tilt_frame(self) -> str:
        return self.joint_frame("pitch")

    def joint_spec(self, joint: str):
        return self._frames[self.joint_frame(joint)].joint

    def limits_deg(self, joint: str) -> tuple[float, float]:
        """Joint-angle limits of the pan (``yaw``) or tilt (``pitch``) joint, or a joint by name, in degrees."""
        return tuple(self.joint_spec(joint).limits_deg)

    def _q_deg(self, joint_name: str, yaw_deg: float, pitch_deg: float) -> float:
        return yaw_deg if joint_name == self.joint_names[0] else pitch_deg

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
            q = self._q_deg(j.name, yaw_deg, pitch_deg)
            T = T @ make_T(rot_axis_angle(np.array(j.axis), np.deg2rad(q)))
        return T

    def T_rover(self, frame: str, yaw_deg: float = 0.0, pitch_deg: float = 0.0) -> np.ndarray:
        """``T_rover_frame``: maps ``frame`` coordinates to ``rover`` (metres)."""
        T = np.eye(4)
        for f in self.chain(frame):
            T = T @ self.T_parent_child(f, yaw_deg, pitch_deg)
        return T

    def T_rover_batch(self, frame: str, yaw_deg, pitch_deg) -> np.ndarray:
        """``T_rover_frame`` for N pan/tilt angle pairs (degrees): (N, 4, 4)."""
        yaw = np.atleast_1d(np.asarray(yaw_deg, dtype=float))
        pitch = np.broadcast_to(np.asarray(pitch_deg, dtype=float), yaw.shape)
        T = np.repeat(np.eye(4)[None], yaw.shape[0], 0)
        for f in self.chain(frame):
            T = T @ self.T_fixed(f)
            j = self._frames[f].joint
            if j is not None and j.name is not None:
                q = np.deg2rad(yaw if j.name == self.joint_names[0] else pitch)
                K = skew(np.array(j.axis, dtype=float))
                s, c = np.sin(q)[:, None, None], np.cos(q)[:, None, None]
                Rq = np.eye(3)[None] + s * K[None] + (1.0 - c) * (K @ K)[None]
                T[:, :3, :3] = T[:, :3, :3] @ Rq
        return T

    def T(self, a: str, b: str, yaw_deg: float = 0.0, pitch_deg: float = 0.0) -> np.ndarray:
        """``T_a_b`` between any two frames of the tree at the given mast angles."""
        return invert_T(self.T_rover(a, yaw_deg, pitch_deg)) @ self.T_rover(b, yaw_deg, pitch_deg)

    def kinematic_chain(self, frame: str) -> KinematicChain:
        """Batched ``rover`` -> ``frame`` point map with joint derivatives (joints: pan, tilt, in that order)."""
        segs = []
        for f in self.chain(frame):
            j = self._frames[f].joint
            movable = j is not None and j.name is not None
            segs.append(Segment(f, self.T_fixed(f), np.array(j.axis, dtype=float) if movable else None, j.name if movable else None))
        return KinematicChain(frame, segs, self.joint_names)

    @cached_property
    def mscam_chain(self) -> KinematicChain:
        """The chain to the aim camera's frame (the MSCam on zhurong-nominal)."""
        return self.kinematic_chain(self.mscam.frame)

    # ----------------------------------------------------------- cameras
    def camera(self, name: str, temperature_degc: float | None = None) -> CameraModel:
        """A camera of the config (any model kind); a JPL model with ``thermal`` terms at ``temperature_degc``."""
        if name not in self.config.cameras:
            raise FrameError(f"unknown camera {name!r}; rover {self.name!r} has {', '.join(self.config.cameras)}")
        cam = camera_from_spec(name, self.config.cameras[name])
        spec = self.config.cameras[name]
        if temperature_degc is not None and getattr(spec, "thermal", None) is not None:
            from pipeline.cameras.cahvor import at_temperature

            cam = at_temperature(cam, spec.thermal, temperature_degc)
        return cam

    @cached_property
    def mscam(self) -> CameraModel:
        """The aim camera (``mast.aim_camera``; ``mscam`` by default)."""
        name = self.config.aim_camera
        if name is None:
            raise FrameError(f"rover {self.name!r} has no aim camera: name one of its cameras "
                             f"({', '.join(self.config.cameras)}) or give it an 'mscam'",
                             file=str(self.path) if self.path else None, field="mast.aim_camera")
        return self.camera(name)

    # ------------------------------------------------------------ export
    def to_urdf(self) -> str:
        """URDF of the tree: a link per frame; pan/tilt revolute (zero offset folded into origin)."""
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
