"""Scenarios: a terrain, stations on it, targets, and the navcam plan; built into station archives.

A scenario file (``sample_data/scenario.yaml``) gives the seed, the first
station's place and heading, the targets (by range from the mast and bearing
from the heading, at station A or B), the drive to the second station, the
sun and the truth-vs-knowledge error sizes.  ``build_scenario`` writes one
station archive per station (SPEC §8) with ``truth/`` beside the planning
files.  Everything is a function of the file, so a build is reproducible.
"""

from __future__ import annotations

import hashlib
import json
import time
from pathlib import Path
from typing import Literal

import cv2
import numpy as np
import yaml
from pydantic import BaseModel, ConfigDict, Field

from pipeline.errors import BadInput
from pipeline.files.atomic import atomic_write_bytes, atomic_write_text
from pipeline.files.strict_io import load_model, read_data
from pipeline.formats.geotiff import GridSpec, write_geotiff
from pipeline.geometry.frames import T_site_rover_from_pose, invert_T, transform_points
from pipeline.rover.config import RoverConfig, load_rover_config
from pipeline.rover.model import RoverModel

from .placement import perturb_rover_config, place_rover
from .render import Lighting, RenderJob, RenderPool
from .scene import Scene
from .terrain import PatchSpec, RockSpec, SyntheticTerrain, TerrainParams


class _S(BaseModel):
    model_config = ConfigDict(extra="forbid")


class TargetDef(_S):
    id: str
    station: Literal["A", "B"] = "A"
    kind: Literal["rock", "soil"]
    range_m: float = Field(gt=0, description="horizontal distance from the station's yaw axis")
    bearing_deg: float = Field(description="clockwise from the rover heading")
    size_m: float = Field(0.3, gt=0, description="rock diameter or soil patch radius")
    allowed_range_m: tuple[float, float] = (1.5, 8.0)
    pick: Literal["site_ned_m", "navcam"] = "site_ned_m"
    occluder: bool = False  # put a large rock between the station's mast and the target
    note: str | None = None


class PairDef(_S):
    """One navcam pair's mast angles (deg), e.g. as the next-station advice prescribes them."""

    yaw_deg: float
    pitch_deg: float


class StationDef(_S):
    id: str
    sol: int
    sun_azimuth_deg: float
    sun_elevation_deg: float
    pan_yaw_deg: list[float] = [80.0, 40.0, 0.0, -40.0, -80.0]
    pan_pitch_deg: float = -28.0
    pairs: list[PairDef] | None = Field(None, description="explicit mast angles per pair; replaces the pan when given")

    def pair_angles(self) -> list[tuple[float, float]]:
        if self.pairs is not None:
            return [(p.yaw_deg, p.pitch_deg) for p in self.pairs]
        return [(y, self.pan_pitch_deg) for y in self.pan_yaw_deg]


class Scenario(_S):
    seed: int = 2026
    rover_config: str = "zhurong-nominal"
    site_frame: str = "site_sample"
    terrain: TerrainParams = TerrainParams()
    station_a_ned_m: tuple[float, float] = (-8.0, -4.0)
    station_a_heading_deg: float = 30.0
    drive_to_target: str = Field(description="the out-of-range target of A that B drives toward")
    drive_stop_m: float = Field(4.0, description="B stops this far (horizontal, from the mast) from that target")
    stations: list[StationDef]
    targets: list[TargetDef]
    odometry_position_error_frac: float = 0.07
    odometry_heading_error_deg: float = 2.0
    # the 1-sigma the telemetry states (station.yaml) for a later station
    odometry_position_sigma_frac: float = Field(0.1, gt=0, description="of the traverse")
    odometry_heading_sigma_deg: float = Field(3.0, gt=0)
    imu_attitude_sigma_deg: float = Field(0.1, gt=0)
    imu_attitude_error_deg: float = 0.08
    mast_angle_error_deg: float = 0.02
    # rays per pixel side for the navcam images: 2 averages 2 x 2 rays per pixel (the pixel's area: less of the
    # aliasing one ray per pixel centre leaves in sub-pixel structure); 4x the rays
    render_supersample: int = Field(1, ge=1, le=4)

    @classmethod
    def load(cls, path: str | Path) -> "Scenario":
        return load_model(path, cls).model


def _mast_ne(T_site_rover: np.ndarray, model: RoverModel) -> np.ndarray:
    return transform_points(T_site_rover, model.T_rover("mast_yaw")[:3, 3])[:2]


def _polar(origin_ne, heading_deg, range_m, bearing_deg):
    a = np.deg2rad(heading_deg + bearing_deg)
    return np.array([origin_ne[0] + range_m * np.cos(a), origin_ne[1] + range_m * np.sin(a)])


def _yaml(data) -> str:
    return yaml.safe_dump(data, sort_keys=False, default_flow_style=None, width=120)



def place_targets(targets, poses: dict, mast: dict, rocks: list, patches: list, clear: list) -> dict:
    """Each scenario target placed at its range and bearing from its station's mast (``poses``: station id ->
    (north-east, heading deg); ``mast``: station id -> the mast's north-east): a rock or a bright soil patch,
    with a clearing around it and, for an ``occluder`` target, a rock 0.75 m in front of it; the lists are
    extended in place.  Returns {target id: north-east (m)}."""
    tpos = {}
    for t in targets:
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
    return tpos



def true_targets(terrain, targets, tpos: dict) -> dict:
    """The true point (site NED, m) of each placed target: a rock's top (the placed rock is the one whose centre
    is nearest: random rocks are cleared around it), a soil target's ground."""
    out = {}
    for t in targets:
        ne = tpos[t.id]
        if t.kind == "rock":
            dists = [np.hypot(r.vertices[:, 0].mean() - ne[0], r.vertices[:, 1].mean() - ne[1]) for r in terrain.rocks]
            out[t.id] = terrain.rocks[int(np.argmin(dists))].top_ned.astype(float)
        else:
            g = terrain.height_at(ne[:1], ne[1:])[0]
            out[t.id] = np.array([ne[0], ne[1], -g])
    return out

class Builder:
    """Builds a scenario's station archives under ``out_dir`` (``A/``, ``B/``)."""

    def __init__(self, scenario: Scenario, log=print):
        self.sc = scenario
        self.log = log
        cfg, path, _ = load_rover_config(scenario.rover_config)
        self.plan_cfg_dict = read_data(path)[0]
        self.plan_model = RoverModel(cfg, path)
        rng = np.random.default_rng(scenario.seed + 101)
        true_dict = perturb_rover_config(self.plan_cfg_dict, rng)
        self.true_cfg_dict = true_dict
        self.true_model = RoverModel(RoverConfig.model_validate(true_dict))

    # -------------------------------------------------------------- layout
    def layout(self):
        """Decide station poses and target positions before the terrain exists (on a flat guess),
        then refine on the generated terrain.  Returns (terrain, stations dict, targets dict)."""
        sc = self.sc
        base = sc.terrain
        # first pass: a terrain without the placed features, to put the rovers down
        rough = SyntheticTerrain(base.model_copy(update={"rock_density_per_m2": 0.0, "n_craters": 0}))
        a_ne = np.array(sc.station_a_ned_m)
        Ta, _, _ = place_rover(rough, *a_ne, sc.station_a_heading_deg)
        mast_a = _mast_ne(Ta, self.plan_model)
        drive_t = next(t for t in sc.targets if t.id == sc.drive_to_target)
        goal = _polar(mast_a, sc.station_a_heading_deg, drive_t.range_m, drive_t.bearing_deg)
        # B: drive from A toward the goal, stop drive_stop_m short; B heads at the goal
        d = goal - a_ne
        dist = np.linalg.norm(d)
        b_ne = a_ne + d / dist * (dist - sc.drive_stop_m - 0.6)
        b_heading = float(np.rad2deg(np.arctan2(d[1], d[0])))
        Tb, _, _ = place_rover(rough, *b_ne, b_heading)
        poses = {"A": (a_ne, sc.station_a_heading_deg), "B": (b_ne, b_heading)}
        mast = {"A": mast_a, "B": _mast_ne(Tb, self.plan_model)}
        rocks, patches, clear = list(base.rocks), list(base.patches), list(base.clearings)
        clear += [(float(a_ne[0]), float(a_ne[1]), 2.0), (float(b_ne[0]), float(b_ne[1]), 2.0)]
        tpos = place_targets(sc.targets, poses, mast, rocks, patches, clear)
        params = base.model_copy(update={"rocks": rocks, "patches": patches, "clearings": clear})
        terrain = SyntheticTerrain(params)
        stations = {}
        for sd in sc.stations:
            ne, hd = poses[sd.id]
            T, pos, hpr = place_rover(terrain, *ne, hd)
            stations[sd.id] = {"T": T, "position": pos, "hpr": hpr}
        return terrain, stations, true_targets(terrain, sc.targets, tpos)

    # -------------------------------------------------------------- build
    def build(self, out_dir: Path, only: set[str] | None = None) -> dict:
        """Write the station archives (``only``: just these stations; the others' random draws are
        still taken, so a station comes out the same built alone or with the rest).

        Returns timings and every station's telemetry pose (``telemetry``), also of those not written.
        """
        sc = self.sc
        t0 = time.perf_counter()
        terrain, stations, targets = self.layout()
        scene = Scene(terrain)
        pool = RenderPool(scene)  # renders on both cores
        self.log(f"terrain {terrain.h.shape[0]}x{terrain.h.shape[1]} nodes, {len(terrain.rocks)} rocks "
                 f"({time.perf_counter() - t0:.1f} s)")
        grid = GridSpec(float(terrain.north[0]), float(terrain.east[0]), terrain.params.cell_m, *terrain.h.shape)
        dem = scene.truth_dem()
        albedo = scene.truth_albedo(dem)
        rng = np.random.default_rng(sc.seed + 202)
        timings = {"render_s": [], "telemetry": {}}
        prev_T = None
        for k, sd in enumerate(sc.stations):
            write = only is None or sd.id in only
            st = stations[sd.id]
            root = out_dir / sd.id
            light = Lighting.from_az_el(sd.sun_azimuth_deg, sd.sun_elevation_deg)
            T_true = st["T"]
            # telemetry: A defines the site frame (its pose is known by definition, attitude from
            # the IMU); later stations carry odometry error relative to the previous station
            pos_t, hpr_t = st["position"], st["hpr"]
            att_err = rng.normal(0, sc.imu_attitude_error_deg, 2)
            if prev_T is None:
                # the first station defines the site frame: its navigation solution is exact by definition
                pos_k = pos_t.copy()
                hpr_k = np.array(hpr_t, dtype=float)
                sig = {"position_sigma_m": 0.0, "heading_sigma_deg": 0.0, "attitude_sigma_deg": 0.0}
            else:
                trav = float(np.linalg.norm(pos_t[:2] - prev_T[:2, 3][:2]))
                ang = rng.uniform(0, 2 * np.pi)
                err = sc.odometry_position_error_frac * trav
                pos_k = pos_t + np.array([err * np.cos(ang), err * np.sin(ang), rng.normal(0, 0.02)])
                dh = sc.odometry_heading_error_deg * rng.choice([-1.0, 1.0]) * rng.uniform(0.6, 1.0)
                hpr_k = np.array([hpr_t[0] + dh, hpr_t[1] + att_err[0], hpr_t[2] + att_err[1]])
                sig = {"position_sigma_m": round(sc.odometry_position_sigma_frac * trav, 3),
                       "heading_sigma_deg": sc.odometry_heading_sigma_deg, "attitude_sigma_deg": sc.imu_attitude_sigma_deg}
            pose_k = {"position_ned_m": [round(float(v), 4) for v in pos_k], "heading_deg": round(float(hpr_k[0]), 4),
                      "pitch_deg": round(float(hpr_k[1]), 4), "roll_deg": round(float(hpr_k[2]), 4), **sig}
            timings["telemetry"][sd.id] = pose_k
            angles = sd.pair_angles()
            if not write:
                rng.normal(0, sc.mast_angle_error_deg, (len(angles), 2))  # the draws the station would take
                prev_T = T_true
                continue
            (root / "navcam").mkdir(parents=True, exist_ok=True)
            (root / "truth").mkdir(parents=True, exist_ok=True)
            pairs, mast_truth, jobs = [], [], []
            for i, (yaw, pitch) in enumerate(angles):
                pid = f"{i:03d}"
                e = rng.normal(0, sc.mast_angle_error_deg, 2)
                yt, pt = yaw + e[0], pitch + e[1]
                for side in ("left", "right"):
                    cam = self.true_model.camera(f"navcam_{side}")
                    T_site_cam = T_true @ self.true_model.T_rover(cam.frame, yt, pt)
                    seed = int(hashlib.sha256(f"{sc.seed}/{sd.id}/{pid}/{side}".encode()).hexdigest()[:8], 16)
                    jobs.append((root / "navcam" / f"{pid}_{side}.png",
                                 RenderJob(cam, T_site_cam, light, seed, sc.render_supersample)))
                pairs.append({"id": pid, "yaw_deg": float(yaw), "pitch_deg": float(pitch), "exposure_ms": 12.0})
                mast_truth.append({"id": pid, "yaw_deg": float(yt), "pitch_deg": float(pt)})
            for (path, _), (img, secs) in zip(jobs, pool.render([j for _, j in jobs])):
                timings["render_s"].append(secs)
                ok, buf = cv2.imencode(".png", img)
                atomic_write_bytes(path, buf.tobytes())
            self.log(f"station {sd.id}: {len(pairs)} pairs rendered")
            info = {"id": sd.id, "sol": sd.sol, "site_frame": sc.site_frame, "rover_config": sc.rover_config,
                    "rover_pose": pose_k, "start_utc": f"sol {sd.sol} 10:30 LMST", "end_utc": f"sol {sd.sol} 11:05 LMST",
                    "note": "synthetic station built by mastaim from sample_data/scenario.yaml"}
            atomic_write_text(root / "station.yaml", _yaml(info))
            atomic_write_text(root / "navcam.yaml", _yaml({"camera_left": "navcam_left", "camera_right": "navcam_right",
                                                           "pairs": pairs}))
            # targets picked at this station
            T_known = T_site_rover_from_pose(pose_k["position_ned_m"], pose_k["heading_deg"], pose_k["pitch_deg"],
                                             pose_k["roll_deg"])
            tlist = []
            for t in sc.targets:
                if t.station != sd.id:
                    continue
                p_site_true = targets[t.id]
                # the scientist picks on this station's own reconstruction: the site coordinates
                # are those of the known pose (truth mapped through telemetry)
                p_rover = transform_points(invert_T(T_true), p_site_true)
                p_site_known = transform_points(T_known, p_rover)
                entry = {"id": t.id, "range_m": list(t.allowed_range_m)}
                if t.pick == "navcam":
                    entry["navcam"] = self._navcam_pick(p_rover, pairs, mast_truth)
                else:
                    entry["site_ned_m"] = [round(float(v), 4) for v in p_site_known]
                entry["note"] = t.note or f"{t.kind} target"
                tlist.append(entry)
            if tlist:
                atomic_write_text(root / "targets.yaml", _yaml({"targets": tlist}))
            # truth
            pos_true, hpr_true = st["position"], st["hpr"]
            atomic_write_text(root / "truth" / "pose.yaml", _yaml({
                "position_ned_m": [float(v) for v in pos_true], "heading_deg": float(hpr_true[0]),
                "pitch_deg": float(hpr_true[1]), "roll_deg": float(hpr_true[2])}))
            atomic_write_text(root / "truth" / "rover_true.yaml", _yaml(self.true_cfg_dict))
            atomic_write_text(root / "truth" / "mast.yaml", _yaml({"pairs": mast_truth}))
            atomic_write_text(root / "truth" / "scene.yaml", _yaml({
                "terrain": json.loads(terrain.params.model_dump_json()),
                "sun": {"azimuth_deg": sd.sun_azimuth_deg, "elevation_deg": sd.sun_elevation_deg}}))
            atomic_write_text(root / "truth" / "targets.yaml", _yaml({"targets": [
                {"id": t.id, "kind": t.kind, "station": t.station, "site_ned_m": [float(v) for v in targets[t.id]],
                 "occluded_from_station": t.station if t.occluder else None} for t in sc.targets]}))
            write_geotiff(root / "truth" / "dem.tif", dem, grid, nodata=float("nan"), tags={"value": "height_up_m"})
            write_geotiff(root / "truth" / "albedo.tif", albedo, grid, tags={"value": "albedo"})
            prev_T = T_true
        pool.close()
        return {"seconds": time.perf_counter() - t0, "render_s": timings["render_s"], "telemetry": timings["telemetry"]}

    def _navcam_pick(self, p_rover, pairs, mast_truth) -> dict:
        """The pixel where the target appears in the left image of the pair that sees it nearest the centre."""
        best = None
        for pr, mt in zip(pairs, mast_truth):
            cam = self.true_model.camera("navcam_left")
            T = self.true_model.T(cam.frame, "rover", mt["yaw_deg"], mt["pitch_deg"])
            pc = T[:3, :3] @ p_rover + T[:3, 3]
            if pc[2] <= 0:
                continue
            uv = cam.project(pc[None])[0]
            if not cam.in_image(uv[None], 50)[0]:
                continue
            d = np.hypot(uv[0] - cam.cx_px, uv[1] - cam.cy_px)
            if best is None or d < best[0]:
                best = (d, pr["id"], uv)
        if best is None:
            raise BadInput("a navcam-picked target is seen by no pair", field="targets")
        return {"pair": best[1], "u": round(float(best[2][0]), 2), "v": round(float(best[2][1]), 2)}
