"""How many CPUs a process may put to work now (for the optional second processes of the report, the demo)."""

from __future__ import annotations

import os


def idle_cpus(at_most: int = 2) -> int:
    """The CPUs this process may use that nothing else is running on right now, at least 1, at most ``at_most``.

    From ``/proc/loadavg``'s count of runnable tasks now, less this process's own (a thread pool that
    spins after its work, the caller itself), not the 1-minute load average, which still counts this
    very process's threads of a minute ago.  1 in a daemonic process (a Dask or pool worker), which may
    not start processes of its own.
    """
    import multiprocessing

    if multiprocessing.current_process().daemon:
        return 1
    try:
        with open("/proc/loadavg") as f:
            running = int(f.read().split()[3].split("/")[0])
    except (OSError, ValueError, IndexError):
        return 1
    return spare(len(os.sched_getaffinity(0)), running - _own_running(), at_most)


def workers(env_var: str, at_most: int = 2) -> int:
    """Worker processes for optional parallel work: ``env_var`` if set (an integer, at least 1), else
    :func:`idle_cpus` (``at_most``)."""
    env = os.environ.get(env_var)
    return max(1, int(env)) if env else idle_cpus(at_most)


def _own_running() -> int:
    """This process's threads in the running state (R), the caller's among them."""
    n = 0
    for task in os.scandir("/proc/self/task"):
        try:
            with open(f"{task.path}/stat") as f:
                n += f.read().rsplit(")", 1)[1].split()[0] == "R"
        except (OSError, IndexError):
            continue
    return max(n, 1)


def spare(cpus: int, others: int, at_most: int) -> int:
    """CPUs left by ``others`` runnable tasks of other processes, clamped to [1, ``at_most``]."""
    return max(1, min(at_most, cpus - max(0, others)))
