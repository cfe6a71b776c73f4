"""Typed defaults for every tunable of the pipeline, in one place.

Override per run from the CLI or a YAML file (``Settings.load``); the effective
values are hashed into every command sheet.
"""

from __future__ import annotations

import hashlib
import json
from pathlib import Path

from pydantic import BaseModel, ConfigDict, Field, ValidationError

from .yaml_io import read_yaml, validation_error_to_bad_input


class _S(BaseModel):
    model_config = ConfigDict(extra="forbid")


class SolverSettings(_S):
    """Mast solver tolerances (pixels on the MSCam image)."""

    tol_px: float = Field(1e-3, gt=0)
    max_iter: int = Field(20, ge=1)
    max_step_deg: float = Field(20.0, gt=0)
    paper_eps_px: float = Field(1e-2, gt=0)
    paper_max_iter: int = Field(200, ge=1)


class ErrorModel(_S):
    """1-sigma inputs of the per-command aiming-error prediction (SPEC §5)."""

    #: 1-sigma error of each mast axis (the paper's 0.2 deg)
    joint_sigma_deg: float = Field(0.2, ge=0)
    #: 1-sigma location error per axis of a target that carries no sigma_m of its own;
    #: 2 cm is the navcam stereo error at about 7 m (z^2 sd / (f B), sd = 0.25 px).
    #: The paper's error analysis uses 0.1 m (``mastaim error-map`` default).
    target_sigma_m: float = Field(0.02, ge=0)


class ErrorMapSettings(_S):
    """Monte Carlo grid of ``mastaim error-map``: plane X = plane_x_m of the rover frame."""

    plane_x_m: float = -0.3
    forward_m: tuple[float, float] = (1.5, 7.5)
    lateral_m: tuple[float, float] = (-2.0, 2.0)
    step_m: float = Field(0.25, gt=0)
    samples: int = Field(1024, ge=16)
    seed: int = 0


class Settings(_S):
    solver: SolverSettings = SolverSettings()
    errors: ErrorModel = ErrorModel()
    error_map: ErrorMapSettings = ErrorMapSettings()

    @classmethod
    def load(cls, path: str | Path | None) -> "Settings":
        if path is None:
            return cls()
        raw = read_yaml(path) or {}
        try:
            return cls.model_validate(raw)
        except ValidationError as exc:
            raise validation_error_to_bad_input(exc, path) from None

    def sha256(self) -> str:
        return hashlib.sha256(json.dumps(self.model_dump(mode="json"), sort_keys=True).encode()).hexdigest()
