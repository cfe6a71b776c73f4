"""Configs and exports: ``rover`` (a config checked, its frames; URDF and SPICE FK), ``spice`` (the kernels of
a sheet) and ``import-labels`` (real frames indexed from PDS3 labels, stereo pairs as station archives)."""

from pathlib import Path
from typing import Annotated, Optional

import typer

from .. import render
from .base import verb
from .options import Json, Overwrite, SheetArg, out_dir_option, rover_option


@verb("rover")
def rover_cmd(config: Annotated[Optional[str], typer.Argument(metavar="[ROVER]", help="rover config name or YAML "
                                                              "path (or --rover)")] = None,
              rover: Annotated[Optional[str], rover_option("zhurong-nominal")] = None,
              urdf: Annotated[Optional[Path], typer.Option(metavar="FILE", help="write the tree as URDF here (an "
                                                           "existing file is refused unless --overwrite)")] = None,
              spice: Annotated[Optional[Path], typer.Option(metavar="FILE", help="write a SPICE frames kernel here "
                                                            "(an existing file is refused unless --overwrite)")] = None,
              overwrite: Overwrite = False, json_out: Json = False):
    """Validate a rover config, show its frames and export URDF / SPICE FK."""
    from pipeline.app.exports import export_rover

    return render.rover_outcome(export_rover(config, rover, urdf, spice, overwrite), json_out)


@verb("spice")
def spice_cmd(sheet_file: SheetArg,
              out_dir: Annotated[Path, out_dir_option("for the kernels (FK, site FK, SCLK, CK, SPK, meta-kernel)")],
              rover: Annotated[Optional[str], rover_option("the file the sheet names; its sha256 must match")] = None,
              prefix: Annotated[Optional[str], typer.Option(help="SPICE name prefix (default: the rover name's first "
                                                            "word)")] = None,
              naif_id: Annotated[int, typer.Option(help="NAIF ID of the rover (negative); frame IDs are "
                                                   "NAIF_ID*1000 - n")] = -999,
              name: Annotated[list[str], typer.Option("--name", metavar="FRAME=SPICE_NAME", help="rename one frame "
                                                      "(rover, site or a config frame)")] = [],  # noqa: B006
              json_out: Json = False):
    """SPICE kernels of a sheet: pxform/spkpos reproduce every commanded camera pose."""
    from pipeline.app.exports import sheet_kernels

    k = sheet_kernels(sheet_file, out_dir, rover, prefix, naif_id, name)
    return render.kernels_outcome(k, sheet_file, out_dir, json_out)


@verb("import-labels")
def import_labels_cmd(labels: Annotated[Path, typer.Argument(help="folder of PDS3 labels (*.LBL, searched "
                                                             "recursively)")],
                      out_dir: Annotated[Path, out_dir_option("for frames.yaml and stations/<id>/ of stereo pairs")],
                      rover: Annotated[str, rover_option("msl-curiosity")] = "msl-curiosity",
                      camera_model: Annotated[str, typer.Option(help="cameras of the archives: pinhole (fitted) or "
                                                                "cahvor (the labels')")] = "pinhole",
                      json_out: Json = False):
    """Index real frames from their PDS3 labels; stereo pairs become station archives."""
    from pipeline.app.out_rules import out_dir as check_out_dir
    from pipeline.tools.labels.archive import import_labels

    check_out_dir(out_dir, ("label folder", labels))
    return render.labels_outcome(import_labels(labels, out_dir, rover, camera_model), json_out)
