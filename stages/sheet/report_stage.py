"""The report stage: Markdown and pictures of the day (site maps with every target, MSCam previews).

Refused targets have no command to draw them from; the stage finds where each
is in the DEM's frame: this station's pick, else (a hand-over) the previous
station's pick carried through the measured displacement, else the target's
own coordinates (``site_ned_m``, ``rover_m``, ``dom_px``); a navcam pick that
never resolved has no position and is listed instead of drawn.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from pipeline.geometry.frames import invert_T, transform_points
from pipeline.products.artifacts import displacement_exists, load_displacement, load_picks, load_sheet
from pipeline.products.sheet_model import Sheet
from pipeline.rover.parts import chain_part
from pipeline.run.runner import Stage


def displacement_text(rec) -> str:
    """The displacement attempt for the report: estimate, gates with values and limits, pairs."""
    lines = [f"Station {rec.from_station} -> {rec.to_station}: "
             + ("**passed**" if rec.passed else f"**refused** at gates {', '.join(rec.failed_gates)}: {rec.reason}"),
             f"- {rec.summary()}"]
    if rec.estimate is not None:
        d = rec.as_dict()
        lines.append(f"- position N E D {', '.join(f'{v:.3f}' for v in d['position_ned_m'])} m, heading "
                     f"{d['heading_deg']:.3f} deg; correction to the odometry "
                     f"{json.dumps([round(v, 3) for v in d['correction_m']])} m")
    used = [(p.pair_from, p.pair_to, p.inliers) for p in rec.pairs if p.inliers]
    lines.append(f"- {rec.inliers} inliers of {rec.matches} matches, pairs (previous, this, inliers) {used}")
    for g in rec.gates:
        lines.append(f"- gate {g.name}: {g.value:.4g}{g.unit} ({g.sense} {g.threshold:.4g}{g.unit}) "
                     f"{'passed' if g.passed else 'FAILED'}")
    return "\n".join(lines)


def refused_positions(ctx, sheet: Sheet) -> dict:
    """Where each refused target of the sheet is, in the DEM's site frame (see the module doc)."""
    from .report import RefusedAt  # the drawing modules (matplotlib) load when a report is made, not at start-up

    T_dem = ctx.station.T_site_rover()
    picks = load_picks(ctx.ws)
    targets = {t.id: t for t in ctx.targets}
    prev = ctx.previous
    rec = load_displacement(ctx.ws) if prev is not None and displacement_exists(ctx.ws) else None
    out: dict[str, RefusedAt] = {}
    for r in sheet.refused:
        tid = r.target_id
        pk, t = picks.get(tid), targets.get(tid)
        if pk is not None:
            out[tid] = RefusedAt((pk.site_ned_m[0], pk.site_ned_m[1]), "this station's pick")
        elif prev is not None and tid in prev.handoff and prev.picks.get(tid) is not None:
            # the previous pick is in its telemetry frame; its sheet states its own frame; B's pose in that frame
            p = transform_points(prev.T_site_rover @ invert_T(prev.station.T_site_rover()), prev.picks.get(tid).p_site)
            if rec is not None and rec.passed:
                T_corr = rec.T_site_rover
                p, note = transform_points(T_dem @ invert_T(T_corr), p), "the previous pick through the displacement"
            else:
                note = "the previous pick, through the odometry (no measured displacement)"
            out[tid] = RefusedAt((float(p[0]), float(p[1])), note, handover_from=prev.station.id)
        elif t is not None and t.site_ned_m is not None:
            out[tid] = RefusedAt((t.site_ned_m[0], t.site_ned_m[1]), "the target's site_ned_m")
        elif t is not None and t.rover_m is not None:
            p = transform_points(T_dem, np.array(t.rover_m))
            out[tid] = RefusedAt((float(p[0]), float(p[1])), "the target's rover_m through the DEM pose")
        elif t is not None and t.dom_px is not None:
            out[tid] = RefusedAt(ctx.terrain().dom_px_to_ne(*t.dom_px), "the target's dom_px")
        else:
            out[tid] = RefusedAt(None, "no position: a navcam pick that did not resolve on the DEM")
    return out


class ReportStage(Stage):
    name = "report"
    depends = ("dem", "pick", "sheet")

    def __init__(self, cross_station: bool = False):
        self.cross_station = cross_station
        self.depends = ("dem", "pick", "displacement", "sheet") if cross_station else ("dem", "pick", "sheet")

    def inputs(self, ctx):
        return {"rover:mscam": chain_part(ctx.model, ctx.model.mscam.name), "station.yaml": ctx.station.root / "station.yaml"}

    def run(self, ctx, out: Path, progress):
        from .report import MAX_PREVIEWS, build_scene, earlier_stations, write_report

        extra = {}
        rec = load_displacement(ctx.ws) if self.cross_station and displacement_exists(ctx.ws) else None
        if rec is not None:
            extra["Cross-station displacement"] = displacement_text(rec)
        sheet, terrain, T_dem = load_sheet(ctx.ws), ctx.terrain(), ctx.station.T_site_rover()
        scene = build_scene(sheet, ctx.model, terrain, T_dem, ctx.station.info.site_frame, refused_positions(ctx, sheet),
                            handover_from=ctx.previous.station.id if ctx.previous is not None else None,
                            earlier=earlier_stations(ctx.previous, rec, T_dem))
        md = write_report(out, terrain, sheet, ctx.model, T_dem, scene, extra)
        return {"markdown": md.name, "pictures": 2 + 2 * min(len(sheet.commands), MAX_PREVIEWS)}
