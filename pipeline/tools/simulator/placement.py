"""Put a rover on the terrain, and make the "true" rover a planning config differs from."""

from __future__ import annotations

import copy

import numpy as np

from pipeline.geometry.frames import hpr_deg_from_T_site_rover
from pipeline.geometry.ground import rest_on_ground

from .terrain import SyntheticTerrain

#: wheel contact points in the rover frame (Z forward, Y right): 6 wheels, 2.6 x 3.0 m rover
WHEELS_YZ = [(-1.2, 1.1), (1.2, 1.1), (-1.25, 0.0), (1.25, 0.0), (-1.2, -1.1), (1.2, -1.1)]
GROUND_X_M = -0.3


def place_rover(terrain: SyntheticTerrain, north_m: float, east_m: float, heading_deg: float):
    """True rover pose resting on the ground: (T_site_rover, position_ned_m, [heading, pitch, roll] deg).

    A plane is fitted to the true ground under the six wheels (``pipeline.geometry.ground.rest_on_ground``);
    rover X (up) is its normal, rover Z (forward) the heading projected onto it; the ground is at rover X = -0.3 m.
    """
    T = rest_on_ground(terrain.height_at, north_m, east_m, heading_deg, WHEELS_YZ, GROUND_X_M).T_site_rover
    p, hpr = hpr_deg_from_T_site_rover(T)
    return T, p, hpr


def perturb_rover_config(cfg: dict, rng: np.random.Generator, rot_sigma_deg: float = 0.03, xyz_sigma_m: float = 0.001,
                         stereo_rel_rot_sigma_deg: float = 0.002, stereo_rel_xyz_sigma_m: float = 0.0001,
                         zero_offset_sigma_deg: float = 0.02) -> dict:
    """A "true" rover: the planning config with small unknown survey errors.

    The stereo head moves as a whole (common error) with only a tiny relative
    error between the two navcams, as a calibrated stereo pair has.
    """
    true = copy.deepcopy(cfg)
    true["name"] = cfg["name"] + "-true"
    true["description"] = "Synthetic truth: the planning config with unknown survey errors (simulator only)."
    frames = true["frames"]
    for name, fr in frames.items():
        if name.startswith("navcam_"):
            continue
        if name == "mast_deploy":
            continue  # rpy at -90 deg pitch is a gimbal point: errors go on its neighbours
        fr["rpy_deg"] = [float(v + rng.normal(0, rot_sigma_deg)) for v in fr.get("rpy_deg", [0, 0, 0])]
        fr["xyz_m"] = [float(v + rng.normal(0, xyz_sigma_m)) for v in fr.get("xyz_m", [0, 0, 0])]
        j = fr.get("joint")
        if j and j.get("name"):
            j["zero_offset_deg"] = float(j.get("zero_offset_deg", 0.0) + rng.normal(0, zero_offset_sigma_deg))
    common_r = rng.normal(0, rot_sigma_deg, 3)
    common_t = rng.normal(0, xyz_sigma_m, 3)
    for name in ("navcam_left_optical", "navcam_right_optical"):
        if name in frames:
            fr = frames[name]
            fr["rpy_deg"] = [float(v + common_r[k] + rng.normal(0, stereo_rel_rot_sigma_deg)) for k, v in enumerate(fr["rpy_deg"])]
            fr["xyz_m"] = [float(v + common_t[k] + rng.normal(0, stereo_rel_xyz_sigma_m)) for k, v in enumerate(fr["xyz_m"])]
    return true
