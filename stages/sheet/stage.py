"""The sheet stage: the day's commands and refusals as one validated command sheet, in one stated site frame.

On a cross-station day whose displacement passed, the sheet's frame is the
site frame as corrected by the displacement: the rover pose is the measured
one and every target's ``site_ned_m`` is ``T_site_rover · rover_m`` with that
pose; an out-of-range refusal's advised drive spot (``suggested_pose``) is
restated the same way.  Otherwise the pose is the station's telemetry.  A day on which every
target was refused still gets its sheet (no commands, every refusal).
"""

from __future__ import annotations

from pathlib import Path

from pipeline.geometry.frames import T_site_rover_from_pose
from pipeline.products.artifacts import displacement_exists, load_aim, load_displacement, sheet_path
from pipeline.products.provenance import sheet_inputs
from pipeline.products.sheet import SCHEMA_PATH, build_sheet, write_sheet
from pipeline.run.runner import Stage


def sheet_pose(ctx) -> dict:
    """The rover pose the sheet states, with its source."""
    pose = ctx.station.info.rover_pose
    out = {"position_ned_m": list(pose.position_ned_m), "heading_deg": pose.heading_deg, "pitch_deg": pose.pitch_deg,
           "roll_deg": pose.roll_deg, "source": "telemetry"}
    if ctx.station.info.estimated is not None:  # station.yaml says what of its pose and mast angles is estimated
        out["source"] = f"telemetry; {ctx.station.info.estimated.describe()}"[:4200]  # the schema's cap
    if ctx.previous is not None and displacement_exists(ctx.ws):
        rec = load_displacement(ctx.ws)
        if rec.passed:
            e = rec.estimate
            out = {"position_ned_m": list(e.position_ned_m), "heading_deg": e.heading_deg,
                   "pitch_deg": e.pitch_deg, "roll_deg": e.roll_deg,
                   "source": f"displacement from station {rec.from_station}"}
    return out


class SheetStage(Stage):
    name = "sheet"

    def __init__(self, cross_station: bool = False):
        self.cross_station = cross_station
        self.depends = ("pick", "displacement", "aim") if cross_station else ("pick", "aim")

    def inputs(self, ctx):
        # the external files the sheet's provenance lists (the workspace's own products are upstream stages), and the
        # sheet's JSON schema (a data file the code reads: an edit of it must make the sheet again)
        files = {e["role"]: Path(e["path"]) for e in self._inputs(ctx) if e["role"] != "displacement"}
        return {**files, "sheet_schema": SCHEMA_PATH}

    def _inputs(self, ctx) -> list[dict]:
        extra = []
        if self.cross_station:
            extra.append(("displacement", ctx.ws.path("displacement", "displacement.json")))
        return sheet_inputs(ctx.model, ctx.station, ctx.targets_path, sheet_path(ctx.previous.ws) if ctx.previous else None,
                            [e for e in extra if e[1].is_file()])

    def run(self, ctx, out: Path, progress):
        aim = load_aim(ctx.ws)
        pose = sheet_pose(ctx)
        T = T_site_rover_from_pose(pose["position_ned_m"], pose["heading_deg"], pose["pitch_deg"], pose["roll_deg"])
        commands = [c.in_frame(T) for c in aim.commands]
        # the aim stage states drive spots through the pose the DEM was built with; the sheet in its own frame
        refused = [r.in_frame(T, ctx.station.T_site_rover()) for r in aim.refused]
        sheet = build_sheet(station=ctx.station.id, rover=ctx.model, inputs=self._inputs(ctx), settings=ctx.settings,
                            rover_pose=pose, current_mast_deg=ctx.current_mast_deg, commands=commands, refused=refused,
                            picked_on_terrain=True)  # every command's target went through the pick stage
        write_sheet(sheet, out / "sheet.json")
        return {"commands": len(commands), "refused": len(refused)}
