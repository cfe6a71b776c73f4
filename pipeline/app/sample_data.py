"""``mastaim sample``: the embedded sample stations A and B (``sample_data/build``), built from
``sample_data/scenario.yaml`` when missing or stale (or when forced)."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path


@dataclass
class SampleState:
    build: Path
    rebuilt: bool
    reason: str  # why it was (re)built, or that it was fresh

    def as_dict(self) -> dict:
        return {"build": str(self.build), "stations": {s: str(self.build / s) for s in ("A", "B")},
                "rebuilt": self.rebuilt, "reason": self.reason}


def sample(force: bool = False, log=lambda m: None) -> SampleState:
    from pipeline.tools.simulator.sample import BUILD, ensure_sample, sample_status

    ok, why = sample_status()
    if ok and not force:
        return SampleState(BUILD, False, "fresh")
    ensure_sample(force=force, log=log)
    return SampleState(BUILD, True, "forced" if ok else why)
