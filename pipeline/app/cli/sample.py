"""The embedded sample: ``sample`` (build or check stations A and B) and ``demo`` (their day, A then B with
hand-off, and the closed loop on their truth)."""

from pathlib import Path
from typing import Annotated

import typer

from .. import render
from .base import verb
from .options import Json, out_dir_option


@verb()
def sample(force: Annotated[bool, typer.Option(help="rebuild even if the cache is fresh")] = False,
           json_out: Json = False):
    """Build (or check) the embedded sample stations A and B from sample_data/scenario.yaml (with
    MASTAIM_SAMPLE=mini: the tests' two small stations, seconds per day, in the same folder)."""
    from pipeline.app.sample_data import sample as build_sample

    return render.sample_outcome(build_sample(force, log=render.log_line), json_out)


@verb()
def demo(out_dir: Annotated[Path, out_dir_option("for the demo's workspaces (ws_A, ws_B)")], json_out: Json = False):
    """The daily run on the sample data: station A, then B with hand-off; closed loop on the truth."""
    from pipeline.app.demo import demo as run_demo
    from pipeline.app.out_rules import out_dir as check_out_dir

    check_out_dir(out_dir)
    with render.progress() as pf:
        res = run_demo(out_dir, progress_factory=pf, log=render.log_line)
    return render.demo_outcome(res, json_out)
