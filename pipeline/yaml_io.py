"""Compatibility names for :mod:`pipeline.strict_io`, the one strict loading path (use it directly)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from .strict_io import UNIT_SUFFIXES, validation_error_to_bad_input  # noqa: F401
from .strict_io import read_data


def read_yaml(path: str | Path) -> Any:
    """Parse a YAML (or ``.json``) file through every cap of :func:`pipeline.strict_io.read_data`."""
    return read_data(path)[0]
