"""``mastaim calibrate``: the survey parameters fitted to where the targets really landed in the returned
frames, written as a new rover config (never over an existing file or an input)."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from pipeline.errors import BadInput


@dataclass
class CalibrationRequest:
    workspaces: list[Path]
    out: Path  # the new config (.yaml)
    frames: list[Path] | None = None  # returned-frames folders, one per workspace (default WS/frames)
    fit: str | None = None  # survey groups, comma separated, or "all" (default camera_rotation)
    lever_arms: bool = False
    prior_sigma_deg: float = 0.5
    control_sigma_deg: float | None = None
    name: str | None = None  # default: the out file's stem


def calibrate_config(req: CalibrationRequest):
    """Fit and write; returns (the calibration run, the config's path)."""
    from pipeline.tools.calibrate.calibrate import calibrate, check_out, parse_groups, write_config

    if req.prior_sigma_deg <= 0 or (req.control_sigma_deg is not None and req.control_sigma_deg < 0):
        raise BadInput("--prior-sigma-deg must be > 0 and --control-sigma-deg >= 0", field="--prior-sigma-deg")
    groups = parse_groups(req.fit)
    inputs = [*req.workspaces, *(req.frames or [])]
    check_out(req.out, inputs)  # before any work: a new file, never an input
    run = calibrate(req.workspaces, req.frames, groups, lever_arms=req.lever_arms, rot_sigma_deg=req.prior_sigma_deg,
                    control_sigma_deg=req.control_sigma_deg, name=req.name or req.out.stem)
    return run, write_config(run.config, req.out, [*inputs, run.base.path])
