"""One writer per workspace: an advisory lock file ``WS/.lock`` naming its holder.

The lock is an ``flock`` on ``WS/.lock``, so the kernel releases it when its
holder dies, however it dies.  The holder writes its pid, host and start time
into the file; a clean release empties the file again.  A second writer fails
at once with exit 2 naming the holder; a file left non-empty by a dead process
is taken over with a warning.  Readers (``status``) take no lock.

Taking the lock removes the temporaries of dead runs (staging folders, atomic-write
temp files: :meth:`pipeline.run.workspace.Workspace.clean_dead_temporaries`): every
writer holds the lock while its temporaries exist, so none of them is a live one.
"""

from __future__ import annotations

import fcntl
import json
import os
import socket
from datetime import datetime, timezone
from pathlib import Path

from pipeline.errors import BadInput
from pipeline.run.workspace import Workspace

LOCK_NAME = ".lock"


class WorkspaceLocked(BadInput):
    """Another process holds the workspace (exit 2)."""


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


class WorkspaceLock:
    def __init__(self, root: str | Path, warn=lambda msg: None):
        self.root = Path(root)
        self.path = self.root / LOCK_NAME
        self.warn = warn
        self._fd: int | None = None

    @property
    def held(self) -> bool:
        return self._fd is not None

    def _read(self, fd: int) -> dict | None:
        os.lseek(fd, 0, os.SEEK_SET)
        raw = os.read(fd, 4096)
        if not raw.strip():
            return None
        try:
            return json.loads(raw)
        except (json.JSONDecodeError, UnicodeDecodeError):
            return {"pid": None, "raw": raw[:80].decode("latin-1")}

    def acquire(self) -> "WorkspaceLock":
        self.root.mkdir(parents=True, exist_ok=True)
        fd = os.open(self.path, os.O_RDWR | os.O_CREAT, 0o644)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            holder = self._read(fd) or {}
            os.close(fd)
            raise WorkspaceLocked(f"locked by another mastaim process: pid {holder.get('pid')} on {holder.get('host')}, "
                                  f"running since {holder.get('started_utc')} (wait for it to finish)",
                                  file=str(self.root)) from None
        prior = self._read(fd)
        if prior is not None:
            pid = prior.get("pid")
            state = "no longer running" if not (isinstance(pid, int) and _alive(pid)) else "not holding it"
            self.warn(f"warning: took over the lock of {self.root} left by pid {pid} (started {prior.get('started_utc')}, "
                      f"{state}); its unfinished stage folders are discarded")
        me = {"pid": os.getpid(), "host": socket.gethostname(),
              "started_utc": datetime.now(timezone.utc).strftime("%Y-%m-%dT%H:%M:%SZ")}
        os.ftruncate(fd, 0)
        os.lseek(fd, 0, os.SEEK_SET)
        os.write(fd, (json.dumps(me) + "\n").encode())
        os.fsync(fd)
        self._fd = fd
        Workspace(self.root).clean_dead_temporaries()
        return self

    def release(self) -> None:
        if self._fd is None:
            return
        os.ftruncate(self._fd, 0)
        fcntl.flock(self._fd, fcntl.LOCK_UN)
        os.close(self._fd)
        self._fd = None

    def __enter__(self):
        return self.acquire()

    def __exit__(self, *exc):
        self.release()
        return False
