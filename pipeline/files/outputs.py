"""Where the program may write (SPEC §10): checked before anything is written, and write failures named.

- ``--out`` given as a folder must be a folder (or creatable), writable, not
  inside any input archive (a station archive, a previous workspace, a replay
  archive: archives are read-only inputs), and hold no symlink that leads out
  of it (every path written resolves inside ``--out``, symlinks included);
- ``--out`` given as a file must not be a folder, and its folder must be
  writable and outside every input archive;
- a write that fails (full disk, quota, file size limit, read-only
  filesystem, permissions) is :class:`WriteFailed`, exit 2 naming the path
  and the reason; atomic writes leave the previous file in place.
"""

from __future__ import annotations

import errno
import os
from pathlib import Path

from pipeline.errors import BadInput

#: errno values of a write that failed for a reason outside the program (exit 2, not a bug).
OUTPUT_ERRNOS = {errno.ENOSPC, errno.EDQUOT, errno.EFBIG, errno.EROFS, errno.EACCES, errno.EPERM, errno.EISDIR,
                 errno.ENOTDIR, errno.ENAMETOOLONG, errno.EMLINK}
#: Messages of libraries that do not raise OSError (GDAL, sqlite) for the same failures.
OUTPUT_MESSAGES = ("No space left on device", "File too large", "Disk quota exceeded", "Read-only file system",
                   "database or disk is full", "attempt to write a readonly database")
_SCAN_LIMIT = 20_000


class WriteFailed(BadInput):
    """A write the system refused (exit 2): names the path and the reason."""

    def __init__(self, path: str | Path | None, reason: str):
        super().__init__(f"cannot write: {reason}", file=str(path) if path is not None else None)


def write_failed(exc: OSError, path: str | Path | None = None) -> WriteFailed:
    return WriteFailed(exc.filename or path, exc.strerror or str(exc))


def inside(path: str | Path, root: str | Path) -> bool:
    """Whether ``path`` resolves (symlinks included) to ``root`` or below it."""
    p, r = Path(path).resolve(), Path(root).resolve()
    return p == r or p.is_relative_to(r)


def _nearest_existing(p: Path) -> Path:
    cur = p
    while not cur.exists() and not cur.is_symlink():
        if cur.parent == cur:
            break
        cur = cur.parent
    return cur


def _writable_folder(folder: Path, path: Path, option: str) -> None:
    if not folder.is_dir():
        raise BadInput(f"cannot be created: {folder} is a file, not a folder", file=str(path), field=option)
    st = folder.stat()
    if not os.access(folder, os.W_OK | os.X_OK) or not st.st_mode & 0o200:
        what = "the folder is" if folder == path else f"its folder {folder} is"
        raise BadInput(f"{what} read-only (mode {st.st_mode & 0o777:04o})", file=str(path), field=option)


def _not_in_archives(path: Path, option: str, archives) -> None:
    for label, root in archives:
        if root is not None and Path(root).exists() and inside(path, root):
            raise BadInput(f"is inside the {label} {root}; archives are read-only inputs, write elsewhere",
                           file=str(path), field=option)


def check_out_dir(path: str | Path, option: str = "--out", archives=()) -> Path:
    """Validate a folder to write into (see the module doc); writes nothing. ``archives``: (label, folder) pairs."""
    p = Path(path)
    if p.is_symlink() and not p.exists():
        raise BadInput("is a symlink to nothing", file=str(p), field=option)
    if p.exists() and not p.is_dir():
        raise BadInput("exists and is a file; expected a folder", file=str(p), field=option)
    _not_in_archives(p, option, archives)
    _writable_folder(_nearest_existing(p), p, option)
    if p.exists():
        root = p.resolve()
        n = 0
        for dirpath, dirnames, filenames in os.walk(p, followlinks=False):
            for name in dirnames + filenames:
                n += 1
                entry = Path(dirpath) / name
                if entry.is_symlink() and not inside(entry, root):
                    raise BadInput(f"holds a symlink that leads outside it: {entry} -> {os.readlink(entry)}",
                                   file=str(p), field=option)
            if n > _SCAN_LIMIT:
                break
        stages = p / "stages"
        if stages.is_dir():
            _writable_folder(stages, stages, option)
    return p


def check_out_file(path: str | Path, option: str = "--out", archives=(), siblings=()) -> Path:
    """Validate a file to write (and ``siblings``, e.g. the .txt beside a sheet); writes nothing."""
    p = Path(path)
    for f in (p, *siblings):
        f = Path(f)
        if f.is_dir():
            raise BadInput("is a folder; expected a file name", file=str(f), field=option)
    _not_in_archives(p, option, archives)
    parent = p.parent
    if parent.exists() and not parent.is_dir():
        raise BadInput(f"cannot be written: {parent} is a file, not a folder", file=str(p), field=option)
    _writable_folder(_nearest_existing(parent), p, option)
    return p


#: A failed stage whose folder cannot take a write of this size (or has less than LOW_SPACE_BYTES free)
#: failed for lack of space, not for a bug.
PROBE_BYTES = 1024 * 1024
LOW_SPACE_BYTES = 64 * 1024 * 1024


def write_problem(folder: str | Path) -> str | None:
    """Why ``folder`` cannot take more output (full, size limit, read-only), or None when it can."""
    import shutil
    import tempfile

    folder = Path(folder)
    try:
        fd, tmp = tempfile.mkstemp(prefix=".probe-", dir=folder)
    except OSError as exc:
        return exc.strerror or str(exc) if exc.errno in OUTPUT_ERRNOS else None
    try:
        left = PROBE_BYTES
        while left > 0:  # a write may be partial at a size limit; the next one fails
            left -= os.write(fd, b"\0" * min(left, 65536))
        os.fsync(fd)
    except OSError as exc:
        if exc.errno in OUTPUT_ERRNOS:
            return exc.strerror or str(exc)
    finally:
        os.close(fd)
        os.unlink(tmp)
    free = shutil.disk_usage(folder).free
    if free < LOW_SPACE_BYTES:
        return f"No space left on device ({free // 1024} kB free)"
    return None
