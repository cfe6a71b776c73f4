"""Reading a synthetic station's ``truth/`` (simulator and benchmarks only, never planning).

The files are the simulator's own format (written by :mod:`pipeline.tools.simulator.scenario`);
they are read through the strict loading path and validated when the truth is
opened, so an archive whose ``truth/`` is something else (another tool's, a
hand-edited one) is exit 2 naming the file and the field before anything runs.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property
from pathlib import Path
from typing import Literal

import numpy as np
from pydantic import BaseModel, ConfigDict

from pipeline.errors import BadInput
from pipeline.files.strict_io import load_model
from pipeline.geometry.frames import T_site_rover_from_pose
from pipeline.inputs.physical import AngleDeg, Id, SiteM, TiltDeg
from pipeline.rover.config import RoverConfig, check_tree
from pipeline.rover.model import RoverModel

from .render import Lighting
from .terrain import SyntheticTerrain, TerrainParams

TRUTH_FILES = ("pose.yaml", "rover_true.yaml", "mast.yaml", "scene.yaml", "targets.yaml")


class _S(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)


class TruthPose(_S):
    position_ned_m: tuple[SiteM, SiteM, SiteM]
    heading_deg: AngleDeg
    pitch_deg: TiltDeg
    roll_deg: TiltDeg


class TruthMastPair(_S):
    id: Id
    yaw_deg: AngleDeg
    pitch_deg: AngleDeg


class TruthMast(_S):
    pairs: list[TruthMastPair]


class Sun(_S):
    azimuth_deg: AngleDeg
    elevation_deg: TiltDeg


class TruthScene(_S):
    terrain: TerrainParams
    sun: Sun


class TruthTarget(_S):
    id: Id
    kind: Literal["rock", "soil"]
    station: Id
    site_ned_m: tuple[SiteM, SiteM, SiteM]
    occluded_from_station: Id | None = None


class TruthTargets(_S):
    targets: list[TruthTarget]


@dataclass
class StationTruth:
    """The validated truth of a synthetic station (every file read and checked by :meth:`of`)."""

    root: Path
    pose: TruthPose
    rover: RoverModel
    scene: TruthScene
    mast_pairs: TruthMast
    target_list: TruthTargets

    @classmethod
    def of(cls, station_dir: str | Path) -> "StationTruth":
        t = Path(station_dir) / "truth"
        if not (t / "pose.yaml").exists():
            raise BadInput("not a synthetic station: it has no truth/pose.yaml", file=str(t))
        what = "the simulator's truth format"
        pose = load_model(t / "pose.yaml", TruthPose, what=f"a mapping ({what})").model
        rover_cfg, digest = load_model(t / "rover_true.yaml", RoverConfig, what=f"a mapping ({what})")
        check_tree(rover_cfg, str(t / "rover_true.yaml"))
        if rover_cfg.aim_camera is None:
            raise BadInput("the true rover has no aim camera (mast.aim_camera or an mscam)", file=str(t / "rover_true.yaml"),
                           field="cameras")
        scene = load_model(t / "scene.yaml", TruthScene, what=f"a mapping ({what})").model
        mast = load_model(t / "mast.yaml", TruthMast, what=f"a mapping ({what})").model
        targets = load_model(t / "targets.yaml", TruthTargets, what=f"a mapping ({what})").model
        return cls(t, pose, RoverModel(rover_cfg, t / "rover_true.yaml", digest), scene, mast, targets)

    @property
    def T_site_rover(self) -> np.ndarray:
        p = self.pose
        return T_site_rover_from_pose(p.position_ned_m, p.heading_deg, p.pitch_deg, p.roll_deg)

    @property
    def scene_info(self) -> dict:
        return self.scene.model_dump(mode="json")

    @cached_property
    def terrain(self) -> SyntheticTerrain:
        return SyntheticTerrain(self.scene.terrain)

    @property
    def lighting(self) -> Lighting:
        return Lighting.from_az_el(self.scene.sun.azimuth_deg, self.scene.sun.elevation_deg)

    @property
    def targets(self) -> dict[str, dict]:
        return {t.id: t.model_dump(mode="json") for t in self.target_list.targets}

    @property
    def mast(self) -> dict[str, tuple[float, float]]:
        return {p.id: (p.yaw_deg, p.pitch_deg) for p in self.mast_pairs.pairs}
