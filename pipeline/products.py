"""Typed access to the artifacts of a workspace's stages (OpenSfM's ``dataset.py`` idea).

``save_x(out, value)`` writes artifact x into a stage's staging folder ``out``;
``load_x(ws)`` reads it back from the committed stage of workspace ``ws``;
``x_exists(ws)``.  Nothing else in the program names these files.
"""

from __future__ import annotations

import json
from pathlib import Path

from .errors import BadInput
from .results import AimResult, PickResult
from .workspace import Workspace

PICKS = ("pick", "picks.json")
AIM = ("aim", "aim.json")
DISPLACEMENT = ("displacement", "displacement.json")
SHEET = ("sheet", "sheet.json")
SHEET_TEXT = ("sheet", "sheet.txt")
REPORT = ("report", "report.md")


def _ws(ws) -> Workspace:
    return ws if isinstance(ws, Workspace) else Workspace(ws)


def _path(ws, art: tuple[str, str]) -> Path:
    return _ws(ws).path(*art)


def _exists(ws, art) -> bool:
    w = _ws(ws)
    return w.manifest(art[0]) is not None and w.path(*art).is_file()


def _load_json(ws, art) -> dict:
    if not _exists(ws, art):
        raise BadInput(f"the workspace has no committed {art[0]} stage ({art[1]})", file=str(_ws(ws).root))
    return json.loads(_path(ws, art).read_text(encoding="utf-8"))


def _save_json(out: Path, name: str, data) -> Path:
    p = Path(out) / name
    p.write_text(json.dumps(data, indent=2, sort_keys=False) + "\n", encoding="utf-8")
    return p


# pick
def save_picks(out: Path, res: PickResult) -> Path:
    return _save_json(out, PICKS[1], res.model_dump(mode="json"))


def load_picks(ws) -> PickResult:
    return PickResult.model_validate(_load_json(ws, PICKS))


def picks_exist(ws) -> bool:
    return _exists(ws, PICKS)


# aim
def save_aim(out: Path, res: AimResult) -> Path:
    return _save_json(out, AIM[1], res.model_dump(mode="json"))


def load_aim(ws) -> AimResult:
    return AimResult.model_validate(_load_json(ws, AIM))


def aim_exists(ws) -> bool:
    return _exists(ws, AIM)


# displacement (a record of the attempt, passed or not)
def save_displacement(out: Path, record: dict) -> Path:
    return _save_json(out, DISPLACEMENT[1], record)


def load_displacement(ws) -> dict:
    return _load_json(ws, DISPLACEMENT)


def displacement_exists(ws) -> bool:
    return _exists(ws, DISPLACEMENT)


# sheet
def sheet_path(ws) -> Path:
    return _path(ws, SHEET)


def sheet_exists(ws) -> bool:
    return _exists(ws, SHEET)


def load_sheet(ws) -> dict:
    from .command_sheet import load_sheet as _load

    if not sheet_exists(ws):
        raise BadInput("the workspace has no command sheet (run mastaim run first)", file=str(_ws(ws).root))
    return _load(sheet_path(ws))


# report
def report_path(ws) -> Path:
    return _path(ws, REPORT)
