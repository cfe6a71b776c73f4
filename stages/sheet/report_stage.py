"""The report stage: Markdown and pictures of the day (DOM with targets and ROI footprints, MSCam previews)."""

from __future__ import annotations

import json
from pathlib import Path

from pipeline.products import displacement_exists, load_displacement, load_sheet
from pipeline.rover_parts import chain_part
from pipeline.runner import Stage

from .report import write_report


def displacement_text(rec: dict) -> str:
    """The displacement attempt for the report: estimate, gates with values and limits, pairs."""
    lines = [f"Station {rec['from_station']} -> {rec['to_station']}: "
             + ("**passed**" if rec["passed"] else f"**refused** at gate {rec['failed_gate']}: {rec['reason']}")]
    if "position_ned_m" in rec:
        lines.append(f"- position N E D {', '.join(f'{v:.3f}' for v in rec['position_ned_m'])} m, heading "
                     f"{rec['heading_deg']:.3f} deg; correction to the odometry "
                     f"{json.dumps([round(v, 3) for v in rec.get('correction_m', [])])} m")
        lines.append(f"- {rec.get('inliers')} inliers of {rec.get('matches')} matches, pairs {rec.get('pairs')}")
    for k, g in (rec.get("gates") or {}).items():
        lim = g.get("min", g.get("max"))
        lines.append(f"- gate {k}: {g['value']:.4g} ({'min' if 'min' in g else 'max'} {lim:.4g}) "
                     f"{'passed' if g['passed'] else 'FAILED'}")
    return "\n".join(lines)


class ReportStage(Stage):
    name = "report"
    depends = ("dem", "sheet")

    def __init__(self, cross_station: bool = False):
        self.cross_station = cross_station
        self.depends = ("dem", "displacement", "sheet") if cross_station else ("dem", "sheet")

    def inputs(self, ctx):
        return {"rover:mscam": chain_part(ctx.model, "mscam"), "station.yaml": ctx.station.root / "station.yaml"}

    def run(self, ctx, out: Path, progress):
        extra = {}
        if self.cross_station and displacement_exists(ctx.ws):
            extra["Cross-station displacement"] = displacement_text(load_displacement(ctx.ws))
        md = write_report(out, ctx.terrain(), load_sheet(ctx.ws), ctx.model, ctx.station.T_site_rover(), extra)
        return {"markdown": md.name}
