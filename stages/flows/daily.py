"""The daily planning run of one station: terrain, picks, flows, hand-off, one command sheet."""

from __future__ import annotations

import hashlib
from pathlib import Path

from pipeline.catalogue import Catalogue
from pipeline.command_sheet import build_sheet
from pipeline.errors import TargetRefused
from pipeline.rover_model import RoverModel
from pipeline.station import Station
from pipeline.targets import load_targets
from pipeline.wiring import open_terrain_run
from pipeline.workspace import Workspace

from .plan import handoff_command, plan_station


def _sha(p: Path) -> str:
    return hashlib.sha256(Path(p).read_bytes()).hexdigest()


def daily_run(station_dir: Path, ws_dir: Path, targets_file: Path | None = None, previous_ws: Path | None = None,
              settings_file: Path | None = None, progress_factory=None, log=lambda m: None, force: bool = False,
              rover: str | Path | None = None, settings=None) -> dict:
    """Run everything for one station and return the (validated, not yet written) sheet.

    ``rover`` overrides the config the station names (replay after a calibration update);
    ``settings`` (a Settings object) overrides ``settings_file``.
    """
    runner = open_terrain_run(station_dir, ws_dir, settings_file, progress_factory=progress_factory, record=False,
                              rover=rover, settings=settings)
    ctx = runner.ctx
    ctx.check_inputs()
    runner.ws.write_json("request.json", {
        "station": str(Path(station_dir).resolve()), "settings": ctx.settings.model_dump(mode="json"),
        "targets": str(Path(targets_file).resolve()) if targets_file else None,
        "previous": str(Path(previous_ws).resolve()) if previous_ws else None,
        "rover": str(ctx.model.path), "force": force})
    runner.run()
    st: Station = ctx.station
    model: RoverModel = ctx.model
    ws = runner.ws
    tf = targets_file or (st.root / "targets.yaml" if (st.root / "targets.yaml").exists() else None)
    targets = list(load_targets(tf)[0].targets) if tf else []
    last = st.navcam.pairs[-1]
    current = (last.yaw_deg, last.pitch_deg)
    commands, refused = plan_station(st, ws, model, ctx.settings, targets, current, force=force)
    inputs = [{"role": "rover", "path": str(model.path), "sha256": model.sha256}, *st.input_hashes()]
    if tf and Path(tf).resolve() != (st.root / "targets.yaml").resolve():
        inputs.append({"role": "targets", "path": str(tf), "sha256": _sha(tf)})
    pose = st.info.rover_pose
    pose_d = {"position_ned_m": list(pose.position_ned_m), "heading_deg": pose.heading_deg,
              "pitch_deg": pose.pitch_deg, "roll_deg": pose.roll_deg, "source": "telemetry"}
    if previous_ws is not None:
        from stages.displacement.run import displacement

        wa = Workspace(previous_ws)
        req = wa.read_json("request.json")
        sa = Station.open(req["station"])
        cat_prev = Catalogue.of_workspace(wa.root)
        # the previous station's targets that were out of range there: the cross-station hand-off
        prev_sheet = wa.read_json("sheet.json") or {}
        todo = [r["target_id"] for r in prev_sheet.get("refused", []) if r["check"] == "science_range"]
        cat_prev.close()
        if todo:
            log(f"cross-station: displacement {sa.id} -> {st.id} for {', '.join(todo)}")
            try:
                d, _ = displacement(wa, sa, ws, st, model, ctx.settings.displacement)
                f = ws.path("displacement", "displacement.json")
                inputs.append({"role": "displacement", "path": "WS/stages/displacement/displacement.json", "sha256": _sha(f)})
                for w, sid in ((wa, sa.id),):
                    m = w.stage_dir("stereo") / "manifest.json"
                    inputs.append({"role": f"previous_stereo:{sid}", "path": str(m.resolve()), "sha256": _sha(m)})
                pose_d = {"position_ned_m": d.position_ned_m.tolist(), "heading_deg": float(d.hpr_deg[0]),
                          "pitch_deg": float(d.hpr_deg[1]), "roll_deg": float(d.hpr_deg[2]),
                          "source": f"displacement from station {sa.id}"}
                for tid in todo:
                    try:
                        commands.append(handoff_command(tid, wa, ws, st, model, ctx.settings, d, current))
                    except TargetRefused as exc:
                        refused.append({"target_id": tid, "check": exc.check, "reason": exc.reason, "advice": None})
            except TargetRefused as exc:
                for tid in todo:
                    refused.append({"target_id": tid, "check": f"displacement:{exc.check}", "reason": exc.reason,
                                    "advice": "no command: the cross-station displacement failed its gate"})
    return {"sheet": build_sheet(station=st.id, rover=model, inputs=inputs, settings=ctx.settings, rover_pose=pose_d,
                                 current_mast_deg=current, commands=commands, refused=refused) if commands else None,
            "commands": commands, "refused": refused, "ws": ws, "station": st, "model": model,
            "log": runner.ws.read_json("run_log.json")}
