"""Displacement between two terrain workspaces, committed in the new station's workspace, passed or not.

Every attempt is written (``stages/displacement/displacement.json``, a
:class:`~.result.DisplacementResult`): the estimate, every gate with its value
and threshold, the pairs considered and used.  It is keyed by both stations'
stereo keys, their poses, the settings and this package's code, so it is reused
while fresh -- a refused attempt too: a rerun refuses again without recomputing.
"""

from __future__ import annotations

import hashlib
import json
from pathlib import Path

from pipeline.rover_model import RoverModel
from pipeline.settings import DisplacementSettings
from pipeline.station import Station
from pipeline.workspace import Workspace

from .estimate import estimate
from .features3d import StationFeatures
from .result import DisplacementResult

_CODE = sorted(Path(__file__).parent.glob("*.py"))


def _key(ws_a: Workspace, ws_b: Workspace, st_a: Station, st_b: Station, s: DisplacementSettings) -> str:
    parts = [ws_a.manifest("stereo")["key"], ws_b.manifest("stereo")["key"], s.model_dump_json(),
             st_a.info.rover_pose.model_dump_json(), st_b.info.rover_pose.model_dump_json()]
    parts += [hashlib.sha256(f.read_bytes()).hexdigest() for f in _CODE]
    for f in ("features.py", "settings.py"):
        parts.append(hashlib.sha256((Path(__file__).parents[2] / "pipeline" / f).read_bytes()).hexdigest())
    return hashlib.sha256("|".join(parts).encode()).hexdigest()


def attempt(ws_a: Workspace, st_a: Station, ws_b: Workspace, st_b: Station, model: RoverModel,
            s: DisplacementSettings | None = None) -> tuple[DisplacementResult, bool]:
    """(the attempt's record, reused) for station B relative to A; written either way."""
    s = s or DisplacementSettings()
    key = _key(ws_a, ws_b, st_a, st_b, s)
    m = ws_b.manifest("displacement")
    if m is not None and m.get("key") == key and ws_b.outputs_intact("displacement")[0]:
        d = json.loads(ws_b.path("displacement", "displacement.json").read_text())
        return DisplacementResult.from_dict(d), True
    feats = [StationFeatures(st, ws, model, s.max_features, s.feature_downscale, s.sigma_disp_px)
             for st, ws in ((st_a, ws_a), (st_b, ws_b))]
    res = estimate(*feats, s)
    with ws_b.staging("displacement") as tmp:
        (tmp / "displacement.json").write_text(json.dumps(res.as_dict(), indent=2))
        ws_b.commit("displacement", tmp, {"stage": "displacement", "key": key, "passed": res.passed,
                                          "failed_gates": res.failed_gates})
    return res, False


def displacement(ws_a: Workspace, st_a: Station, ws_b: Workspace, st_b: Station, model: RoverModel,
                 s: DisplacementSettings | None = None) -> tuple[DisplacementResult, bool]:
    """Like :func:`attempt`, but raises TargetRefused (naming every failed gate) after writing a refused attempt."""
    res, reused = attempt(ws_a, st_a, ws_b, st_b, model, s)
    return res.raise_if_failed(), reused
