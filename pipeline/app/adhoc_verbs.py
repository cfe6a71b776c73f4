"""The ad-hoc verbs' one call each, around :mod:`pipeline.app.adhoc`.

``aim_to_sheet`` is ``mastaim aim``: the sheet solved, validated against its rover and written where
asked.  ``pick_given`` is ``mastaim pick``: the one target given on the command line (site N E, DOM
pixel or navcam pixel) or a targets file, picked into the workspace catalogue.
"""

from __future__ import annotations

from pathlib import Path

from pipeline.errors import BadInput
from pipeline.inputs.targets import SCIENCE_RANGE_M, load_targets
from pipeline.products.results import PickedTarget, Refusal

from .adhoc import AimRequest, aim_sheet, cli_target, pick_into_catalogue
from .out_rules import out_file


def aim_to_sheet(req: AimRequest, out: Path | None = None, overwrite: bool = False) -> dict:
    """The validated sheet of ``req``, written to ``out`` (JSON + .txt beside it) when given."""
    from pipeline.products.sheet import sheet_rover, validate_sheet, write_sheet

    out_file(out, ("station archive", req.station), sibling_txt=True, overwrite=overwrite)
    sheet = aim_sheet(req)
    model = sheet_rover(sheet)
    validate_sheet(sheet, model)
    if out is not None:
        write_sheet(sheet, out, model)
    return sheet


def pick_given(ws: Path, targets: Path | None = None, site: tuple[float, float] | None = None,
               dom_px: tuple[float, float] | None = None, navcam: tuple[str, float, float] | None = None,
               target_id: str = "target", range_m: tuple[float, float] = SCIENCE_RANGE_M, force: bool = False,
               log=lambda m: None, replace: bool = False) -> tuple[list[PickedTarget], list[Refusal], Path]:
    """Pick the target given (at most one way; none: the station's targets.yaml) into the workspace catalogue;
    ``replace``: a target id this station already picked is picked again (its earlier observation dropped)."""
    given = [x for x in (site, dom_px, navcam) if x is not None]
    if len(given) > 1 or (given and targets):
        raise BadInput("give one of --targets, --target-site, --target-dom-px, --target-navcam", field="pick")
    tl = None
    if site is not None:
        tl = [cli_target(id=target_id, site_ned_m=(site[0], site[1], 0.0), range_m=range_m)]
    elif dom_px is not None:
        tl = [cli_target(id=target_id, dom_px=dom_px, range_m=range_m)]
    elif navcam is not None:
        tl = [cli_target(id=target_id, navcam={"pair": navcam[0], "u": navcam[1], "v": navcam[2]}, range_m=range_m)]
    elif targets is not None:
        tl = list(load_targets(targets)[0].targets)
    return pick_into_catalogue(ws, tl, force=force, log=log, targets_file=targets, replace=replace)
