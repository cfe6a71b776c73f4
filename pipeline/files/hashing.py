"""File digests (sha256, hex), computed once per file version in a process.

Every input file of a run (navcam images, configs, archives) is hashed through
:func:`file_sha256`: the stage keys, the manifests and the sheet's provenance
share one cache keyed by (path, inode, size, mtime), so no file is hashed twice.
"""

from __future__ import annotations

import hashlib
import os
from pathlib import Path

_CACHE: dict[tuple, str] = {}


def file_sha256(path: str | Path) -> str:
    p = Path(path)
    st = os.stat(p)
    key = (str(p.resolve()), st.st_ino, st.st_size, st.st_mtime_ns)
    hit = _CACHE.get(key)
    if hit is None:
        with open(p, "rb") as fh:
            hit = hashlib.file_digest(fh, "sha256").hexdigest()
        _CACHE[key] = hit
    return hit


def text_sha256(text: str | bytes) -> str:
    return hashlib.sha256(text.encode() if isinstance(text, str) else text).hexdigest()
