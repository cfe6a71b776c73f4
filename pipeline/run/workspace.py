"""The workspace: one object owns every on-disk artifact of a run.

```
WS/
  request.json            what was asked: station, settings (the run's inputs)
  run_log.json            per-stage status and timings of the last run
  stages/<name>/          a stage's outputs plus manifest.json, committed together
  stages/.<name>.tmp-*/   a stage being written (never read; removed by the next holder of the lock)
  .<file>.<random>.tmp    a file being written atomically (pipeline.files.atomic; removed likewise)
```
A stage is done only when its folder exists with a manifest: outputs are
written into a temporary folder, the manifest is written last inside it, and
the folder is renamed into place.  A crash or kill at any moment leaves either
the previous complete folder or no folder, never a partial one that counts.

The temporaries a killed run leaves (staging folders, a replaced stage's old
folder, atomic-write temp files in ``WS/`` or ``WS/stages/``) are removed by
:meth:`Workspace.clean_dead_temporaries`, which the workspace lock calls as it
is taken (:mod:`pipeline.run.lock`).  That is safe: every writer of those two
folders (a run, a pick, the page's saves) holds the lock for as long as its
temporaries exist, so once the lock is ours no live process owns one.
"""

from __future__ import annotations

import contextlib
import json
import os
import re
import shutil
import tempfile
from pathlib import Path

from pipeline.errors import BadInput, MastaimError
from pipeline.files.atomic import atomic_write_text
from pipeline.files.hashing import file_sha256 as sha256_file
from pipeline.files.outputs import WriteFailed, write_problem
from pipeline.files.strict_io import read_data

#: Size cap of a workspace's own JSON files read back (manifests, requests).
ARTIFACT_MAX_BYTES = 64 * 1024 * 1024
#: a stage's staging folder (``.<stage>.tmp-<mkdtemp>``) or the old folder a commit replaces (``.<stage>.tmp-old-<pid>``)
STAGING = re.compile(r"^\.[^/]+\.tmp-[^/]+$")
#: an atomic write's temporary file (pipeline.files.atomic: ``.<file name>.<mkstemp random>.tmp``)
ATOMIC_TEMP = re.compile(r"^\.[^/]+\.[A-Za-z0-9_]{8}\.tmp$")


class Workspace:
    def __init__(self, root: str | Path):
        self.root = Path(root)

    @property
    def stages_dir(self) -> Path:
        return self.root / "stages"

    def stage_dir(self, name: str) -> Path:
        return self.stages_dir / name

    def path(self, stage: str, filename: str) -> Path:
        """An output file of a committed stage."""
        return self.stage_dir(stage) / filename

    def manifest(self, name: str) -> dict | None:
        p = self.stage_dir(name) / "manifest.json"
        if not p.exists():
            return None
        try:  # the strict reader: a manifest replaced by a device, a huge or a broken file is no manifest
            m, _ = read_data(p, max_bytes=ARTIFACT_MAX_BYTES)
        except BadInput:
            return None
        return m if isinstance(m, dict) else None

    def dead_temporaries(self) -> list[Path]:
        """The temporaries left in ``WS/`` and ``WS/stages/`` by runs that died (only valid under the lock)."""
        out = []
        for folder in (self.root, self.stages_dir):
            if not folder.is_dir():
                continue
            for p in sorted(folder.iterdir()):
                if (folder == self.stages_dir and STAGING.match(p.name) and p.is_dir() and not p.is_symlink()) \
                        or (ATOMIC_TEMP.match(p.name) and (p.is_file() or p.is_symlink())):
                    out.append(p)
        return out

    def clean_dead_temporaries(self) -> list[Path]:
        """Remove the temporaries of dead runs (call holding the workspace lock); returns what was removed."""
        gone = self.dead_temporaries()
        for p in gone:
            if p.is_dir() and not p.is_symlink():
                shutil.rmtree(p, ignore_errors=True)
            else:
                with contextlib.suppress(FileNotFoundError):
                    p.unlink()
        return gone

    def clean_partials(self) -> None:
        """Remove what runs that died were writing (see :meth:`clean_dead_temporaries`)."""
        self.clean_dead_temporaries()

    @contextlib.contextmanager
    def staging(self, name: str):
        """Yield a fresh temporary folder for stage ``name``; discarded unless committed."""
        self.stages_dir.mkdir(parents=True, exist_ok=True)
        tmp = Path(tempfile.mkdtemp(prefix=f".{name}.tmp-", dir=self.stages_dir))
        try:
            yield tmp
        except MastaimError:
            raise
        except Exception as exc:  # a library's write error (numpy, GDAL, open3d): a full disk is exit 2, not a bug
            why = write_problem(tmp)
            if why is not None:
                raise WriteFailed(tmp, why) from exc
            raise
        finally:
            if tmp.exists():
                shutil.rmtree(tmp, ignore_errors=True)

    def commit(self, name: str, tmp: Path, manifest: dict, before_rename=lambda: None) -> None:
        """Write the manifest (with output hashes) into ``tmp`` and rename it into place."""
        outputs = {}
        for f in sorted(tmp.rglob("*")):
            if f.is_file():
                outputs[str(f.relative_to(tmp))] = {"sha256": sha256_file(f), "bytes": f.stat().st_size}
        manifest = {**manifest, "outputs": outputs}
        atomic_write_text(tmp / "manifest.json", json.dumps(manifest, indent=2, sort_keys=True) + "\n")
        before_rename()
        final = self.stage_dir(name)
        trash = None
        if final.exists():
            trash = self.stages_dir / f".{name}.tmp-old-{os.getpid()}"
            os.replace(final, trash)
        os.replace(tmp, final)
        dfd = os.open(self.stages_dir, os.O_RDONLY)
        try:
            os.fsync(dfd)
        finally:
            os.close(dfd)
        if trash is not None:
            shutil.rmtree(trash, ignore_errors=True)

    def outputs_intact(self, name: str, deep: bool = False) -> tuple[bool, str]:
        """Whether the committed outputs are all there (sizes; with ``deep`` also hashes)."""
        m = self.manifest(name)
        if m is None:
            return False, "no manifest"
        for rel, info in m.get("outputs", {}).items():
            f = self.stage_dir(name) / rel
            if not f.exists():
                return False, f"output {rel} is missing"
            if f.stat().st_size != info["bytes"]:
                return False, f"output {rel} changed size"
            if deep and sha256_file(f) != info["sha256"]:
                return False, f"output {rel} changed"
        return True, "intact"

    def write_json(self, filename: str, data: dict) -> Path:
        self.root.mkdir(parents=True, exist_ok=True)
        return atomic_write_text(self.root / filename, json.dumps(data, indent=2, sort_keys=True) + "\n")

    def read_json(self, filename: str) -> dict | None:
        p = self.root / filename
        return read_data(p, max_bytes=ARTIFACT_MAX_BYTES)[0] if p.exists() or p.is_symlink() else None
