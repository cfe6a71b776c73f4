"""YAML/JSON reading with errors that name the file (exit 2 on failure)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import yaml
from pydantic import ValidationError

from .errors import BadInput

#: Unit suffixes a numeric key must carry (SPEC §2).
UNIT_SUFFIXES = ("_m", "_deg", "_px", "_nm", "_s", "_ms", "_rad", "_m2", "_bits")


def read_yaml(path: str | Path) -> Any:
    """Parse a YAML file; a missing or malformed file raises :class:`BadInput` naming it."""
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise BadInput("file not found", file=str(path)) from None
    except (OSError, UnicodeDecodeError) as exc:
        raise BadInput(f"cannot read: {exc}", file=str(path)) from None
    try:
        return yaml.safe_load(text)
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        where = f" at line {mark.line + 1}, column {mark.column + 1}" if mark else ""
        problem = getattr(exc, "problem", None) or str(exc).splitlines()[0]
        raise BadInput(f"not valid YAML{where}: {problem}", file=str(path)) from None


def validation_error_to_bad_input(exc: ValidationError, file: str | Path, model_fields=None) -> BadInput:
    """Turn the first pydantic error into a one-line :class:`BadInput` with the key path."""
    err = exc.errors()[0]
    loc = ".".join(str(x) for x in err["loc"] if not str(x).startswith("function-"))
    value = err.get("input")
    if err["type"] == "extra_forbidden":
        key = str(err["loc"][-1])
        hint = ""
        if not key.endswith(UNIT_SUFFIXES) and model_fields:
            matches = [f for f in model_fields if f.startswith(key + "_")]
            if matches:
                hint = f"; keys carry their unit, did you mean {matches[0]!r}?"
        msg = f"unknown key {key!r}{hint}"
    else:
        msg = err["msg"]
        if value is not None and not isinstance(value, dict):
            msg += f" (got {value!r})"
    return BadInput(msg, file=str(file), field=loc or None)
