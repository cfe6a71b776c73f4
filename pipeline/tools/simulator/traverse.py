"""Simulated traverses: N stations on one terrain, each placed where the file says, built into station archives
with the scenario :class:`~.scenario.Builder` (its rendering, telemetry, targets and truth), only the layout
generalised from two stations to a chain.

A traverse file names each station's place (north, east) and heading, its sun and its navcam pairs, and the
targets by range and bearing from the mast of the station that catalogues them.  Telemetry as the Builder
makes it: each station after the first carries the odometry error of its own drive (relative to the previous
station's true pose), the first defines the site frame.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from pydantic import Field

from pipeline.files.strict_io import load_model

from .placement import place_rover
from .scenario import _S, Builder, StationDef, TargetDef, _mast_ne, _polar
from .terrain import PatchSpec, RockSpec, SyntheticTerrain, TerrainParams


class TraverseStationDef(StationDef):
    ned_m: tuple[float, float] = Field(description="the rover origin's north, east in the site frame (m)")
    heading_deg: float


class TraverseTargetDef(TargetDef):
    station: str = "A"  # the station that catalogues it (any of the traverse)


class TraverseScenario(_S):
    """A chain of stations on one terrain (the fields the Builder reads, with stations placed explicitly)."""

    seed: int = 2026
    rover_config: str = "zhurong-nominal"
    site_frame: str = "site_traverse"
    terrain: TerrainParams = TerrainParams()
    stations: list[TraverseStationDef] = Field(min_length=2)
    targets: list[TraverseTargetDef] = Field(default_factory=list)
    odometry_position_error_frac: float = 0.07
    odometry_heading_error_deg: float = 2.0
    odometry_position_sigma_frac: float = Field(0.1, gt=0)
    odometry_heading_sigma_deg: float = Field(3.0, gt=0)
    imu_attitude_sigma_deg: float = Field(0.1, gt=0)
    imu_attitude_error_deg: float = 0.08
    mast_angle_error_deg: float = 0.02
    render_supersample: int = Field(1, ge=1, le=4)

    @classmethod
    def load(cls, path: str | Path) -> TraverseScenario:
        return load_model(path, cls).model


class TraverseBuilder(Builder):
    """The Builder with the stations where the traverse puts them (``build`` writes ``out_dir/<id>/``)."""

    def layout(self):
        sc = self.sc
        base = sc.terrain
        ids = [s.id for s in sc.stations]
        for t in sc.targets:
            if t.station not in ids:
                raise ValueError(f"target {t.id!r} names station {t.station!r}, not one of {ids}")
        rough = SyntheticTerrain(base.model_copy(update={"rock_density_per_m2": 0.0, "n_craters": 0}))
        poses, mast = {}, {}
        for s in sc.stations:
            T, _, _ = place_rover(rough, *s.ned_m, s.heading_deg)
            poses[s.id] = (np.array(s.ned_m, float), s.heading_deg)
            mast[s.id] = _mast_ne(T, self.plan_model)
        rocks, patches, clear = list(base.rocks), list(base.patches), list(base.clearings)
        clear += [(float(ne[0]), float(ne[1]), 2.0) for ne, _ in poses.values()]
        tpos = {}
        for t in sc.targets:
            head = poses[t.station][1]
            ne = _polar(mast[t.station], head, t.range_m, t.bearing_deg)
            tpos[t.id] = ne
            clear.append((float(ne[0]), float(ne[1]), max(0.8, 2 * t.size_m)))
            if t.kind == "rock":
                rocks.append(RockSpec(north_m=float(ne[0]), east_m=float(ne[1]), diameter_m=t.size_m, height_ratio=0.6,
                                      albedo=0.14))
            else:
                patches.append(PatchSpec(north_m=float(ne[0]), east_m=float(ne[1]), radius_m=t.size_m, albedo_factor=1.6))
            if t.occluder:
                occ = _polar(mast[t.station], head, t.range_m - 0.75, t.bearing_deg)
                rocks.append(RockSpec(north_m=float(occ[0]), east_m=float(occ[1]), diameter_m=0.7, height_ratio=0.9,
                                      albedo=0.12))
        terrain = SyntheticTerrain(base.model_copy(update={"rocks": rocks, "patches": patches, "clearings": clear}))
        stations = {}
        for s in sc.stations:
            T, pos, hpr = place_rover(terrain, *poses[s.id][0], poses[s.id][1])
            stations[s.id] = {"T": T, "position": pos, "hpr": hpr}
        targets = {}
        for t in sc.targets:
            ne = tpos[t.id]
            if t.kind == "rock":
                dists = [np.hypot(r.vertices[:, 0].mean() - ne[0], r.vertices[:, 1].mean() - ne[1]) for r in terrain.rocks]
                targets[t.id] = terrain.rocks[int(np.argmin(dists))].top_ned.astype(float)
            else:
                g = terrain.height_at(ne[:1], ne[1:])[0]
                targets[t.id] = np.array([ne[0], ne[1], -g])
        return terrain, stations, targets


def build_traverse(scenario: TraverseScenario, out_dir: Path, log=lambda m: None) -> dict:
    """Build every station of ``scenario`` into ``out_dir/<id>/`` (station archives with ``truth/``)."""
    return TraverseBuilder(scenario, log=log).build(Path(out_dir))
