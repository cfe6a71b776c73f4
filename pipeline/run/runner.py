"""The staged runner: freshness by keys, reruns from a stage, atomic commits, run log, status.

A stage declares its upstream stages, its parameters and its inputs (files, or
digests of in-memory inputs such as one part of the rover config).  Its code
is computed, never listed: the module that defines the stage class and every
project module it imports, transitively (:mod:`pipeline.run.codehash`).  The key
is the hash of code, parameters, inputs and the upstream stages' keys; a
committed stage whose manifest carries the same key (and whose outputs are
intact) is fresh and reused, anything else is recomputed.  Runs need the
workspace lock (:mod:`pipeline.run.lock`).
"""

from __future__ import annotations

import hashlib
import json
import time
from dataclasses import dataclass, field
from datetime import datetime, timezone
from pathlib import Path
from typing import Any, Callable

from pipeline.errors import BadInput, MastaimError
from pipeline.files.hashing import file_sha256
from pipeline.run import faults
from pipeline.run.codehash import module_closure
from pipeline.run.workspace import Workspace


class Digest(str):
    """An input given by its digest (sha256 hex) instead of a file, e.g. one part of the rover config."""


class Stage:
    """Base class: subclasses set ``name`` and ``depends`` and implement ``params``/``inputs``/``run``."""

    name: str = ""
    depends: tuple[str, ...] = ()

    def params(self, ctx) -> dict:
        return {}

    def inputs(self, ctx) -> dict[str, Path | Digest]:
        """Inputs other than upstream stages: files (hashed) or :class:`Digest` values."""
        return {}

    def run(self, ctx, out: Path, progress: Callable[[float, str], None]) -> dict:
        """Write outputs into ``out``; return a small dict of figures for the manifest."""
        raise NotImplementedError

    def code(self) -> dict[str, str]:
        """{module: digest} of the stage's own module and everything it imports."""
        return module_closure(type(self).__module__)


@dataclass
class StageState:
    name: str
    status: str  # fresh | stale | missing
    reason: str
    key: str
    description: dict = field(default_factory=dict)


def key_of(desc: dict) -> str:
    return hashlib.sha256(json.dumps(desc, sort_keys=True).encode()).hexdigest()


def _digest(v) -> str:
    if isinstance(v, Digest):
        return str(v)
    p = Path(v)
    if not p.is_file():
        return "missing"
    return file_sha256(p)


def _why(old: dict, desc: dict, stale_upstream: list[str]) -> str:
    if not all(isinstance(old.get(k), dict) for k in ("code", "params", "inputs")):
        return "made by an older mastaim (its manifest has another form)"
    if old.get("params") != desc["params"]:
        op = old.get("params") or {}
        diff = {k: [op.get(k), v] for k, v in desc["params"].items() if op.get(k) != v}
        gone = [k for k in op if k not in desc["params"]]
        return "parameters changed: " + json.dumps(diff | {k: [op[k], None] for k in gone}, default=str)[:300]
    if old.get("code") != desc["code"]:
        oc = old.get("code") or {}
        changed = sorted(m for m in set(oc) | set(desc["code"]) if oc.get(m) != desc["code"].get(m))
        return f"code changed: {', '.join(changed[:6])}" + (" ..." if len(changed) > 6 else "")
    if old.get("inputs") != desc["inputs"]:
        oi = old.get("inputs") or {}
        changed = sorted(k for k in set(oi) | set(desc["inputs"]) if oi.get(k) != desc["inputs"].get(k))
        return f"inputs changed: {', '.join(changed[:6])}" + (" ..." if len(changed) > 6 else "")
    if stale_upstream:
        return f"upstream changed: {', '.join(stale_upstream)}"
    return "key changed"


@dataclass
class Runner:
    """Runs ``stages`` (in order) of one workspace over a run context ``ctx``."""

    ws: Workspace
    stages: list[Stage]
    ctx: Any
    progress_factory: Callable[[str], Callable[[float, str], None]] | None = None
    log: Callable[[str], None] = lambda msg: None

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

    def describe(self, s: Stage, keys: dict[str, str]) -> dict:
        return {
            "stage": s.name,
            "code": s.code(),
            "params": s.params(self.ctx),
            "inputs": {k: _digest(v) for k, v in sorted(s.inputs(self.ctx).items())},
            "upstream": {d: keys[d] for d in s.depends},
        }

    def states(self, rerun_from: str | None = None) -> list[StageState]:
        """Fresh / stale / missing for every stage, with the reason."""
        keys: dict[str, str] = {}
        out: list[StageState] = []
        forced = False
        not_fresh: set[str] = set()
        for s in self.stages:
            desc = self.describe(s, keys)
            key = key_of(desc)
            keys[s.name] = key
            forced = forced or (rerun_from is not None and s.name == rerun_from)
            m = self.ws.manifest(s.name)
            if m is None:
                st = StageState(s.name, "missing", "never run (or its run did not finish)", key)
            elif forced:
                st = StageState(s.name, "stale", f"rerun requested from {rerun_from}", key)
            elif m.get("key") != key:
                up = [d for d in s.depends if d in not_fresh or (m.get("description") or {}).get("upstream", {}).get(d) != keys[d]]
                st = StageState(s.name, "stale", _why(m.get("description") or {}, desc, up), key)
            else:
                ok, why = self.ws.outputs_intact(s.name)
                st = StageState(s.name, "fresh" if ok else "stale", "up to date" if ok else why, key)
            st.description = desc
            if st.status != "fresh":
                not_fresh.add(s.name)
            out.append(st)
        return out

    def run(self, lock, rerun_from: str | None = None) -> dict:
        """Run every stage that is not fresh, in order, holding ``lock``; returns (and writes) the run log."""
        if lock is None or not lock.held:
            raise MastaimError("internal: a run needs the workspace lock")
        if rerun_from is not None:
            self.stage(rerun_from)
        self.ws.clean_partials()
        log = {"started_utc": _now(), "stages": []}
        for s, st in zip(self.stages, self.states(rerun_from)):
            if st.status == "fresh":
                log["stages"].append({"stage": s.name, "status": "fresh", "seconds": 0.0})
                self.log(f"{s.name}: fresh, reused")
                continue
            self.log(f"{s.name}: running ({st.reason})")
            t0 = time.perf_counter()
            prog = self.progress_factory(s.name) if self.progress_factory else (lambda f, msg="": None)
            prog = faults.counting(s.name, prog)
            with self.ws.staging(s.name) as tmp:
                figures = s.run(self.ctx, tmp, prog) or {}
                prog(1.0, "outputs written")
                dt = time.perf_counter() - t0
                manifest = {"stage": s.name, "key": st.key, "description": st.description, "figures": figures,
                            "seconds": round(dt, 3), "finished_utc": _now()}
                est = _station_estimated(self.ctx, st.description)
                if est is not None:  # the station's angles this stage read are estimated: say so (no key change)
                    manifest["station_estimated"] = est
                self.ws.commit(s.name, tmp, manifest, before_rename=lambda: faults.point(s.name, "commit"))
            self.log(f"{s.name}: done in {dt:.1f} s")
            log["stages"].append({"stage": s.name, "status": "ran", "reason": st.reason, "seconds": round(dt, 3),
                                  "figures": figures})
        log["finished_utc"] = _now()
        self.ws.write_json("run_log.json", log)
        return log


def _station_estimated(ctx, description: dict) -> dict | None:
    """station.yaml's ``estimated`` (what of the station is estimated, and how) when the stage read the station's
    angles or pose (an input named after station.yaml or navcam.yaml); None otherwise or when nothing is."""
    est = getattr(getattr(getattr(ctx, "station", None), "info", None), "estimated", None)
    if est is None or not any("station.yaml" in k or "navcam.yaml" in k for k in description.get("inputs", {})):
        return None
    return {**est.model_dump(mode="json"), "statement": est.describe()}


def _now() -> str:
    return datetime.now(timezone.utc).strftime("%Y-%m-%dT%H:%M:%SZ")
