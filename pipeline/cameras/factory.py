"""The camera of a rover-config entry, any model kind: the one place that chooses the class."""

from __future__ import annotations

from pipeline.cameras.cahvor import cahvor_from_spec
from pipeline.cameras.model import CameraModel
from pipeline.cameras.pinhole import PinholeCamera


def camera_from_spec(name: str, spec) -> CameraModel:
    """The camera of a config entry (:class:`pipeline.rover.config.CameraSpec`), any model kind."""
    if getattr(spec, "model", "pinhole") == "pinhole":
        return PinholeCamera.from_spec(name, spec)
    return cahvor_from_spec(name, spec)
