"""Aiming-error Monte Carlo (SPEC §5): the paper's 3-sigma figures reproduced or reported.

Prints the maximum 3-sigma aiming error over the 6 m x 4 m grid for 0.2 deg
joint errors alone (paper: 0.85 deg), 0.1 m target errors alone (paper: 0.4 deg,
which the published inputs do not give) and both, with the run time.

    .venv/bin/python benchmarks/bench_error_map.py
"""

from __future__ import annotations

import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from pipeline.inputs.settings import ErrorMapSettings  # noqa: E402
from pipeline.rover.model import RoverModel  # noqa: E402
from pipeline.tools.error_analysis import error_maps  # noqa: E402


def main() -> dict:
    model = RoverModel.load("zhurong-nominal")
    aim = model.mscam.grid.block(2, 3).centre_px
    g = ErrorMapSettings()
    t0 = time.perf_counter()
    maps = error_maps(model, aim, 0.2, 0.1, g)
    dt = time.perf_counter() - t0
    s = maps.summary()["three_sigma_deg"]
    expected = 3 * 0.2 * np.sqrt(2)
    print(f"error map: {maps.joint_3sigma_deg.size} cells x {g.samples} samples in {dt:.1f} s")
    print(f"joint 0.2 deg 1σ   : max 3σ {s['joint']['max']:.3f} deg (paper 0.85, 3*0.2*sqrt2 = {expected:.3f}), "
          f"min {s['joint']['min']:.3f}")
    print(f"target 0.1 m 1σ    : max 3σ {s['target']['max']:.3f} deg, min {s['target']['min']:.3f} (paper 0.4)")
    print(f"combined           : max 3σ {s['combined']['max']:.3f} deg (paper 1.25)")
    return {"seconds": dt, **s}


if __name__ == "__main__":
    main()
