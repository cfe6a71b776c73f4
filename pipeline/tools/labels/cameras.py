"""Every camera model of a set of label files: PDS3 labels (MSL, MER) and raw-image JSON (Mars 2020).

:func:`import_camera` reads one file into an :class:`ImportedCamera`: the
label's model type (CAHV, CAHVOR, CAHVORE), the camera (a
:class:`pipeline.cameras.cahvor.CahvorCamera` / ``CahvoreCamera`` in the
label's reference frame, for the image the label describes; CAHV is CAHVOR
with O = A and R = 0), where its CAHVORE linearity came from, the mast angles
(deg), and what mastaim can do with it (``use``): a camera of a rover config
(MSL Navcams: msl-curiosity) or reported as what it is (a camera no mastaim
rover config carries: MER Navcam/Pancam/Hazcam, MSL Hazcams, Mars 2020
Navcams).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from pipeline.cameras.cahvor import CahvorCamera, cahvor_from_components, label_linearity
from pipeline.errors import BadInput
from pipeline.formats.pds3 import read_label
from pipeline.formats.raw_metadata import read_raw_metadata

HOSTS = {"MSL": "Curiosity (MSL)", "MER1": "Opportunity (MER-B)", "MER2": "Spirit (MER-A)", "M20": "Perseverance (M2020)"}
#: the instruments of a mastaim rover config: (host, instrument id prefix) -> config
CONFIGS = {("MSL", "NAV_LEFT"): "msl-curiosity", ("MSL", "NAV_RIGHT"): "msl-curiosity"}


@dataclass(frozen=True)
class ImportedCamera:
    """One file's camera model: ``kind`` is the label's MODEL_TYPE; ``camera`` in ``reference_frame``."""

    source: str
    product_id: str
    rover: str
    instrument: str
    kind: str
    camera: CahvorCamera
    reference_frame: str
    linearity_source: str | None  # CAHVORE only
    mast_az_deg: float | None
    mast_el_deg: float | None
    config: str | None  # the mastaim rover config this camera belongs to, if any
    use: str  # what mastaim does with it (one line)

    def summary(self) -> str:
        lin = f", linearity {self.camera.linearity:g} ({self.linearity_source})" if self.kind == "CAHVORE" else ""
        return (f"{Path(self.source).name}: {self.rover} {self.instrument} {self.kind} {self.camera.width_px}x"
                f"{self.camera.height_px} px in {self.reference_frame}{lin}; {self.use}")


def _use(host: str, instrument: str) -> tuple[str | None, str]:
    for (h, prefix), cfg in CONFIGS.items():
        if host == h and instrument.startswith(prefix):
            return cfg, f"a camera of the rover config {cfg} (fit it with pipeline.tools.labels.fit)"
    return None, ("reported only: no mastaim rover config carries this camera (its model projects and unprojects; "
                  "a config of its own needs the mast chain fitted to many such labels)")


def import_camera(path: str | Path) -> ImportedCamera:
    """The camera model of one PDS3 label (``*.LBL``, ``*.lbl``) or raw-image ``*-metadata.json``."""
    path = Path(path)
    if path.suffix.lower() == ".json":
        m = read_raw_metadata(path)
        host, inst, pid = "M20", m.instrument, m.image_id
        size, rec_model, az, el = m.size_px, m.model, m.mast_az_deg, m.mast_el_deg
    elif path.suffix.lower() == ".lbl":
        r = read_label(path)
        host, inst, pid = r.instrument_host, r.instrument_id, r.product_id
        size, rec_model = (r.line_samples, r.lines), r.model
        az, el = r.angle_deg("AZIMUTH-MEASURED"), r.angle_deg("ELEVATION-MEASURED")
    else:
        raise BadInput(f"not a label: suffix {path.suffix!r}; expected .LBL or -metadata.json", file=str(path))
    comps = rec_model.components
    lin_src = label_linearity(comps)[1] if rec_model.kind == "CAHVORE" else None
    cam = cahvor_from_components(pid, rec_model.reference_frame, size, comps, rec_model.kind)
    cfg, use = _use(host, inst)
    return ImportedCamera(str(path), pid, HOSTS.get(host, host or "unknown rover"), inst, rec_model.kind, cam,
                          rec_model.reference_frame, lin_src, az, el, cfg, use)


def find_camera_files(root: str | Path) -> list[Path]:
    """Every PDS3 label and raw-image metadata JSON under ``root`` (sorted)."""
    root = Path(root)
    if root.is_file():
        return [root]
    if not root.is_dir():
        raise BadInput("label folder not found", file=str(root))
    return sorted(p for p in root.rglob("*") if p.suffix.lower() == ".lbl" or p.name.endswith("-metadata.json"))


def round_trip_px(cam: CahvorCamera, n: int = 41, range_m: float = 10.0) -> float:
    """Max pixel error (px) of project(C + range * unproject(uv)) over an ``n``² grid spanning the image's pixel edges.

    CAHVORE rays start on the axis (:meth:`ray_origins`), so the points are taken along the rays from there.
    """
    u = np.linspace(-0.5, cam.width_px - 0.5, n)
    v = np.linspace(-0.5, cam.height_px - 0.5, n)
    uv = np.array([(a, b) for b in v for a in u])
    P = cam.ray_origins(uv) + range_m * cam.unproject(uv)
    return float(np.abs(cam.project(P) - uv).max())
