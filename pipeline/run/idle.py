"""Optional work a process does while it would otherwise only wait.

A caller that knows what comes next queues a prefetch with :func:`when_idle`
(the replay, before a station's day: the next station's terrain); a place that
waits on other processes runs the queue with :func:`run_idle` before it blocks
(the report, while its pictures are drawn on worker processes: the stage's
recorded seconds then include that work).  Idle work is an optimisation only:
what it prepares is taken only where it matches (see
:func:`pipeline.products.terrain_warm.take_warm`); a failure is logged as a warning and
dropped, for the real work to meet and report later.  The queue is per thread.
"""

from __future__ import annotations

import logging
import threading
from collections.abc import Callable

_LOCAL = threading.local()
log = logging.getLogger(__name__)


def _pending() -> list[Callable[[], object]]:
    if not hasattr(_LOCAL, "pending"):
        _LOCAL.pending = []
    return _LOCAL.pending


def when_idle(fn: Callable[[], object]) -> None:
    """Queue ``fn`` for this thread's next wait."""
    _pending().append(fn)


def run_idle() -> None:
    """Run (and empty) this thread's queue, in order."""
    pending = _pending()
    while pending:
        fn = pending.pop(0)
        try:
            fn()
        except Exception as e:  # a prefetch that fails is only not there: the real work does it again
            log.warning("idle work %r failed (it is done again when needed): %s", fn, e)


def clear() -> None:
    """Drop this thread's queued work that no wait ran."""
    _pending().clear()
