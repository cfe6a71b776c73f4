"""Digests of the parts of a rover config a stage reads (SPEC §11: fine-grained inputs).

A stage's key covers only what it uses of the rover: the stereo stage the
navcam calibration (both cameras' intrinsics and the frames between their
optical frames), the cloud stage the chain from ``rover`` to the left navcam,
the aim stage the chain to the MSCam and its intrinsics.  A new MSCam
boresight therefore changes the aim key and leaves the terrain keys alone.
"""

from __future__ import annotations

import hashlib
import json

from pipeline.rover.model import RoverModel
from pipeline.run.runner import Digest


def spec_digest(model: RoverModel, frames: list[str], cameras: list[str], limits: bool = True) -> Digest:
    """sha256 of the config entries of ``frames`` and ``cameras`` (canonical JSON of the validated specs);
    ``limits=False`` leaves the joints' ``limits_deg`` out (the geometry at given angles does not use them)."""
    def frame(f):
        d = model.config.frames[f].model_dump(mode="json")
        if not limits and isinstance(d.get("joint"), dict):
            d["joint"].pop("limits_deg", None)
        return d

    part = {"frames": {f: frame(f) for f in sorted(set(frames))},
            "cameras": {c: model.config.cameras[c].model_dump(mode="json") for c in sorted(set(cameras))}}
    return Digest(hashlib.sha256(json.dumps(part, sort_keys=True).encode()).hexdigest())


def chain_part(model: RoverModel, camera: str) -> Digest:
    """The chain ``rover`` -> the camera's optical frame with its joints' limits, and the camera's intrinsics:
    what aiming reads (a command must lie within the limits)."""
    return spec_digest(model, model.chain(model.camera(camera).frame), [camera])


def capture_part(model: RoverModel, camera: str) -> Digest:
    """The chain ``rover`` -> the camera's optical frame without the joints' limits, and its intrinsics: what
    the stages that place recorded images read (the navcams' captures were taken at the angles they record,
    whatever the limits say), so a new yaw limit leaves the terrain alone."""
    return spec_digest(model, model.chain(model.camera(camera).frame), [camera], limits=False)


def stereo_part(model: RoverModel, left: str, right: str) -> Digest:
    """What rectification uses: both cameras and the frames between their optical frames."""
    cl, cr = model.chain(model.camera(left).frame), model.chain(model.camera(right).frame)
    between = set(cl).symmetric_difference(cr)
    return spec_digest(model, sorted(between), [left, right])


def body_part(model: RoverModel) -> Digest:
    """The rover body box (the ``rover_body`` check of the aim stage)."""
    body = model.config.body
    return Digest(hashlib.sha256(json.dumps(body.model_dump(mode="json") if body else None).encode()).hexdigest())


def calibration_part(model: RoverModel) -> Digest:
    """The config's calibration block (fitted covariance, control error): what the per-command 3-sigma uses."""
    cal = model.config.calibration
    text = json.dumps(cal.model_dump(mode="json") if cal is not None else None, sort_keys=True)
    return Digest(hashlib.sha256(text.encode()).hexdigest())
