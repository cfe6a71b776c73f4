"""Simulated traverses: N stations on one terrain, each placed where the file says, built into station archives
with the scenario :class:`~.scenario.Builder` (its rendering, telemetry, targets and truth), only the layout
generalised from two stations to a chain.

A traverse file names each station's place (north, east) and heading, its sun and its navcam pairs, and the
targets by range and bearing from the mast of the station that catalogues them.  Telemetry: without ``drift``
as the Builder makes it (each station after the first carries the odometry error of its own drive, relative to
the previous station's true pose); with ``drift`` as rovers have it, accumulated drive after drive
(:class:`Drift`: wheel slip that grows with the slope driven, heading drift per metre); the first station
defines the site frame either way.  Each station states the sigma of its own drive.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from pydantic import Field

from pipeline.files.atomic import atomic_write_text
from pipeline.files.strict_io import load_model, read_data
from pipeline.geometry.frames import (
    T_site_rover_from_pose,
    hpr_deg_from_T_site_rover,
    invert_T,
    transform_points,
)

from .placement import place_rover
from .scenario import _S, Builder, StationDef, TargetDef, _mast_ne, _yaml, place_targets, true_targets
from .terrain import SyntheticTerrain, TerrainParams


class TraverseStationDef(StationDef):
    ned_m: tuple[float, float] = Field(description="the rover origin's north, east in the site frame (m)")
    heading_deg: float


class TraverseTargetDef(TargetDef):
    station: str = "A"  # the station that catalogues it (any of the traverse)


class Drift(_S):
    """Odometry as rovers have it: the wheels over-count the distance by the slip (``slip_frac`` on the flat,
    ``slip_frac_per_deg`` more per degree of slope along the drive); the heading drifts by
    ``heading_drift_deg_per_m`` per metre (a gyro bias) plus ``heading_noise_deg`` per drive; errors accumulate."""

    slip_frac: float = Field(0.03, ge=0)
    slip_frac_per_deg: float = Field(0.01, ge=0)
    heading_drift_deg_per_m: float = 0.05
    heading_noise_deg: float = Field(0.2, ge=0)
    # the 1-sigma each station states for its own drive
    position_sigma_frac: float = Field(0.15, gt=0, description="of the drive")
    heading_sigma_deg: float = Field(3.0, gt=0)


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
    drift: Drift | None = None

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
        tpos = place_targets(sc.targets, poses, mast, rocks, patches, clear)
        terrain = SyntheticTerrain(base.model_copy(update={"rocks": rocks, "patches": patches, "clearings": clear}))
        stations = {}
        for s in sc.stations:
            T, pos, hpr = place_rover(terrain, *poses[s.id][0], poses[s.id][1])
            stations[s.id] = {"T": T, "position": pos, "hpr": hpr}
        return terrain, stations, true_targets(terrain, sc.targets, tpos)


def _T(p: dict) -> np.ndarray:
    return T_site_rover_from_pose(p["position_ned_m"], p["heading_deg"], p["pitch_deg"], p["roll_deg"])


def apply_drift(sc: TraverseScenario, out_dir: Path) -> dict[str, dict]:
    """Rewrite every built station's telemetry (``station.yaml``) with accumulated odometry drift, and the site
    coordinates of the targets it catalogues (``targets.yaml``: picked on its own reconstruction, so through its
    telemetry).  Returns the telemetry per station."""
    d = sc.drift
    rng = np.random.default_rng(sc.seed + 303)
    out: dict[str, dict] = {}
    truth_t = {}
    prev_true = prev_tel = None
    H = 0.0  # accumulated heading error, deg
    for sd in sc.stations:
        root = Path(out_dir) / sd.id
        T_true = _T(read_data(root / "truth" / "pose.yaml")[0])
        _, hpr_t = hpr_deg_from_T_site_rover(T_true)
        info = read_data(root / "station.yaml")[0]
        if prev_true is None:
            pose = info["rover_pose"]
            T_tel = _T(pose)
        else:
            step = T_true[:3, 3] - prev_true[:3, 3]
            dist = float(np.hypot(step[0], step[1]))
            slope_deg = float(np.rad2deg(np.arctan2(-step[2], dist))) if dist > 0 else 0.0
            slip = d.slip_frac + d.slip_frac_per_deg * abs(slope_deg)
            dh = d.heading_drift_deg_per_m * dist + rng.normal(0, d.heading_noise_deg)
            a = np.deg2rad(H + 0.5 * dh)  # the drive's direction as the drifting heading saw it
            R = np.array([[np.cos(a), -np.sin(a)], [np.sin(a), np.cos(a)]])
            ne = prev_tel[:2, 3] + (1 + slip) * (R @ step[:2])
            H += dh
            att = rng.normal(0, sc.imu_attitude_error_deg, 2)
            pose = {"position_ned_m": [round(float(ne[0]), 4), round(float(ne[1]), 4),
                                       round(float(prev_tel[2, 3] + step[2]), 4)],
                    "heading_deg": round(float(hpr_t[0] + H), 4), "pitch_deg": round(float(hpr_t[1] + att[0]), 4),
                    "roll_deg": round(float(hpr_t[2] + att[1]), 4),
                    "position_sigma_m": round(d.position_sigma_frac * dist, 3), "heading_sigma_deg": d.heading_sigma_deg,
                    "attitude_sigma_deg": sc.imu_attitude_sigma_deg}
            T_tel = _T(pose)
            info["rover_pose"] = pose
            atomic_write_text(root / "station.yaml", _yaml(info))
        out[sd.id] = pose
        if not truth_t:
            truth_t = {t["id"]: np.array(t["site_ned_m"]) for t in
                       read_data(root / "truth" / "targets.yaml")[0]["targets"]}
        tf = root / "targets.yaml"
        if tf.exists():
            tl = read_data(tf)[0]
            for e in tl["targets"]:
                if "site_ned_m" in e:
                    p = transform_points(T_tel @ invert_T(T_true), truth_t[e["id"]])
                    e["site_ned_m"] = [round(float(v), 4) for v in p]
            atomic_write_text(tf, _yaml(tl))
        prev_true, prev_tel = T_true, T_tel
    return out


def build_traverse(scenario: TraverseScenario, out_dir: Path, log=lambda m: None) -> dict:
    """Build every station of ``scenario`` into ``out_dir/<id>/`` (station archives with ``truth/``)."""
    res = TraverseBuilder(scenario, log=log).build(Path(out_dir))
    if scenario.drift is not None:
        res["telemetry"] = apply_drift(scenario, Path(out_dir))
    return res
