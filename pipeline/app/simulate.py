"""``mastaim simulate``: a sheet's commands run on a synthetic station's truth (the closed loop): what the
MSCam truly sees, the miss in pixels, whether the target lands in the block; the returned frames for
``mastaim calibrate``."""

from __future__ import annotations

from pathlib import Path

from .out_rules import out_dir as check_out_dir


def simulate(sheet_file: Path, station: Path, out: Path, render: bool = True, frames: bool = True,
             progress_factory=None) -> list:
    """Closed-loop results (``LoopResult``) of every command; frames into ``out``, returned frames into
    ``out/frames``."""
    from pipeline.products.sheet import load_sheet
    from pipeline.tools.simulator.closed_loop import simulate_sheet
    from pipeline.tools.simulator.truth import StationTruth

    from . import render as ui

    sheet = load_sheet(sheet_file)
    ui.warn_unchecked(sheet)  # commands no terrain check passed: said before the closed loop runs them
    StationTruth.of(station)  # a foreign or broken truth/ is exit 2 before anything is written
    if render:
        check_out_dir(out, ("station archive", station))
    upd = progress_factory("simulate") if progress_factory is not None else (lambda frac, msg="": None)
    return simulate_sheet(sheet, station, out if render else None, render=render,
                          progress=lambda k, n: upd(k / max(n, 1), f"command {k}/{n}"),
                          frames_dir=out / "frames" if frames else None)
