"""Displacement between two terrain workspaces, committed in the new station's workspace.

The result (``stages/displacement/displacement.json``) is keyed by both
stations' stereo keys and the settings, so it is reused while fresh and
recomputed when either station's terrain changes.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json

import numpy as np

from pipeline.frames import T_site_rover_from_pose
from pipeline.rover_model import RoverModel
from pipeline.station import Station
from pipeline.workspace import Workspace

from .estimate import Displacement, DisplacementSettings, estimate
from .features3d import StationFeatures


def _key(ws_a: Workspace, ws_b: Workspace, s: DisplacementSettings) -> str:
    parts = [ws_a.manifest("stereo")["key"], ws_b.manifest("stereo")["key"], json.dumps(dataclasses.asdict(s), sort_keys=True)]
    for m in ("estimate", "features3d", "run"):
        parts.append(hashlib.sha256(open(__file__.replace("run.py", f"{m}.py"), "rb").read()).hexdigest())
    return hashlib.sha256("|".join(parts).encode()).hexdigest()


def displacement(ws_a: Workspace, st_a: Station, ws_b: Workspace, st_b: Station, model: RoverModel,
                 s: DisplacementSettings | None = None) -> tuple[Displacement, bool]:
    """(result, reused) for station B relative to A; raises TargetRefused when a gate fails."""
    s = s or DisplacementSettings()
    key = _key(ws_a, ws_b, s)
    m = ws_b.manifest("displacement")
    if m is not None and m.get("key") == key and ws_b.outputs_intact("displacement")[0]:
        d = json.loads(ws_b.path("displacement", "displacement.json").read_text())
        T = T_site_rover_from_pose(d["position_ned_m"], d["heading_deg"], d["pitch_deg"], d["roll_deg"])
        res = Displacement(T, np.array(d["position_ned_m"]), np.array([d["heading_deg"], d["pitch_deg"], d["roll_deg"]]),
                           np.array(d["cov6"]), d["inliers"], d["matches"], [tuple(p) for p in d["pairs"]], d["rms_px"],
                           d["spread_m"], np.array(d["position_ned_m"]) - np.array(d["correction_m"]),
                           np.array([d["heading_deg"] - d["heading_correction_deg"], 0, 0]), d["gates"])
        return res, True
    res = estimate(StationFeatures(st_a, ws_a, model), StationFeatures(st_b, ws_b, model), s)
    with ws_b.staging("displacement") as tmp:
        (tmp / "displacement.json").write_text(json.dumps({"from_station": st_a.id, "to_station": st_b.id,
                                                           **res.as_dict()}, indent=2))
        ws_b.commit("displacement", tmp, {"stage": "displacement", "key": key})
    return res, False
