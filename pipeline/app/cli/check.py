"""Checking the plan against the world: ``simulate`` (a sheet run on a synthetic station's truth) and
``calibrate`` (the survey parameters fitted to the returned frames -> a new rover config)."""

from pathlib import Path
from typing import Annotated, Optional

import typer

from pipeline.tools.calibrate.calibrate import DEFAULT_GROUPS, GROUPS

from .. import render
from .base import verb
from .options import Json, SheetArg, out_dir_option

FIT_HELP = (f"survey groups to fit, comma separated, or all: {', '.join(GROUPS)} (default: "
            f"{', '.join(DEFAULT_GROUPS)}; the others are mostly unobservable from frames registered against the "
            "navcam terrain, and reported so)")
CONTROL_HELP = "mast control error 1σ per axis to state in the config (default: the settings' errors.control_sigma_deg)"


@verb()
def simulate(sheet_file: SheetArg,
             station: Annotated[Path, typer.Option(help="synthetic station archive (with truth/)")],
             out_dir: Annotated[Path, out_dir_option("for the rendered MSCam frames (and OUT/frames)")],
             render_frames: Annotated[bool, typer.Option("--render/--no-render", help="render the MSCam frames (else "
                                                         "only project the true targets)")] = True,
             frames: Annotated[bool, typer.Option(help="also write the returned frames (the downlinked windows) to "
                                                  "OUT/frames for mastaim calibrate")] = True,
             json_out: Json = False):
    """Render what the MSCam sees for each command on the station's truth; report miss and block."""
    from pipeline.app.simulate import simulate as run_simulate

    with render.progress() as pf:
        res = run_simulate(sheet_file, station, out_dir, render_frames, frames, progress_factory=pf)
    return render.simulate_outcome(res, sheet_file, station, out_dir, frames, json_out)


@verb()
def calibrate(workspaces: Annotated[list[Path], typer.Argument(metavar="WS...", help="workspaces whose commands "
                                                               "came back as MSCam frames")],
              out_file: Annotated[Path, typer.Option("--out", metavar="FILE", help="the calibrated rover config to "
                                                     "write (required; a new file: never overwritten, never an "
                                                     "input)")],
              frames: Annotated[Optional[list[Path]], typer.Option("--frames", help="returned-frames folder, one per "
                                                                   "workspace in order (default WS/frames; mastaim "
                                                                   "simulate writes OUT/frames)")] = None,
              fit_groups: Annotated[Optional[str], typer.Option("--fit", help=FIT_HELP)] = None,
              lever_arms: Annotated[bool, typer.Option(help="also fit the lever arms (xyz_m of the pan, tilt and "
                                                       "MSCam frames)")] = False,
              prior_sigma_deg: Annotated[float, typer.Option(help="prior 1σ of each misalignment angle (deg)")] = 0.5,
              control_sigma_deg: Annotated[Optional[float], typer.Option(help=CONTROL_HELP)] = None,
              name: Annotated[Optional[str], typer.Option(help="name of the new config (default: the --out file's "
                                                          "stem)")] = None,
              json_out: Json = False):
    """Fit the survey parameters to where the targets really landed in the returned frames -> a new rover config."""
    from pipeline.app.calibration import CalibrationRequest, calibrate_config

    req = CalibrationRequest(workspaces, out_file, frames, fit_groups, lever_arms, prior_sigma_deg, control_sigma_deg,
                             name)
    with render.err.status(f"registering the frames of {len(workspaces)} workspace(s) and fitting ..."):
        run, path = calibrate_config(req)
    return render.calibration_outcome(run, path, json_out)
