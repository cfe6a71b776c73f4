"""A folder per bad-input case: copies of the mini stations and workspaces, broken on purpose, and digests.

Big files (navcam PNGs, GeoTIFFs, stage outputs) are hard-linked, never edited
in place: every edit replaces the file (unlink, write), so the shared mini
build and runs are never touched.  :func:`fingerprint` records every path under
a folder with its type, and for files the sha256 (small files) or
(size, inode, mtime) (hard-linked big files: any write changes the mtime).
"""

from __future__ import annotations

import hashlib
import json
import os
import shutil
from pathlib import Path

import yaml

LINK_MIN_BYTES = 64 * 1024


def _copy_tree(src: Path, dst: Path, skip=(".lock",)) -> None:
    for dirpath, dirnames, filenames in os.walk(src):
        rel = Path(dirpath).relative_to(src)
        (dst / rel).mkdir(parents=True, exist_ok=True)
        for name in filenames:
            if name in skip:
                continue
            s, d = Path(dirpath) / name, dst / rel / name
            if s.stat().st_size >= LINK_MIN_BYTES and s.suffix != ".sqlite":
                os.link(s, d)
            else:
                shutil.copy2(s, d)


def fingerprint(root: Path) -> dict[str, str]:
    """relative path -> what it is (dir, link target, file digest) for everything under ``root``."""
    out = {}
    if not root.exists():
        return out
    for dirpath, dirnames, filenames in os.walk(root):
        for name in dirnames + filenames:
            p = Path(dirpath) / name
            rel = str(p.relative_to(root))
            if p.is_symlink():
                out[rel] = f"link:{os.readlink(p)}"
            elif p.is_dir():
                out[rel] = "dir"
            elif not p.is_file():
                out[rel] = "special"
            else:
                st = p.stat()
                if st.st_size >= LINK_MIN_BYTES:
                    out[rel] = f"big:{st.st_size}:{st.st_ino}:{st.st_mtime_ns}"
                else:
                    out[rel] = "sha:" + hashlib.sha256(p.read_bytes()).hexdigest()
    return out


class Sandbox:
    """The folder of one case (its cwd): station copies, workspace copies and input files."""

    def __init__(self, root: Path, build: Path, runs: Path):
        self.root = root
        self.build = build
        self.runs = runs
        root.mkdir(parents=True, exist_ok=True)
        (root / "inputs").mkdir(exist_ok=True)

    # ------------------------------------------------------------------ copies
    def station(self, sid: str = "A") -> Path:
        d = self.root / sid
        if not d.exists():
            _copy_tree(self.build / sid, d)
        return d

    def ws(self, sid: str = "A") -> Path:
        """A copy of the mini workspace of station ``sid``, its request pointing at this sandbox's copies."""
        d = self.root / f"ws_{sid}"
        if d.exists():
            return d
        _copy_tree(self.runs / sid, d)
        req = json.loads((d / "request.json").read_text())
        req["station"] = str(self.station(sid).resolve())
        if req.get("previous"):
            req["previous"] = str(self.ws("A").resolve())
        self.put(d / "request.json", json.dumps(req, indent=2, sort_keys=True) + "\n")
        return d

    # ------------------------------------------------------------------ files
    def _fresh(self, path: str | Path) -> Path:
        """``path`` (relative: under ``inputs/``) with its folder made and anything there removed."""
        p = Path(path)
        if not p.is_absolute():
            p = self.root / "inputs" / p
        p.parent.mkdir(parents=True, exist_ok=True)
        if p.is_symlink() or p.exists():
            p.unlink()
        return p

    def put(self, path: str | Path, data: str | bytes) -> Path:
        """Replace (never edit in place) ``path``; a relative path is under ``inputs/``."""
        p = self._fresh(path)
        p.write_bytes(data.encode() if isinstance(data, str) else data)
        return p

    def link(self, path: str | Path, target: str | Path) -> Path:
        p = self._fresh(path)
        os.symlink(target, p)
        return p

    def fifo(self, path: str | Path) -> Path:
        p = Path(path)
        if not p.is_absolute():
            p = self.root / "inputs" / p
        if p.is_symlink() or p.exists():
            p.unlink()
        os.mkfifo(p)
        return p

    def yaml_of(self, path: Path) -> dict:
        return yaml.safe_load(Path(path).read_text())

    def edit_yaml(self, path: Path, fn) -> Path:
        data = self.yaml_of(path)
        fn(data)
        return self.put(path, yaml.safe_dump(data, sort_keys=False))

    def edit_json(self, path: Path, fn) -> Path:
        data = json.loads(Path(path).read_text())
        fn(data)
        return self.put(path, json.dumps(data, indent=2) + "\n")

    def yaml_file(self, name: str, data) -> Path:
        return self.put(name, yaml.safe_dump(data, sort_keys=False))
