"""Rendering for people: the tables and lines the CLI prints (rich), the JSON documents of ``--json``,
and progress reporting.  Functions that end a verb return its exit code (0, or 3 when a target was refused).

On a terminal, long work shows a progress bar; in a log (stderr not a TTY)
it prints plain lines: stage, what it is doing, seconds so far.
"""

from __future__ import annotations

import contextlib
import json
import sys
import time
from pathlib import Path

from rich.console import Console
from rich.markup import escape
from rich.table import Table

out = Console(width=None if sys.stdout.isatty() else 160)
err = Console(stderr=True, width=None if sys.stderr.isatty() else 160)


def commands_table(sheet: dict) -> Table:
    t = Table(title=f"commands ({sheet['rover']['name']}, station {sheet['station'] or '-'})", show_lines=False)
    for col in ("target", "flow", "yaw_deg", "pitch_deg", "range_m", "windows", "pred px", "3σ deg", "margin px", "iter",
                "checked"):
        t.add_column(col, justify="right" if col not in ("target", "flow", "windows", "checked") else "left")
    for c in sheet["commands"]:
        e = c["aiming_error"]
        t.add_row(escape(c["target_id"]), c["flow"], f"{c['mast']['yaw_deg']:.4f}", f"{c['mast']['pitch_deg']:.4f}",
                  f"{c['range_m']:.2f}", ",".join(map(str, c["mscam"]["roi_windows"])),
                  "{:.1f}, {:.1f}".format(*c["mscam"]["predicted_target_px"]), f"{e['three_sigma_deg']:.3f}",
                  f"{min(e['margin_px']):.0f}" + (" [red]FLAG[/]" if e["flagged"] else ""), str(c["solver"]["iterations"]),
                  f"[red]UNCHECKED[/] {','.join(c['unchecked'])}" if c["unchecked"] else "all")
    return t



def _report(ws):
    """The report of a workspace (its path owned by pipeline.products.artifacts; imported when a run printed)."""
    from pipeline.products.artifacts import report_path

    return report_path(ws)

def print_refusals(refused: list[dict], advice: bool = True) -> None:
    for r in refused:
        err.print(f"[yellow]refused[/] {escape(r['target_id'])}: {escape('[' + r['check'] + ']')} {escape(r['reason'])}",
                  highlight=False, soft_wrap=True)
        if advice and r.get("advice"):
            err.print(f"  advice for {escape(r['target_id'])}: {escape(r['advice'])}", highlight=False, soft_wrap=True)


def stages_table(title: str, run_log: dict) -> Table:
    t = Table(title=title)
    for c in ("stage", "status", "seconds", "why"):
        t.add_column(c)
    for s in run_log["stages"]:
        t.add_row(s["stage"], s["status"], f"{s['seconds']:.1f}", escape(s.get("reason", "up to date")))
    return t


def status_table(title: str, states) -> Table:
    t = Table(title=title)
    for c in ("stage", "status", "why"):
        t.add_column(c)
    colour = {"fresh": "green", "stale": "yellow", "missing": "red", "skipped": "blue"}
    for s in states:
        t.add_row(s.name, f"[{colour.get(s.status, 'white')}]{s.status}[/]", escape(s.reason))
    return t


def replay_tables(results: list[dict]) -> list[Table]:
    tables = []
    for r in results:
        t = Table(title=f"replay of {r['archive']} (station {r['station']}) with {r['rover']}: re-ran "
                        f"{', '.join(r['reran']) or 'nothing'} in {r['seconds']:.1f} s")
        for c in ("target", "status", "Δyaw deg", "Δpitch deg", "windows", "Δpred px"):
            t.add_column(c)
        for row in r["rows"]:
            if row["status"] == "commanded":
                t.add_row(escape(row["target_id"]), row["status"], f"{row['d_yaw_deg']:+.6f}", f"{row['d_pitch_deg']:+.6f}",
                          "CHANGED" if row["windows_changed"] else "same", "{:+.2f}, {:+.2f}".format(*row["d_predicted_px"]))
            else:
                t.add_row(escape(row["target_id"]), row["status"], "", "", "", "")
        tables.append(t)
    return tables


@contextlib.contextmanager
def progress():
    """A ``progress_factory(stage) -> update(frac, msg)`` for the runner: a bar on a terminal, lines otherwise."""
    if err.is_terminal:
        from rich.progress import Progress

        with Progress(console=err, transient=True) as prog:
            def factory(stage: str):
                task = prog.add_task(stage, total=1.0)
                return lambda frac, msg="": prog.update(task, completed=frac, description=f"{stage} {msg}".strip())

            yield factory
        return

    def factory(stage: str):
        t0 = time.perf_counter()

        def update(frac: float, msg: str = ""):
            err.print(f"{stage}: {msg or 'working'} ({100 * frac:.0f} %, {time.perf_counter() - t0:.1f} s)",
                      highlight=False, soft_wrap=True)

        return update

    yield factory


def log_line(msg: str) -> None:
    err.print(escape(msg), highlight=False, soft_wrap=True)


def calibration_tables(run) -> list[Table]:
    """``mastaim calibrate``: the observations (shift, sigma, residuals), the parameters, the observability."""
    cal = run.config["calibration"]
    rows = {r["id"]: r for r in cal["observations"]}
    t = Table(title=f"observations from the returned frames ({len(run.used)} used, {len(run.refused)} refused)")
    for c in ("station/target", "shift px", "σ px", "peak", "ECC", "residual before px", "after px", "note"):
        t.add_column(c)
    for o in run.observations:
        r, g = rows[f"{o.station}/{o.target_id}"], o.registration
        shift = "{:+.2f}, {:+.2f}".format(*g.shift_px) if g is not None and o.ok else ""
        t.add_row(escape(r["id"]), shift, "{:.2f}".format(r["sigma_px"]) if o.ok else "",
                  f"{g.peak:.2f}" if g is not None and g.peak == g.peak else "",
                  f"{g.ecc:.2f}" if g is not None and g.ecc == g.ecc else "",
                  f"{r['residual_before_px']:.2f}" if o.ok else "", f"{r['residual_after_px']:.2f}" if o.ok else "",
                  escape(r["used"] if o.ok else f"refused [{o.check}]: {o.reason}"))
    p = Table(title=f"survey parameters ({cal['n_observations']} observations; singular values "
                    + ", ".join(f"{s:.3g}" for s in cal["singular_values"]) + " in prior-σ units)")
    for c in ("parameter", "group", "prior", "fitted", "σ", "status"):
        p.add_column(c)
    for x in cal["parameters"]:
        name = f"frames.{x['frame']}." + ("joint.zero_offset_deg" if x["key"] == "zero_offset_deg" else f"{x['key']}[{x['index']}]")
        p.add_row(name, x["group"], f"{x['prior']:.4f}", f"{x['value']:.4f}", f"{x['sigma']:.4f}", "fitted")
    for x in cal["held"]:
        name = f"frames.{x['frame']}." + ("joint.zero_offset_deg" if x["key"] == "zero_offset_deg" else f"{x['key']}[{x['index']}]")
        p.add_row(name, x["group"], "", "", f"(prior {x['prior_sigma']})", escape(x["reason"]))
    r = cal["residuals_px"]
    s = Table(title="residuals of the fit observations (px)")
    for c in ("", "rms", "median", "max"):
        s.add_column(c)
    s.add_row("before", f"{r['fit_before_rms']:.2f}", f"{r['fit_before_median']:.2f}", "")
    s.add_row("after", f"{r['fit_after_rms']:.2f}", f"{r['fit_after_median']:.2f}", f"{r['fit_after_max']:.2f}")
    return [t, p, s]


# ------------------------------------------------------------------------------------------ the verbs' output
def print_json(schema: str | None, body) -> None:
    """Machine-readable output of a verb: one JSON document on stdout carrying its schema id (``None``: the
    document already is one, e.g. a sheet)."""
    doc = body if schema is None else {"schema": schema, **body}
    sys.stdout.write(json.dumps(doc, indent=2, default=str) + "\n")


def warn_unchecked(sheet: dict) -> None:
    """The sheet's commands no terrain check passed, one warning line on stderr (nothing when all were checked)."""
    from pipeline.products.sheet import unchecked_warning

    if (w := unchecked_warning(sheet)):
        err.print(f"[yellow]warning[/] {escape(w)}", highlight=False, soft_wrap=True)


def sheet_outcome(sheet: dict, json_out: bool, written: Path | None) -> int:
    """Print a sheet (table or JSON), its refusals and the unchecked-commands warning; 3 when any target was
    refused."""
    sheet = sheet.to_json_dict() if hasattr(sheet, "to_json_dict") else sheet  # a typed sheet: its JSON object
    if json_out:
        sys.stdout.write(json.dumps(sheet, indent=2) + "\n")
    else:
        out.print(commands_table(sheet))
    print_refusals(sheet["refused"])
    warn_unchecked(sheet)
    if not json_out:
        if sheet["refused"] and not sheet["commands"]:
            out.print("every target was refused: the sheet holds no command, only the refusals")
        if written is not None:
            out.print(f"sheet: {written}  (+ {written.with_suffix('.txt').name})")
    return 3 if sheet["refused"] else 0


def day_outcome(res, json_out: bool, seconds: float) -> int:
    """``mastaim run``: where the report is (stderr), then the sheet."""
    err.print(f"report: {_report(res.workspace)}  ({seconds:.1f} s)", highlight=False)
    return sheet_outcome(res.sheet, json_out, res.sheet_path)


def terrain_outcome(ctx, ws, run_log: dict, products: dict, json_out: bool, seconds: float) -> int:
    if json_out:
        print_json("mastaim.run_log/1", {"station": ctx.station.id, "workspace": str(ws), **run_log, "products": products})
        return 0
    out.print(stages_table(f"terrain of station {ctx.station.id} -> {ws}", run_log))
    out.print(f"DEM: {products['dem']}  DOM: {products['dom']}  ({seconds:.1f} s)")
    return 0


def traverse_tables(tr) -> list[Table]:
    """A traverse: its stations (pose and 1σ in their site frame) and its edges (kind, whether they passed)."""
    import numpy as np

    from pipeline.geometry.frames import hpr_deg_from_T_site_rover

    t = Table(title=f"traverse: {len(tr.stations)} station(s) in site frame(s) {', '.join(f.name for f in tr.frames)}")
    for c in ("station", "frame", "N m", "E m", "D m", "heading deg", "σ N,E,D m", "σ heading deg", "source"):
        t.add_column(c, justify="left" if c in ("station", "frame", "source") else "right")
    for s in tr.stations:
        p = s.pose or s.telemetry
        pos, hpr = hpr_deg_from_T_site_rover(p.matrix)
        sig = np.sqrt(np.clip(np.diag(p.cov), 0.0, None))
        t.add_row(escape(s.id), escape(p.frame) + (" (opens it)" if s.opens_frame else ""), *(f"{v:.3f}" for v in pos),
                  f"{hpr[0]:.3f}", ", ".join(f"{v:.3f}" for v in sig[3:]), f"{np.degrees(sig[2]):.3f}", escape(s.source))
    e = Table(title=f"edges ({len(tr.edges)}; solver: {tr.solver.get('iterations', '-')} iterations)")
    for c in ("kind", "from", "to", "passed", "detail"):
        e.add_column(c)
    for x in tr.edges:
        gates = x.detail.get("failed_gates") or []
        passed = "-" if x.kind == "odometry" else ("yes" if not gates else "edge (sigmas over the hand-off gates: "
                                                   + ", ".join(gates) + ")")
        det = ", ".join(f"{k} {x.detail[k]:.3g}" if isinstance(x.detail[k], float) else f"{k} {x.detail[k]}"
                        for k in ("inliers", "rms_px", "made_by") if k in x.detail)
        t_loop = " loop closure" if x.detail.get("loop_closure") else ""
        e.add_row(x.kind + t_loop, escape(x.from_station), escape(x.to_station), passed, escape(det))
    return [t, e]


def traverse_doc(tr, folder) -> dict:
    return {"folder": str(folder), **tr.model_dump(mode="json")}


def traverse_outcome(tr, out_dir, json_out: bool) -> int:
    """``mastaim traverse``: the solved traverse and where it was written."""
    if json_out:
        print_json("mastaim.traverse/1", traverse_doc(tr, out_dir))
        return 0
    for t in traverse_tables(tr):
        out.print(t)
    out.print(f"traverse: {Path(out_dir) / 'traverse.json'}  (a later day: mastaim run ... --previous WS --traverse "
              f"{out_dir})", markup=False, highlight=False)
    return 0


def status_outcome(st, json_out: bool) -> int:
    """``mastaim status``: a workspace's stages, or (a traverse folder) its traverse."""
    if hasattr(st, "traverse"):  # a traverse folder (day_verbs.TraverseStatus)
        if json_out:
            print_json("mastaim.status/1", {"traverse": traverse_doc(st.traverse, st.folder)})
            return 0
        for t in traverse_tables(st.traverse):
            out.print(t)
        return 0
    if json_out:
        print_json("mastaim.status/1", st.as_dict())
        return 0
    out.print(status_table(f"workspace {st.ws} (station {st.ctx.station.id})", st.states))
    if st.displacement is not None:
        out.print(st.displacement.summary(), markup=False, highlight=False)
    return 0


def picks_outcome(picked, refused, cat, json_out: bool) -> int:
    """``mastaim pick``: the picks (no table when nothing was picked) and the refusals; 3 when any."""
    if json_out:
        print_json("mastaim.picks/1", {"catalogue": str(cat), "picked": [p.model_dump(mode="json") for p in picked],
                                       "refused": [r.model_dump(mode="json") for r in refused]})
        return 3 if refused else 0
    if picked:  # a pick that was refused only is its refusal, not an empty table
        t = Table(title=f"picked -> {cat}")
        for c in ("target", "by", "N m", "E m", "D m", "σ m", "note"):
            t.add_column(c)
        for pt in picked:
            t.add_row(escape(pt.id), pt.picked_by, *(f"{v:.3f}" for v in pt.site_ned_m), f"{pt.sigma_m:.3f}",
                      escape(pt.note or ""))
        out.print(t)
    print_refusals([r.model_dump() for r in refused], advice=False)
    return 3 if refused else 0


def replay_outcome(results: list[dict], json_out: bool, traverse_dir: Path | None = None) -> int:
    """The replayed stations' tables (and, for a replayed traverse, its rebuilt folder)."""
    if json_out:
        doc = results if traverse_dir is None else {"schema": "mastaim.replay_traverse/1", "stations": results,
                                                    "traverse": str(traverse_dir)}
        sys.stdout.write(json.dumps(doc, indent=2) + "\n")
        return 0
    if traverse_dir is not None:
        out.print(f"traverse rebuilt (graph solved once, products written): {traverse_dir}")
    for t in replay_tables(results):
        out.print(t)
    return 0


def demo_doc(res: dict) -> dict:
    """The demo's results as JSON: per station its sheet, report and each command's closed loop."""
    stations = {}
    for sid, (day, sim) in res["stations"].items():
        stations[sid] = {"sheet": str(day.sheet_path), "report": str(_report(day.workspace)),
                         "mscam_frames": f"{day.workspace}/mscam/",
                         "commands": [{"target_id": c.target_id, "flow": c.flow, "mast": c.mast.model_dump(),
                                       "roi_windows": c.mscam.roi_windows,
                                       "three_sigma_deg": c.aiming_error.three_sigma_deg,
                                       "closed_loop": sim[c.target_id].as_dict()} for c in day.sheet.commands],
                         "refused": [{"target_id": r.target_id, "check": r.check} for r in day.sheet.refused]}
    return {"stations": stations, "seconds": round(res["seconds"], 1)}


def demo_outcome(res: dict, json_out: bool) -> int:
    if json_out:
        print_json("mastaim.demo/1", demo_doc(res))
        return 0
    t = Table(title="mastaim demo: sample stations A then B (closed loop on the true rover and terrain)")
    for c in ("station", "target", "flow", "yaw_deg", "pitch_deg", "windows", "3σ deg", "simulated miss px", "in block"):
        t.add_column(c)
    for sid, (day, sim) in res["stations"].items():
        for c in day.sheet["commands"]:
            r = sim[c["target_id"]]
            t.add_row(sid, c["target_id"], c["flow"], f"{c['mast']['yaw_deg']:.3f}", f"{c['mast']['pitch_deg']:.3f}",
                      ",".join(map(str, c["mscam"]["roi_windows"])), f"{c['aiming_error']['three_sigma_deg']:.2f}",
                      f"{r.miss_px:.1f}", "yes" if r.inside_block and r.visible else "[red]NO[/]")
        for r in day.sheet["refused"]:
            t.add_row(sid, r["target_id"], f"refused: {r['check']}", "", "", "", "", "", "")
    out.print(t)
    for sid, (day, _) in res["stations"].items():
        out.print(f"station {sid}: sheet {day.sheet_path}, report {_report(day.workspace)}, "
                  f"true MSCam frames {day.workspace}/mscam/")
    out.print(f"demo finished in {res['seconds']:.1f} s")
    return 0


def sample_outcome(st, json_out: bool) -> int:
    if json_out:
        print_json("mastaim.sample/1", st.as_dict())
    elif st.rebuilt:
        out.print(f"sample stations: {st.build}/A, {st.build}/B")
    else:
        out.print(f"sample stations are fresh: {st.build}/A, {st.build}/B")
    return 0


def simulate_outcome(res: list, sheet_file, station, out_dir, frames: bool, json_out: bool) -> int:
    """``mastaim simulate``: the closed loop per command; 3 when a target missed its block or was hidden."""
    if json_out:
        print_json("mastaim.closed_loop/1", {"sheet": str(sheet_file), "station": str(station),
                                             "results": [r.as_dict() for r in res]})
    else:
        t = Table(title=f"closed loop on the truth of {station}")
        for c in ("target", "true px", "miss px", "in block", "visible", "truth", "frame"):
            t.add_column(c)
        for r in res:
            t.add_row(escape(r.target_id), "{:.1f}, {:.1f}".format(*r.true_px), f"{r.miss_px:.2f}",
                      "yes" if r.inside_block else "[red]NO[/]", "yes" if r.visible else "[red]NO[/]", r.truth_source,
                      Path(r.png).name if r.png else "-")
        out.print(t)
        if frames:
            out.print(f"returned frames (downlinked windows): {out_dir / 'frames'}  (mastaim calibrate WS --frames ...)")
    return 0 if all(r.inside_block and r.visible for r in res) else 3


def calibration_outcome(run, path, json_out: bool) -> int:
    if json_out:
        sys.stdout.write(json.dumps(run.config["calibration"], indent=2) + "\n")
    else:
        for t in calibration_tables(run):
            out.print(t)
    err.print(f"calibrated config: {path}  (based on {run.base.name}; replay with mastaim replay WS... --rover {path})",
              highlight=False)
    return 0


def error_map_outcome(summary: dict, out_dir, json_out: bool) -> int:
    if json_out:
        print_json("mastaim.error_map/1", summary)
        return 0
    t = Table(title="aiming error, 3σ over the grid (deg)")
    for c in ("source", "max", "mean", "min", "paper"):
        t.add_column(c, justify="right")
    for k, paper in (("joint", "0.85"), ("target", "0.4"), ("combined", "1.25")):
        s = summary["three_sigma_deg"][k]
        if s:
            t.add_row(k, f"{s['max']:.3f}", f"{s['mean']:.3f}", f"{s['min']:.3f}", paper)
    out.print(t)
    out.print(f"written: {out_dir}/error_map.json, "
              + ", ".join(Path(p).name for k in ("png", "svg", "data") for p in summary[k]))
    return 0


def rover_outcome(ex, json_out: bool) -> int:
    """``mastaim rover``: the frame tree (and the files exported)."""
    m = ex.model
    if json_out:
        print_json("mastaim.rover/1", {"name": m.name, "file": str(m.path), "sha256": m.sha256, "frames": ex.frames(),
                                       "cameras": sorted(m.config.cameras), "urdf": str(ex.urdf) if ex.urdf else None,
                                       "spice_fk": str(ex.spice) if ex.spice else None})
        return 0
    t = Table(title=f"{m.name}  ({m.path})")
    for c in ("frame", "parent", "joint", "origin in rover at 0,0 (m)"):
        t.add_column(c)
    for f in m.frame_names[1:]:
        spec = m.config.frames[f]
        j = spec.joint
        js = "" if j is None else (f"{j.name} {list(j.limits_deg)}" if j.name else f"fixed {j.fixed_deg}°")
        o = m.T_rover(f)[:3, 3]
        t.add_row(f, spec.parent, js, f"{o[0]:+.3f} {o[1]:+.3f} {o[2]:+.3f}")
    out.print(t)
    if ex.urdf:
        out.print(f"URDF: {ex.urdf}")
    if ex.spice:
        out.print(f"SPICE FK: {ex.spice}")
    return 0


def kernels_outcome(k, sheet_file, out_dir, json_out: bool) -> int:
    """``mastaim spice``: each command's epoch and the check of the kernels against the rover FK."""
    if json_out:
        sys.stdout.write(k.index.read_text())
        return 0
    t = Table(title=f"SPICE kernels of {sheet_file} -> {out_dir}")
    for c in ("target", "yaw_deg", "pitch_deg", "ET (TDB s past J2000)", "calendar (TDB)"):
        t.add_column(c)
    for e in k.epochs:
        t.add_row(e.target_id, f"{e.yaw_deg:.4f}", f"{e.pitch_deg:.4f}", f"{e.et_s:.1f}", e.calendar_tdb)
    out.print(t)
    out.print(f"kernels: {', '.join(p.name for p in k.kernels)}; load all from that folder: cd {k.out_dir} && "
              f"furnsh('{k.meta.name}')", markup=False, highlight=False)
    out.print(f"check: pxform/spkpos vs the rover FK at every command: {k.check.max_angle_deg:.2e} deg, "
              f"{k.check.max_position_m:.2e} m (frames {', '.join(k.rover.name(f) for f in k.check.frames)})")
    return 0


def labels_outcome(r, json_out: bool) -> int:
    """``mastaim import-labels``: how many frames and stations, and the station archives made."""
    if json_out:
        print_json("mastaim.import_labels/1", {"n_frames": r.n_frames, "n_stations": r.n_stations, "index": str(r.index),
                                               "stereo_stations": list(r.stereo_stations),
                                               "flagged": [c.as_dict() for c in r.flagged],
                                               "excluded_pairs": [{"left": a, "right": b, "why": w}
                                                                  for a, b, w in r.excluded_pairs]})
        return 0
    out.print(f"{r.n_frames} frames at {r.n_stations} stations -> {r.index}; "
              f"stereo station archives: {', '.join(r.stereo_stations) or 'none (no LEFT/RIGHT pair with images)'}",
              markup=False, highlight=False)
    for c in r.flagged:
        out.print(f"flagged {c.product_id} (sol {c.sol}, {c.instrument_id}): {c.reason}", markup=False, highlight=False)
    for a, b, why in r.excluded_pairs:
        out.print(f"pair excluded {a} + {b}: {why}", markup=False, highlight=False)
    return 0


def cameras_outcome(cams: list, json_out: bool) -> int:
    """``mastaim cameras``: one line per file's camera model."""
    if json_out:
        print_json("mastaim.cameras/1", {"cameras": [
            {"source": c.source, "product_id": c.product_id, "rover": c.rover, "instrument": c.instrument,
             "kind": c.kind, "size_px": [c.camera.width_px, c.camera.height_px], "reference_frame": c.reference_frame,
             "linearity_source": c.linearity_source, "mast_az_deg": c.mast_az_deg, "mast_el_deg": c.mast_el_deg,
             "config": c.config, "use": c.use, "summary": c.summary()} for c in cams]})
        return 0
    for c in cams:
        out.print(c.summary(), markup=False, highlight=False, soft_wrap=True)
    return 0


def real_pair_outcome(r, json_out: bool) -> int:
    """``mastaim import-pair``: the station archive written, its mast angles (and how they were estimated)."""
    from dataclasses import asdict

    est = asdict(r.estimated) if r.estimated is not None else None
    if json_out:
        print_json("mastaim.import_pair/1", {"station": str(r.root), "size_px": list(r.size_px), "bit_depth": r.bit_depth,
                                             "azimuth_deg": r.azimuth_deg, "elevation_deg": r.elevation_deg,
                                             "estimated": est})
        return 0
    out.print(f"station archive: {r.root} ({r.size_px[0]}x{r.size_px[1]} px, {r.bit_depth}-bit); mast azimuth "
              f"{r.azimuth_deg:.2f} deg, elevation {r.elevation_deg:.2f} deg "
              + ("(from the label)" if est is None else "(estimated, no label)"), markup=False, highlight=False)
    if est is not None:
        out.print("estimated: " + ", ".join(f"{k} {v:.4g}" if isinstance(v, float) else f"{k} {v}"
                                            for k, v in est.items()), markup=False, highlight=False, soft_wrap=True)
    return 0


@contextlib.contextmanager
def fraction_bar(label: str):
    """An ``update(frac)`` for one long computation: a transient bar on stderr."""
    from rich.progress import Progress

    with Progress(console=err, transient=True) as prog:
        task = prog.add_task(label, total=1.0)
        yield lambda frac: prog.update(task, completed=frac)
