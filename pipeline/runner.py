"""The staged runner: freshness by manifest keys, reruns from a stage, run log, status.

A stage declares its upstream stages, its parameters, its external input files
and the source modules that make up its code.  Its key is the hash of all of
these plus its upstream stages' keys; a committed stage whose manifest carries
the same key (and whose outputs are intact) is fresh and skipped.  Changing a
parameter changes that stage's key and so every key downstream of it.
"""

from __future__ import annotations

import hashlib
import importlib
import inspect
import json
import time
from dataclasses import dataclass, field
from datetime import datetime, timezone
from pathlib import Path
from typing import Any, Callable

from . import __version__
from .errors import BadInput
from .workspace import Workspace, sha256_file


class Stage:
    """Base class: subclasses set ``name``, ``depends``, ``code`` and implement ``params``/``run``."""

    name: str = ""
    depends: tuple[str, ...] = ()
    code: tuple[str, ...] = ()  # module names whose source is the stage's code version

    def params(self, ctx) -> dict:
        return {}

    def inputs(self, ctx) -> dict[str, Path]:
        """External input files (not upstream stages), hashed into the key."""
        return {}

    def run(self, ctx, out: Path, progress: Callable[[float, str], None]) -> dict:
        """Write outputs into ``out``; return a small dict of figures for the manifest."""
        raise NotImplementedError


def code_hash(modules: tuple[str, ...]) -> str:
    h = hashlib.sha256(__version__.encode())
    for m in modules:
        mod = importlib.import_module(m)
        h.update(m.encode())
        h.update(inspect.getsource(mod).encode())
    return h.hexdigest()


@dataclass
class StageState:
    name: str
    status: str  # fresh | stale | missing
    reason: str
    key: str
    description: dict = field(default_factory=dict)


@dataclass
class Runner:
    ws: Workspace
    stages: list[Stage]
    ctx: Any
    progress_factory: Callable[[str], Callable[[float, str], None]] | None = None
    _input_hash_cache: dict = field(default_factory=dict)

    def __post_init__(self):
        names = [s.name for s in self.stages]
        for s in self.stages:
            for d in s.depends:
                if d not in names[: names.index(s.name)]:
                    raise ValueError(f"stage {s.name!r} depends on {d!r}, which does not come before it")

    def stage(self, name: str) -> Stage:
        for s in self.stages:
            if s.name == name:
                return s
        raise BadInput(f"no stage {name!r}; stages are {', '.join(s.name for s in self.stages)}", field="--rerun-from")

    def _hash_input(self, p: Path) -> str:
        key = (str(p), p.stat().st_mtime_ns, p.stat().st_size)
        if key not in self._input_hash_cache:
            self._input_hash_cache[key] = sha256_file(p)
        return self._input_hash_cache[key]

    def describe(self, s: Stage, keys: dict[str, str]) -> dict:
        return {
            "stage": s.name,
            "code": code_hash(s.code),
            "params": s.params(self.ctx),
            "inputs": {k: self._hash_input(Path(p)) for k, p in sorted(s.inputs(self.ctx).items())},
            "upstream": {d: keys[d] for d in s.depends},
        }

    @staticmethod
    def key_of(desc: dict) -> str:
        return hashlib.sha256(json.dumps(desc, sort_keys=True).encode()).hexdigest()

    def states(self, rerun_from: str | None = None) -> list[StageState]:
        """Fresh / stale / missing for every stage, with the reason."""
        keys: dict[str, str] = {}
        out: list[StageState] = []
        forced = False
        stale_names: set[str] = set()
        for s in self.stages:
            desc = self.describe(s, keys)
            key = self.key_of(desc)
            keys[s.name] = key
            if rerun_from is not None and s.name == rerun_from:
                forced = True
            m = self.ws.manifest(s.name)
            if m is None:
                st = StageState(s.name, "missing", "never run (or its run did not finish)", key)
            elif forced:
                st = StageState(s.name, "stale", f"rerun requested from {rerun_from}", key)
            elif m.get("key") != key:
                old = m.get("description", {})
                why = [k for k in ("code", "params", "inputs") if old.get(k) != desc[k]]
                up = [d for d in s.depends if old.get("upstream", {}).get(d) != desc["upstream"][d] or d in stale_names]
                if "params" in why:
                    diff = {k: (old.get("params", {}).get(k), v) for k, v in desc["params"].items()
                            if old.get("params", {}).get(k) != v}
                    reason = f"parameters changed: {diff}"
                elif "code" in why:
                    reason = "code changed"
                elif "inputs" in why:
                    changed = [k for k, v in desc["inputs"].items() if old.get("inputs", {}).get(k) != v]
                    reason = f"inputs changed: {changed[:5]}"
                elif up:
                    reason = f"upstream changed: {up}"
                else:
                    reason = "key changed"
                st = StageState(s.name, "stale", reason, key)
            else:
                ok, why = self.ws.outputs_intact(s.name)
                st = StageState(s.name, "fresh" if ok else "stale", "up to date" if ok else why, key)
            st.description = desc
            if st.status != "fresh":
                stale_names.add(s.name)
            out.append(st)
        return out

    def run(self, rerun_from: str | None = None) -> dict:
        """Run every stage that is not fresh, in order; returns (and writes) the run log."""
        if rerun_from is not None:
            self.stage(rerun_from)
        self.ws.clean_partials()
        log = {"started_utc": _now(), "stages": []}
        for s, st in zip(self.stages, self.states(rerun_from)):
            desc = st.description
            if st.status == "fresh":
                log["stages"].append({"stage": s.name, "status": "fresh", "seconds": 0.0})
                continue
            t0 = time.perf_counter()
            prog = self.progress_factory(s.name) if self.progress_factory else (lambda f, msg="": None)
            with self.ws.staging(s.name) as tmp:
                figures = s.run(self.ctx, tmp, prog) or {}
                dt = time.perf_counter() - t0
                self.ws.commit(s.name, tmp, {"stage": s.name, "key": st.key, "description": desc, "figures": figures,
                                             "seconds": round(dt, 3), "finished_utc": _now()})
            log["stages"].append({"stage": s.name, "status": "ran", "reason": st.reason, "seconds": round(dt, 3),
                                  "figures": figures})
        log["finished_utc"] = _now()
        self.ws.write_json("run_log.json", log)
        return log


def _now() -> str:
    return datetime.now(timezone.utc).strftime("%Y-%m-%dT%H:%M:%SZ")
