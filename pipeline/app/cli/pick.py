"""On a workspace's terrain: ``pick`` (targets by site N E, DOM or navcam pixel, or a file, into the
catalogue) and ``serve`` (the picking and review page)."""

from pathlib import Path
from typing import Annotated, Optional

import typer

from pipeline.inputs.targets import SCIENCE_RANGE_M

from .. import render
from .base import verb
from .options import Json, TargetId, Targets, ThinForce, WsArg, coords

Site = Annotated[Optional[tuple[float, float]], coords("N E", "target in the site frame (m); its height from the DEM",
                                                       "--target-site", "--site")]
DomPx = Annotated[Optional[tuple[float, float]], coords("ROW COL", "target at a DOM pixel", "--target-dom-px",
                                                        "--dom-px")]
Navcam = Annotated[Optional[tuple[str, float, float]], coords("PAIR U V", "target at a navcam pixel (left image)",
                                                              "--target-navcam", "--navcam")]
Replace = Annotated[bool, typer.Option("--replace", help="pick again a target id this station already picked (its "
                                       "earlier observation here is dropped)")]
PickRange = Annotated[tuple[float, float], coords("MIN MAX", "allowed MSCam-target distance (m)", "--range-m")]


@verb()
def pick(ws: WsArg, targets: Targets = None, site: Site = None, dom_px: DomPx = None, navcam: Navcam = None,
         target_id: TargetId = "target", range_m: PickRange = SCIENCE_RANGE_M, force: ThinForce = False,
         replace: Replace = False, json_out: Json = False):
    """Pick targets on the rebuilt terrain into the workspace catalogue (3-D point and sigma)."""
    from pipeline.app.adhoc_verbs import pick_given

    picked, refused, cat = pick_given(ws, targets, site, dom_px, navcam, target_id, range_m, force, render.log_line,
                                     replace=replace)
    return render.picks_outcome(picked, refused, cat, json_out)


@verb()
def serve(ws: WsArg,
          host: Annotated[str, typer.Option(help="address to listen on (loopback by default)")] = "127.0.0.1",
          port: Annotated[int, typer.Option(min=0, max=65535, help="port to listen on (0: any free port, "
                                            "printed)")] = 8765,
          traverse: Annotated[Optional[Path], typer.Option("--traverse", metavar="DIR", help="traverse folder (mastaim "
                                                           "traverse): its station switcher, path and earlier targets "
                                                           "on the page (default: the one the day was run with)")] = None):
    """The local picking and review page on a workspace: DOM, hillshade, navcams, picks, aim, sheet (HTTP API)."""
    from pipeline.app.server import serve as run_server

    run_server(ws, host, port, announce=lambda m: print(m, flush=True), traverse=traverse)
