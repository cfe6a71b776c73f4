"""How many CPUs a process may put to work now (for the optional second processes of the report, the demo)."""

from __future__ import annotations

import os


def idle_cpus(at_most: int = 2) -> int:
    """The CPUs this process may use that nothing else is running on right now, at least 1, at most ``at_most``.

    From ``/proc/loadavg``'s count of runnable tasks (instantaneous, this thread included), not the
    1-minute load average, which still counts this very process's own threads of a minute ago.
    """
    try:
        with open("/proc/loadavg") as f:
            running = int(f.read().split()[3].split("/")[0])
    except (OSError, ValueError, IndexError):
        running = int(os.getloadavg()[0]) + 1
    return spare(len(os.sched_getaffinity(0)), running, at_most)


def spare(cpus: int, running: int, at_most: int) -> int:
    """CPUs left by ``running`` runnable tasks (one of them the caller), clamped to [1, ``at_most``]."""
    return max(1, min(at_most, cpus - max(0, running - 1)))
