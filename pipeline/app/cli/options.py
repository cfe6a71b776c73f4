"""The options the verbs share, defined once: typer ``Annotated`` types (name, type, help) and factories
for the ones whose default differs by verb.  The grammar they follow is the package docstring's."""

from pathlib import Path
from typing import Annotated, Optional

import typer

#: help of every option taking several numbers (the package convention: space-separated, commas accepted)
COORDS_NOTE = "{metavar} (or {commas})"


def coords(metavar: str, what: str, *names: str):
    """An option taking ``len(metavar.split())`` values: shown as ``metavar``, given as ``N E D`` or ``N,E,D``."""
    return typer.Option(*names, metavar=metavar,
                        help=f"{what}: " + COORDS_NOTE.format(metavar=metavar, commas=metavar.replace(" ", ",")))


def rover_option(default: str):
    return typer.Option("--rover", help=f"rover config: a name under configs/rovers/ or a YAML path (default: "
                        f"{default})")


def rerun_from_option(stages: list[str]):
    cross = " (displacement only on a cross-station day)" if "displacement" in stages else ""
    return typer.Option("--rerun-from", help="recompute this stage and every later one: " + ", ".join(stages) + cross)


def out_dir_option(what: str):
    """``--out DIR``, required: the verb's folder (see the convention)."""
    return typer.Option("--out", metavar="DIR", help=f"folder {what} (required; the verb's own: a re-run refreshes "
                        "its files; never inside an input archive)")


def out_file_option(what: str):
    """``--out FILE``: never replaces an existing file unless --overwrite."""
    return typer.Option("--out", metavar="FILE", help=f"write {what} (an existing file is refused unless --overwrite)")


Json = Annotated[bool, typer.Option("--json", help="print the result as JSON on stdout (machine-readable)")]
Overwrite = Annotated[bool, typer.Option("--overwrite", help="replace output files that exist (refused otherwise)")]
Settings = Annotated[Optional[Path], typer.Option("--settings", help="settings YAML overriding the defaults")]
Targets = Annotated[Optional[Path], typer.Option("--targets", help="targets YAML (SPEC §8; default: the station's "
                                                 "targets.yaml)")]
DayRover = Annotated[Optional[str], rover_option("the one the station names")]
ThinForce = Annotated[bool, typer.Option("--force", help="accept targets on thinly supported DEM cells")]
TargetId = Annotated[str, typer.Option("--id", help="id of the single target given on the command line")]
StationArg = Annotated[Path, typer.Argument(help="station archive (station.yaml, navcam pairs, targets)")]
WsArg = Annotated[Path, typer.Argument(metavar="WS", help="workspace folder of a station's day")]
SheetArg = Annotated[Path, typer.Argument(metavar="SHEET", help="command sheet JSON")]
Block = Annotated[Optional[str], typer.Option("--block", metavar="ROWSxCOLS",
                                              help="ROI block of windows for targets without their own, e.g. 2x3 or "
                                              "1x1 (default: the rover's; refused where its 3σ does not fit)")]
RangeM = Annotated[Optional[tuple[float, float]], coords("MIN MAX", "allowed MSCam-target distance (m; default the "
                                                        "science range)", "--range-m")]
JOINT_SIGMA = "1σ error of each mast axis, for the 3σ prediction (deg)"
TARGET_SIGMA = "1σ target location error per axis (m)"
