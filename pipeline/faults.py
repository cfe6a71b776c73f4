"""Deterministic fault injection for the crash tests (no timing involved).

``MASTAIM_FAULT=<stage>:<k>`` makes the process kill itself (SIGKILL, no clean-up
of any kind) at the k-th progress report of that stage; ``<stage>:commit`` kills
it after the stage wrote all its outputs and its manifest into the staging
folder, just before the folder is renamed into place.  Unset, nothing happens.
"""

from __future__ import annotations

import os
import signal

ENV = "MASTAIM_FAULT"


def _spec() -> tuple[str, str] | None:
    v = os.environ.get(ENV)
    if not v or ":" not in v:
        return None
    stage, at = v.split(":", 1)
    return stage, at


def _die() -> None:  # pragma: no cover - the process ends here
    os.kill(os.getpid(), signal.SIGKILL)


def counting(stage: str, progress):
    """Wrap a stage's progress callback so the k-th call kills the process when asked."""
    spec = _spec()
    if spec is None or spec[0] != stage or not spec[1].isdigit():
        return progress
    k = int(spec[1])
    calls = [0]

    def wrapped(frac: float, msg: str = ""):
        progress(frac, msg)
        calls[0] += 1
        if calls[0] >= k:
            _die()

    return wrapped


def point(stage: str, tag: str) -> None:
    """A named fault point (``commit``)."""
    spec = _spec()
    if spec is not None and spec == (stage, tag):
        _die()
