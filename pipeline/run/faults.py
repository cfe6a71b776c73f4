"""Deterministic fault injection for the crash tests (no timing involved).

``MASTAIM_FAULT=<stage>:<k>`` makes the process kill itself (SIGKILL, no clean-up
of any kind) at the k-th progress report of that stage; ``<stage>:commit`` kills
it after the stage wrote all its outputs and its manifest into the staging
folder, just before the folder is renamed into place; ``<stage>:hold=<path>``
pauses at the stage's first progress report until ``<path>`` exists (at most
10 min), so a test can act while the run provably holds its workspace.  Unset,
nothing happens.
"""

from __future__ import annotations

import os
import signal
import time
from pathlib import Path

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
    if spec is not None and spec[0] == stage and spec[1].startswith("hold="):
        return _holding(Path(spec[1][5:]), progress)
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


def _holding(release: Path, progress):
    held = [False]

    def wrapped(frac: float, msg: str = ""):
        progress(frac, msg)
        if not held[0]:
            held[0] = True
            deadline = time.monotonic() + 600.0
            while not release.exists() and time.monotonic() < deadline:
                time.sleep(0.02)

    return wrapped


def point(stage: str, tag: str) -> None:
    """A named fault point (``commit``)."""
    spec = _spec()
    if spec is not None and spec == (stage, tag):
        _die()
