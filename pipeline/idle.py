"""Optional work a process does while it would otherwise only wait.

A caller that knows what comes next queues a prefetch with :func:`when_idle`
(the replay, before a station's day: the next station's terrain); a place that
waits on other processes runs the queue with :func:`run_idle` before it blocks
(the report, while its pictures are drawn on worker processes).  Idle work is an
optimisation only: what it prepares is taken only where it matches (see
:func:`pipeline.terrain_products.take_warm`), and a failure is logged and
dropped, for the real work to meet and report later.
"""

from __future__ import annotations

import logging
from collections.abc import Callable

_PENDING: list[Callable[[], object]] = []
log = logging.getLogger(__name__)


def when_idle(fn: Callable[[], object]) -> None:
    """Queue ``fn`` for the next wait of this process."""
    _PENDING.append(fn)


def run_idle() -> None:
    """Run (and empty) the queue, in order."""
    while _PENDING:
        fn = _PENDING.pop(0)
        try:
            fn()
        except Exception as e:  # a prefetch that fails is only not there: the real work does it again
            log.debug("idle work %r failed: %s", fn, e)


def clear() -> None:
    """Drop queued work that no wait ran."""
    _PENDING.clear()
