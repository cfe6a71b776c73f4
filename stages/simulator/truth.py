"""Reading a synthetic station's ``truth/`` (simulator and benchmarks only, never planning)."""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property
from pathlib import Path

import numpy as np

from pipeline.errors import BadInput
from pipeline.frames import T_site_rover_from_pose
from pipeline.rover_config import RoverConfig
from pipeline.rover_model import RoverModel
from pipeline.yaml_io import read_yaml

from .render import Lighting
from .terrain import SyntheticTerrain, TerrainParams


@dataclass
class StationTruth:
    root: Path

    @classmethod
    def of(cls, station_dir: str | Path) -> "StationTruth":
        t = Path(station_dir) / "truth"
        if not (t / "pose.yaml").exists():
            raise BadInput("not a synthetic station: it has no truth/pose.yaml", file=str(t))
        return cls(t)

    @cached_property
    def T_site_rover(self) -> np.ndarray:
        p = read_yaml(self.root / "pose.yaml")
        return T_site_rover_from_pose(p["position_ned_m"], p["heading_deg"], p["pitch_deg"], p["roll_deg"])

    @cached_property
    def rover(self) -> RoverModel:
        raw = read_yaml(self.root / "rover_true.yaml")
        return RoverModel(RoverConfig.model_validate(raw), self.root / "rover_true.yaml")

    @cached_property
    def scene_info(self) -> dict:
        return read_yaml(self.root / "scene.yaml")

    @cached_property
    def terrain(self) -> SyntheticTerrain:
        return SyntheticTerrain(TerrainParams.model_validate(self.scene_info["terrain"]))

    @cached_property
    def lighting(self) -> Lighting:
        s = self.scene_info["sun"]
        return Lighting.from_az_el(s["azimuth_deg"], s["elevation_deg"])

    @cached_property
    def targets(self) -> dict[str, dict]:
        return {t["id"]: t for t in read_yaml(self.root / "targets.yaml")["targets"]}

    @cached_property
    def mast(self) -> dict[str, tuple[float, float]]:
        return {p["id"]: (p["yaw_deg"], p["pitch_deg"]) for p in read_yaml(self.root / "mast.yaml")["pairs"]}
