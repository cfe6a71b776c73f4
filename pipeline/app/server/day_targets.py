"""The day's targets as the picking page leaves them: ``WS/day_targets.yaml``.

A targets file of SPEC §8 (``{targets: [...]}``), written by ``mastaim serve``
inside the workspace and nowhere else.  The first saved pick seeds it with the
targets the workspace's day already had (the recorded request's targets file,
else the station's ``targets.yaml``); every saved pick is then added as the
scientist made it (``dom_px``, ``navcam`` or ``site_ned_m``), so the day's pick
stage resolves it with the same code that resolved it on the page.  Building
the sheet runs the day with this file as its targets (``--targets``), which
``request.json`` then records; ``mastaim status WS`` and later re-runs read it
from there.  The file is validated before it is written and replaced
atomically; callers hold the workspace lock.
"""

from __future__ import annotations

from pathlib import Path

import yaml

from pipeline.files.atomic import atomic_write_text
from pipeline.inputs.targets import Target, TargetsFile, load_targets

FILE_NAME = "day_targets.yaml"
HEADER = ("# The day's targets as the mastaim picking page left them (SPEC §8 targets file).\n"
          "# Written by `mastaim serve`; building the sheet runs the day with this file as --targets.\n")


def path_of(ws_root: Path) -> Path:
    return Path(ws_root) / FILE_NAME


def read(ws_root: Path) -> list[Target] | None:
    """The page's day targets, or None when no pick was saved yet."""
    p = path_of(ws_root)
    return list(load_targets(p, allow_empty=True)[0].targets) if p.is_file() else None


def write(ws_root: Path, targets: list[Target]) -> Path:
    """Validate (unique ids, one pick each) and replace the file atomically."""
    tf = TargetsFile(targets=targets)
    body = {"targets": [t.model_dump(mode="json", exclude_none=True) for t in tf.targets]}
    return atomic_write_text(path_of(ws_root), HEADER + yaml.safe_dump(body, sort_keys=False, default_flow_style=None))


def upsert(current: list[Target], target: Target) -> list[Target]:
    """``current`` with ``target`` replacing the one of the same id, else appended."""
    out = [t for t in current if t.id != target.id]
    if len(out) == len(current):
        return current + [target]
    return [target if t.id == target.id else t for t in current]


def remove(current: list[Target], target_id: str) -> list[Target]:
    return [t for t in current if t.id != target_id]
