"""``mastaim error-map``: Monte Carlo aiming-error maps of a rover over a ground grid, written to a folder
(PNG + SVG like the paper's Figs. 7-8, grid values as NPZ and CSV) with their 3σ summary (``error_map.json``)."""

from __future__ import annotations

import json
import time
from dataclasses import dataclass
from pathlib import Path

from pipeline.errors import BadInput
from pipeline.products.context import roi_block

from .out_rules import out_dir as check_out_dir


@dataclass
class ErrorMapRequest:
    rover: str = "zhurong-nominal"
    joint_sigma_deg: float = 0.2  # 1σ of each mast axis (deg)
    target_sigma_m: float = 0.1  # 1σ target location error per axis (m)
    samples: int = 1024  # Monte Carlo samples per grid cell
    step_m: float = 0.25  # grid step (m)
    forward_m: tuple[float, float] = (1.5, 7.5)  # grid extent along rover Z (m)
    lateral_m: tuple[float, float] = (-2.0, 2.0)  # grid extent along rover Y (m)
    plane_x_m: float = -0.3  # ground plane height, rover X (m)
    seed: int = 0


def write_error_map(req: ErrorMapRequest, out: Path, progress=lambda frac: None) -> dict:
    """Compute the maps and write them into ``out``; returns the summary written as ``out/error_map.json``
    (3σ figures in deg, the rover, the aim pixel, seconds, and the files written)."""
    from pipeline.files.atomic import atomic_write_text
    from pipeline.inputs.settings import ErrorMapSettings
    from pipeline.rover.model import RoverModel
    from pipeline.tools.error_analysis import error_maps
    from pipeline.tools.error_analysis.plots import write_error_maps

    if req.joint_sigma_deg < 0 or req.target_sigma_m < 0 or req.samples < 16 or req.step_m <= 0:
        raise BadInput("sigmas must be >= 0, samples >= 16 and step > 0", field="error-map options")
    check_out_dir(out)
    model = RoverModel.load(req.rover)
    g = ErrorMapSettings(plane_x_m=req.plane_x_m, forward_m=req.forward_m, lateral_m=req.lateral_m, step_m=req.step_m,
                         samples=req.samples, seed=req.seed)
    aim_px = roi_block(model).centre_px  # the default block's aim pixel, as the day's
    t0 = time.perf_counter()
    maps = error_maps(model, aim_px, req.joint_sigma_deg, req.target_sigma_m, g, progress=progress)
    summary = maps.summary()
    summary["rover"] = {"name": model.name, "sha256": model.sha256}
    summary["aim_px"] = list(aim_px)
    summary["seconds"] = round(time.perf_counter() - t0, 2)
    out.mkdir(parents=True, exist_ok=True)
    summary.update(write_error_maps(maps, out))
    atomic_write_text(out / "error_map.json", json.dumps(summary, indent=2) + "\n")
    return summary
