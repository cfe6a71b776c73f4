"""A rover and a sheet in other tools' formats: ``mastaim rover`` (the frame tree checked, exported as
URDF and a SPICE frames kernel) and ``mastaim spice`` (the kernels of a sheet's commands)."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from pipeline.errors import BadInput
from pipeline.inputs.config_dir import CONFIG_DIR
from pipeline.rover.model import RoverModel

from .out_rules import out_file


def known_rovers() -> list[str]:
    """The names of the project's rover configs (``configs/rovers/NAME.yaml``)."""
    return sorted(p.stem for p in CONFIG_DIR.glob("*.yaml"))


def load_named_rover(ref: str, field: str = "--rover") -> RoverModel:
    """A rover by name or path; an unknown name is exit 2 listing the known configs."""
    p = Path(ref)
    if p.suffix not in (".yaml", ".yml") and not p.exists() and not (CONFIG_DIR / f"{ref}.yaml").exists() \
            and "/" not in ref:
        raise BadInput(f"file not found: no rover config {ref!r}; the known configs are {', '.join(known_rovers())} "
                       "(or give a YAML path)", file=str(CONFIG_DIR / f"{ref}.yaml"), field=field)
    return RoverModel.load(ref)


@dataclass
class RoverExport:
    model: RoverModel
    urdf: Path | None
    spice: Path | None

    def frames(self) -> list[dict]:
        """Every frame below the rover: parent, joint (or None) and its origin in the rover frame at zero (m)."""
        m, fr = self.model, self.model.config.frames
        return [{"frame": f, "parent": fr[f].parent,
                 "joint": None if fr[f].joint is None else fr[f].joint.model_dump(mode="json"),
                 "origin_in_rover_m": [float(v) for v in m.T_rover(f)[:3, 3]]} for f in m.frame_names[1:]]


def export_rover(config: str | None, rover: str | None, urdf: Path | None = None, spice: Path | None = None,
                 overwrite: bool = False) -> RoverExport:
    """Load and check the rover (the positional ``config`` or ``--rover``, not two different ones) and write
    its URDF and SPICE FK where asked."""
    from pipeline.files.atomic import atomic_write_text
    from pipeline.formats.spice import fk_kernel

    if config is not None and rover is not None and config != rover:
        raise BadInput(f"two rover configs given ({config!r} and --rover {rover!r}); give one", field="--rover")
    out_file(urdf, option="--urdf", overwrite=overwrite)
    out_file(spice, option="--spice", overwrite=overwrite)
    model = load_named_rover(rover or config or "zhurong-nominal", "--rover" if rover else "ROVER")
    if urdf:
        atomic_write_text(urdf, model.to_urdf())
    if spice:
        atomic_write_text(spice, fk_kernel(model))
    return RoverExport(model, urdf, spice)


def sheet_kernels(sheet_file: Path, out: Path, rover: str | None = None, prefix: str | None = None,
                  naif_id: int = -999, names: list[str] = (), epoch_utc: str | None = None):
    """The SPICE kernels of a sheet's commands into ``out`` (``names``: FRAME=SPICE_NAME renames; ``epoch_utc``:
    the first command's UTC, default :func:`pipeline.formats.spice.plan_epoch`'s)."""
    from pipeline.formats.spice import SpiceNaming, write_sheet_kernels
    from pipeline.products.sheet import load_sheet, sheet_rover

    from . import render

    sheet = load_sheet(sheet_file)
    render.warn_unchecked(sheet)  # kernels of commands no terrain check passed
    renames = {}
    for n in names:
        k, sep, v = n.partition("=")
        if not sep or not k or not v:
            raise BadInput(f"{n!r} is not FRAME=SPICE_NAME", field="--name")
        renames[k] = v
    model = RoverModel.load(rover) if rover else sheet_rover(sheet, sheet_file)  # the one it names, sha256-checked
    return write_sheet_kernels(sheet, model, out, SpiceNaming(prefix=prefix, naif_id=naif_id, names=renames),
                               sheet_path=sheet_file, epoch_utc=epoch_utc)


def camera_models(path: Path) -> list:
    """``mastaim cameras``: the camera model of every PDS3 label and raw-image metadata JSON under ``path`` (one
    file too), as :class:`~pipeline.tools.labels.cameras.ImportedCamera`."""
    from pipeline.tools.labels.cameras import find_camera_files, import_camera

    files = find_camera_files(path)
    if not files:
        raise BadInput("no PDS3 label (*.LBL) or raw-image *-metadata.json here", file=str(path))
    return [import_camera(f) for f in files]
