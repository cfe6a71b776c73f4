"""Where a verb may write (the ``--out`` rules of :mod:`pipeline.app.cli`), checked before any work.

A file output (``aim --out``, ``rover --urdf/--spice``) is never replaced silently: an existing file is
refused unless the verb was given ``--overwrite``.  A folder output belongs to its verb: a workspace
resumes by its keys, the other verbs refresh their own files in it.  Neither may lie inside an input
archive.  The checks themselves (folders, symlinks, read-only places) are :mod:`pipeline.files.outputs`.
"""

from __future__ import annotations

from pathlib import Path

from pipeline.errors import BadInput
from pipeline.files.outputs import check_out_dir, check_out_file


def out_file(path: Path | None, *archives, option: str = "--out", sibling_txt: bool = False,
             overwrite: bool = False) -> None:
    """A file to write (``None``: nothing asked); ``archives``: (label, folder) pairs it must stay out of."""
    if path is None:
        return
    if sibling_txt and path.suffix.lower() == ".txt":
        raise BadInput("the sheet is JSON (its text rendering goes beside it as .txt); give a .json name",
                       file=str(path), field=option)
    check_out_file(path, option, archives=[a for a in archives if a[1] is not None],
                   siblings=[path.with_suffix(".txt")] if sibling_txt else ())
    if not overwrite and (path.exists() or path.is_symlink()):
        raise BadInput("exists; give --overwrite to replace it, or a new file name", file=str(path), field=option)


def out_dir(path: Path, *archives, option: str = "--out") -> None:
    """A folder to write into; ``archives``: (label, folder) pairs it must stay out of."""
    check_out_dir(path, option, archives=[a for a in archives if a[1] is not None])
