"""The command sheet (SPEC §9): build, validate against the JSON Schema, write atomically, render.

Schema: ``pipeline/schemas/command_sheet.schema.json`` (``mastaim.command_sheet/1``).
A sheet is written only after it validates; the JSON and its text rendering
are each replaced atomically.  Failed targets appear under ``refused`` with
their reason and get no command.
"""

from __future__ import annotations

import json
import subprocess
from datetime import datetime, timezone
from functools import lru_cache
from pathlib import Path

import jsonschema

from . import __version__
from .atomic import atomic_write_text
from .errors import MastaimError

SCHEMA_ID = "mastaim.command_sheet/1"
SCHEMA_PATH = Path(__file__).resolve().parent / "schemas" / "command_sheet.schema.json"
#: Size cap of a sheet read back (bytes): a sheet of a few hundred commands is well under it.
SHEET_MAX_BYTES = 16 * 1024 * 1024


@lru_cache(maxsize=1)
def schema() -> dict:
    return json.loads(SCHEMA_PATH.read_text(encoding="utf-8"))


@lru_cache(maxsize=1)
def software_version() -> dict:
    """Package version plus the git commit of the source tree when there is one."""
    commit = None
    try:
        out = subprocess.run(["git", "rev-parse", "HEAD"], cwd=Path(__file__).parent, capture_output=True,
                             text=True, timeout=5)
        if out.returncode == 0:
            commit = out.stdout.strip()
    except (OSError, subprocess.SubprocessError):
        pass
    return {"name": "mastaim", "version": __version__, "git_commit": commit}


def build_sheet(*, station: str | None, rover, inputs: list[dict], settings, rover_pose: dict | None,
                current_mast_deg, commands: list[dict], refused: list[dict]) -> dict:
    """Assemble a sheet dict (not yet validated)."""
    return {
        "schema": SCHEMA_ID,
        "software": software_version(),
        "created_utc": datetime.now(timezone.utc).strftime("%Y-%m-%dT%H:%M:%SZ"),
        "station": station,
        "rover": {"name": rover.name, "file": str(rover.path) if rover.path else None, "sha256": rover.sha256},
        "inputs": inputs,
        "settings": {"sha256": settings.sha256(), "values": settings.model_dump(mode="json")},
        "rover_pose": rover_pose,
        "current_mast_deg": {"yaw_deg": float(current_mast_deg[0]), "pitch_deg": float(current_mast_deg[1])},
        "commands": commands,
        "refused": refused,
    }


def validate_sheet(sheet: dict) -> None:
    """Raise MastaimError (exit 1) if the sheet breaks the schema: a bug, never uplinked."""
    try:
        jsonschema.validate(sheet, schema(), cls=jsonschema.Draft202012Validator)
    except jsonschema.ValidationError as exc:
        path = "/".join(str(p) for p in exc.absolute_path)
        raise MastaimError(f"command sheet fails its schema at {path or '/'}: {exc.message}") from None


def to_json(sheet: dict) -> str:
    return json.dumps(sheet, indent=2, sort_keys=False) + "\n"


def write_sheet(sheet: dict, path: str | Path) -> tuple[Path, Path]:
    """Validate, then atomically write ``path`` (JSON) and ``path`` with suffix .txt (rendering)."""
    validate_sheet(sheet)
    path = Path(path)
    txt = path.with_suffix(".txt")
    atomic_write_text(txt, render_text(sheet))
    atomic_write_text(path, to_json(sheet))
    return path, txt


def load_sheet(path: str | Path) -> dict:
    """Read a sheet through the strict loading path, validate it against the schema; ids must be safe ids."""
    import re

    from .errors import BadInput
    from .physical import ID_PATTERN
    from .strict_io import read_data

    if Path(path).suffix.lower() != ".json":
        raise BadInput("a command sheet is a .json file", file=str(path))
    sheet, _ = read_data(path, max_bytes=SHEET_MAX_BYTES)
    try:
        jsonschema.validate(sheet, schema(), cls=jsonschema.Draft202012Validator)
    except jsonschema.ValidationError as exc:
        raise BadInput(f"not a valid {SCHEMA_ID} sheet: {exc.message[:200]}", file=str(path),
                       field="/".join(str(p) for p in exc.absolute_path) or None) from None
    for part in ("commands", "refused"):
        for i, c in enumerate(sheet[part]):
            if not re.match(ID_PATTERN, c["target_id"]):
                raise BadInput(f"target id {c['target_id'][:80]!r} is not a safe id (letters, digits, _ - ., at most "
                               "64)", file=str(path), field=f"{part}/{i}/target_id")
    return sheet


def render_text(sheet: dict) -> str:
    """Human-readable rendering for the uplink review."""
    lines = [
        f"MASTAIM COMMAND SHEET  ({sheet['schema']})",
        f"station      : {sheet['station'] or '-'}",
        f"rover        : {sheet['rover']['name']}  sha256 {str(sheet['rover']['sha256'])[:12]}",
        f"software     : {sheet['software']['name']} {sheet['software']['version']}"
        f"  {str(sheet['software']['git_commit'] or '')[:12]}",
        f"created (UTC): {sheet['created_utc']}",
        f"mast before  : yaw {sheet['current_mast_deg']['yaw_deg']:.3f} deg, pitch {sheet['current_mast_deg']['pitch_deg']:.3f} deg",
        "",
        f"{'target':<14}{'flow':<14}{'yaw_deg':>10}{'pitch_deg':>11}{'range_m':>9}  {'windows':<22}"
        f"{'3sig_deg':>9}{'margin_px':>11}  flag",
    ]
    for c in sheet["commands"]:
        m = c["aiming_error"]
        lines.append(
            f"{c['target_id']:<14}{c['flow']:<14}{c['mast']['yaw_deg']:>10.4f}{c['mast']['pitch_deg']:>11.4f}"
            f"{c['range_m']:>9.3f}  {','.join(map(str, c['mscam']['roi_windows'])):<22}"
            f"{m['three_sigma_deg']:>9.3f}{min(m['margin_px']):>11.1f}  {'3SIGMA-OUT' if m['flagged'] else 'ok'}"
        )
    if sheet["refused"]:
        lines += ["", "REFUSED (no command):"]
        for r in sheet["refused"]:
            lines.append(f"  {r['target_id']}: [{r['check']}] {r['reason']}")
    lines += ["", "inputs:"]
    for i in sheet["inputs"]:
        lines.append(f"  {i['role']:<10} {i['path']}  sha256 {i['sha256'][:12]}")
    return "\n".join(lines) + "\n"
