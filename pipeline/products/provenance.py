"""Provenance of a command sheet: every input file and config it came from, with its sha256.

One function for every sheet writer (the daily run, ``aim``, hand-off), so the
same inputs are listed the same way whatever the entry point.
"""

from __future__ import annotations

from pathlib import Path

from pipeline.files.hashing import file_sha256


def entry(role: str, path: str | Path) -> dict:
    p = Path(path)
    return {"role": role, "path": str(p), "sha256": file_sha256(p)}


def sheet_inputs(model=None, station=None, targets_path: Path | None = None, previous_sheet: Path | None = None,
                 extra: list[tuple[str, Path]] = ()) -> list[dict]:
    """Inputs of a sheet: the rover config, the station archive's planning files (never ``truth/``),
    a targets file that is not the station's, the previous station's sheet and ``extra`` (role, path) files."""
    out = []
    if model is not None and model.path is not None:
        out.append(entry("rover", model.path))
    if station is not None:
        files = [station.root / "station.yaml", station.root / "navcam.yaml"]
        if (station.root / "targets.yaml").is_file():
            files.append(station.root / "targets.yaml")
        for p in station.navcam.pairs:
            files += [station.image_path(p.id, "left"), station.image_path(p.id, "right")]
        out += [entry(f"station:{f.relative_to(station.root)}", f) for f in files]
    if targets_path is not None and (station is None or Path(targets_path).resolve() != (station.root / "targets.yaml").resolve()):
        out.append(entry("targets", targets_path))
    if previous_sheet is not None:
        out.append(entry("previous:sheet", previous_sheet))
    out += [entry(role, p) for role, p in extra]
    return out
