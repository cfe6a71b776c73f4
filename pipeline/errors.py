"""Error types and the exit codes of SPEC §10.

Every error that reaches the CLI is one of these; its ``exit_code`` is what
``mastaim`` exits with and its message is the one-line reason printed.
"""

from __future__ import annotations


class MastaimError(Exception):
    """Anything else (exit 1)."""

    exit_code = 1


class BadInput(MastaimError):
    """Bad input (exit 2): names the file, the field, the value and what was expected."""

    exit_code = 2

    def __init__(self, message: str, *, file: str | None = None, field: str | None = None):
        self.file = file
        self.field = field
        where = ""
        if file:
            where += f"{file}"
        if field:
            where += f"{': ' if file else ''}{field}"
        super().__init__(f"{where}: {message}" if where else message)


class TargetRefused(MastaimError):
    """A target refused by a check (exit 3): behind the camera, out of limits, too near, ..."""

    exit_code = 3

    def __init__(self, target_id: str, check: str, reason: str):
        self.target_id = target_id
        self.check = check
        self.reason = reason
        super().__init__(f"target {target_id!r} refused by check {check!r}: {reason}")


class FrameError(BadInput):
    """A frame name that the rover model does not have, or a malformed transform."""
