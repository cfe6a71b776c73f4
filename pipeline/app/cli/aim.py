"""Aiming without a day: ``aim`` (targets by coordinates or a file -> a sheet) and ``error-map`` (the rover's
aiming error over a ground grid)."""

from pathlib import Path
from typing import Annotated, Optional

import typer

from .. import render
from .base import parse_block, verb
from .options import (
    JOINT_SIGMA,
    TARGET_SIGMA,
    Json,
    Overwrite,
    RangeM,
    Settings,
    TargetId,
    Targets,
    coords,
    out_dir_option,
    out_file_option,
    rover_option,
)

Tuple3 = Optional[tuple[float, float, float]]
TargetRover = Annotated[Tuple3, coords("X Y Z", "target in the rover frame (m)", "--target-rover")]
TargetSite = Annotated[Tuple3, coords("N E D", "target in the site frame (m)", "--target-site")]
PoseNed = Annotated[Tuple3, coords("N E D", "rover origin in the site frame (m)", "--pose-ned")]
Hpr = Annotated[Tuple3, coords("HEADING PITCH ROLL", "rover attitude (deg)", "--hpr")]
Current = Annotated[Optional[tuple[float, float]], coords("YAW PITCH", "current mast angles (deg; default 0 0)",
                                                          "--current")]
Station = Annotated[Optional[Path], typer.Option(help="station archive: rover pose, config, targets and mast state")]
Window = Annotated[Optional[int], typer.Option(help="top-left window (1-64) of the block; default centred")]
Block = Annotated[Optional[str], typer.Option(metavar="ROWSxCOLS", help="ROI block of windows (default: the rover's, "
                                              "2x3)")]
JointSigma = Annotated[Optional[float], typer.Option(help=JOINT_SIGMA + " (default: the settings')")]
TargetSigma = Annotated[Optional[float], typer.Option(help=TARGET_SIGMA + " (default: the settings')")]
SheetOut = Annotated[Optional[Path], out_file_option("the sheet here (JSON, plus .txt beside it)")]
AimWorkspace = Annotated[Optional[Path], typer.Option("--workspace", metavar="WS", help="the station's workspace: the "
                                                      "day's pick and visibility checks on its terrain (refuses what "
                                                      "the day refuses); without it every command is marked "
                                                      "UNCHECKED")]


@verb()
def aim(rover: Annotated[Optional[str], rover_option("the station's, else zhurong-nominal")] = None,
        station: Station = None, targets: Targets = None, target_rover: TargetRover = None,
        target_site: TargetSite = None, pose_ned: PoseNed = None, hpr: Hpr = None, target_id: TargetId = "target",
        range_m: RangeM = None, block: Block = None, window: Window = None, current: Current = None,
        settings: Settings = None, joint_sigma_deg: JointSigma = None, target_sigma_m: TargetSigma = None,
        workspace: AimWorkspace = None, json_out: Json = False, out_file: SheetOut = None,
        overwrite: Overwrite = False):
    """Solve mast yaw/pitch for targets given in rover or site coordinates -> command sheet."""
    from ..adhoc import AimRequest
    from ..adhoc_verbs import aim_to_sheet

    req = AimRequest(rover, station, targets, target_rover, target_site, pose_ned, hpr, target_id, range_m,
                     parse_block(block), window, current, settings, joint_sigma_deg, target_sigma_m,
                     workspace=workspace)
    return render.sheet_outcome(aim_to_sheet(req, out_file, overwrite), json_out, out_file)


Range2 = tuple[float, float]
Forward = Annotated[Range2, coords("MIN MAX", "grid extent along rover Z (m)", "--forward-m")]
Lateral = Annotated[Range2, coords("MIN MAX", "grid extent along rover Y (m)", "--lateral-m")]


@verb("error-map")
def error_map(rover: Annotated[str, rover_option("zhurong-nominal")] = "zhurong-nominal",
              joint_sigma_deg: Annotated[float, typer.Option(help=JOINT_SIGMA)] = 0.2,
              target_sigma_m: Annotated[float, typer.Option(help=TARGET_SIGMA)] = 0.1,
              samples: Annotated[int, typer.Option(help="Monte Carlo samples per grid cell")] = 1024,
              step_m: Annotated[float, typer.Option(help="grid step (m)")] = 0.25,
              forward_m: Forward = (1.5, 7.5), lateral_m: Lateral = (-2.0, 2.0),
              plane_x_m: Annotated[float, typer.Option(help="ground plane height, rover X (m)")] = -0.3,
              seed: Annotated[int, typer.Option(help="random seed")] = 0,
              out_dir: Annotated[Path, out_dir_option("for the maps, grid values and error_map.json")] = ...,
              json_out: Json = False):
    """Monte Carlo aiming-error maps (PNG + SVG, like the paper's Figs. 7-8), grid values (NPZ, CSV), 3σ (JSON)."""
    from ..error_map import ErrorMapRequest, write_error_map

    req = ErrorMapRequest(rover, joint_sigma_deg, target_sigma_m, samples, step_m, forward_m, lateral_m, plane_x_m,
                          seed)
    with render.fraction_bar("Monte Carlo") as bar:
        summary = write_error_map(req, out_dir, progress=bar)
    return render.error_map_outcome(summary, out_dir, json_out)
