"""Configs, exports and real data: ``rover`` (a config checked, its frames; URDF and SPICE FK), ``spice`` (the
kernels of a sheet), ``import-labels`` (real frames indexed from PDS3 labels, stereo pairs as station archives),
``cameras`` (the camera model of each label) and ``import-pair`` (one real stereo pair as a station archive)."""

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


Epoch = Annotated[Optional[str], typer.Option("--epoch", metavar="UTC", help="UTC of the first command (ISO, e.g. "
                                              "2026-03-01T10:30:00Z); default: the station's start_utc when it is "
                                              "UTC, else the sheet's created_utc")]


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
              epoch: Epoch = None, json_out: Json = False):
    """SPICE kernels of a sheet: pxform/spkpos reproduce every commanded camera pose."""
    from pipeline.app.exports import sheet_kernels

    k = sheet_kernels(sheet_file, out_dir, rover, prefix, naif_id, name, epoch_utc=epoch)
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


@verb("cameras")
def cameras_cmd(path: Annotated[Path, typer.Argument(metavar="PATH", help="a PDS3 label (*.LBL) or raw-image "
                                                     "*-metadata.json, or a folder of them (searched recursively)")],
                json_out: Json = False):
    """The camera model (CAHVOR/CAHVORE) of each label: size, frame, and what mastaim does with it."""
    from pipeline.app.exports import camera_models

    return render.cameras_outcome(camera_models(path), json_out)


Image = Annotated[Path, typer.Argument(help="navcam image (JPEG, PNG or PDS3 .LBL/.IMG)")]
Label = Annotated[Optional[Path], typer.Option(metavar="FILE", help="its PDS3 label: the mast angles from it (without: "
                                               "estimated from the ground)")]


@verb("import-pair")
def import_pair_cmd(left: Image, right: Image,
                    out_dir: Annotated[Path, out_dir_option("of the station archive (station.yaml, navcam, rover)")],
                    rover: Annotated[str, rover_option("msl-curiosity")] = "msl-curiosity",
                    string: Annotated[str, typer.Option(help="navcam string of the rover config's cameras (A or "
                                                        "B)")] = "B",
                    station_id: Annotated[str, typer.Option("--id", help="id of the station archive")] = "real",
                    sol: Annotated[int, typer.Option(help="sol of the pair (without a label)")] = 0,
                    left_label: Label = None, right_label: Label = None, json_out: Json = False):
    """One real navcam stereo pair (with or without labels) as a station archive."""
    from pipeline.app.out_rules import out_dir as check_out_dir
    from pipeline.tools.labels.real_pair import import_real_pair

    check_out_dir(out_dir, ("image folder", left.parent), ("image folder", right.parent))
    return render.real_pair_outcome(import_real_pair(left, right, out_dir, rover, string, station_id, sol, left_label,
                                                     right_label), json_out)
