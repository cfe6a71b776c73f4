"""The run report: Markdown plus pictures of the day, each explained in the Markdown.

- ``dom_targets.png``, ``hillshade.png``: site maps (:mod:`.site_map`), north up, in site metres
  of the frame the DEM was built in, with scale bar, north arrow, legend, the rover, every target
  (commanded with its ROI footprint, handed over, refused with its check) and the advised drive spots.
- ``mscam_ID_figure.png``: the annotated MSCam preview of each command (:mod:`.mscam_figure`);
  ``mscam_ID.png`` is the same view at 1/4 scale, pixel-aligned, as the picking page shows it.  Drawn for
  the first :data:`MAX_PREVIEWS` commands of the sheet (every command of an ordinary day); a day of more
  commands lists the others, whose views the picking page renders on demand (0.3 s a command: a day of
  1000 would spend minutes drawing pictures nobody opens).

Previews are rendered from the rebuilt terrain (DEM surface textured with the
DOM), never from truth: they show what the plan expects to see.  Targets are
drawn from their rover coordinates through ``T_site_rover_dem``, the pose the
DEM was built with, whatever site frame the sheet states.
"""

from __future__ import annotations

import io
import multiprocessing
import threading
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from pipeline.files.atomic import atomic_write_bytes, atomic_write_text
from pipeline.geometry.frames import T_site_rover_from_pose, invert_T
from pipeline.products.sheet_model import Sheet
from pipeline.products.terrain import TerrainProducts
from pipeline.rover.model import RoverModel
from pipeline.run.cpu import workers
from pipeline.run.idle import run_idle
from pipeline.run.memory import keep_freed_memory

from .mscam_figure import draw_mscam_figure
from .mscam_view import footprint, mscam_preview, mscam_rays, mscam_render
from .site_map import DriveSpot, EarlierStation, MapScene, MapTarget, draw_site_map

#: the commands whose MSCam previews the report draws (the first of the sheet); the others are listed
MAX_PREVIEWS = 20


@dataclass
class RefusedAt:
    """Where a refused target is, in the DEM's site frame (N, E m), and how that was found."""

    ne_m: tuple[float, float] | None
    note: str
    handover_from: str | None = None


def _site(T: np.ndarray, rover_m) -> np.ndarray:
    return T[:3, :3] @ np.asarray(rover_m, float) + T[:3, 3]


def earlier_stations(previous, displacement, T_site_rover_dem: np.ndarray) -> list[EarlierStation]:
    """The previous station of a cross-station day in this DEM's frame: its pose in the chain's site frame
    (``previous.T_site_rover``) carried through this station's measured displacement when it passed (the DEM's
    telemetry pose T_dem against the corrected pose T_corr: T_dem T_corr^-1), else as the odometry has it
    (the telemetry frames taken as one site frame).  [] without a previous station."""
    if previous is None:
        return []
    if displacement is not None and displacement.passed and displacement.estimate is not None:
        M, note = T_site_rover_dem @ invert_T(displacement.T_site_rover), "through the measured displacement"
    else:
        M, note = np.eye(4), "through the odometry"
    T = M @ previous.T_site_rover
    f = T[:3, 2]  # rover Z (forward) in site NED
    return [EarlierStation(previous.station.id, (float(T[0, 3]), float(T[1, 3])),
                           float(np.degrees(np.arctan2(f[1], f[0]))), note)]


def build_scene(sheet: Sheet, model: RoverModel, terrain: TerrainProducts, T_site_rover_dem: np.ndarray, site_frame: str,
                refused_at: dict[str, RefusedAt], handover_from: str | None = None,
                earlier: list[EarlierStation] | None = None) -> MapScene:
    """What the maps draw, in the DEM's frame: commands from their ``rover_m``, refusals where ``refused_at``
    puts them, drive spots from each refusal's ``suggested_pose`` (its ``rover_m``; the heading turned from
    the sheet's site frame into the DEM's), and the ``earlier`` stations (:func:`earlier_stations`)."""
    scene = MapScene(station=str(sheet.station), site_frame=site_frame, T_site_rover=T_site_rover_dem,
                     earlier=list(earlier or []))
    for c in sheet.commands:
        p = _site(T_site_rover_dem, c.target.rover_m)
        hand = c.flow == "cross_station"
        scene.targets.append(MapTarget(id=c.target_id, kind="handover" if hand else "commanded", ne_m=(p[0], p[1]),
                                       handover_from=handover_from if hand else None,
                                       footprint_ne_m=footprint(model, terrain, T_site_rover_dem, c)))
    pose = sheet.rover_pose
    R_sheet = (T_site_rover_from_pose(pose.position_ned_m, pose.heading_deg, pose.pitch_deg,
                                      pose.roll_deg)[:3, :3] if pose else T_site_rover_dem[:3, :3])
    for r in sheet.refused:
        at = refused_at.get(r.target_id, RefusedAt(None, "no position known"))
        scene.targets.append(MapTarget(id=r.target_id, kind="refused", ne_m=at.ne_m, check=r.check,
                                       handover_from=at.handover_from, position_note=at.note))
        s = r.suggested_pose
        if r.check == "science_range" and not s:
            scene.no_drive_spot.append(r.target_id)
        if s:
            p = _site(T_site_rover_dem, s.rover_m)
            h = np.deg2rad(s.heading_deg)
            f = T_site_rover_dem[:3, :3] @ R_sheet.T @ np.array([np.cos(h), np.sin(h), 0.0])
            scene.drive_spots.append(DriveSpot(r.target_id, (p[0], p[1]), float(np.degrees(np.arctan2(f[1], f[0]))),
                                               s.drive_m, s.range_m))
    return scene


def _png_bytes(fig) -> bytes:
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=fig.dpi, pil_kwargs={"compress_level": 1})
    return buf.getvalue()


def _write(path: Path, data: bytes) -> str:
    atomic_write_bytes(path, data)
    return path.name


def _cv_png(img: np.ndarray) -> bytes:
    ok, buf = cv2.imencode(".png", img)
    return buf.tobytes()


def report_workers() -> int:
    """Processes drawing the report's pictures (``MASTAIM_REPORT_WORKERS`` overrides): the idle CPUs, at
    most 2 (:func:`pipeline.run.cpu.idle_cpus`); 1 (in-process) on a busy machine, where a second process only
    competes for a core."""
    return workers("MASTAIM_REPORT_WORKERS")


# What the pool's drawing jobs read, set before it forks (its workers inherit it; they never cast rays: the
# DEM renders are made in the parent, where open3d's thread pool lives).  One pool at a time per process
# (_POOL), so that reports drawn on two threads (a Dask worker's) never read each other's.
_JOBS: dict = {}
_POOL = threading.Lock()


def _draw(job: tuple[str, str], data: dict | None = None) -> bytes:
    """One picture of the report, as PNG bytes: ("map", layer), ("figure", target id) or ("view", target id),
    from ``data`` (in-process) or what the pool inherited."""
    kind, key = job
    j = _JOBS if data is None else data
    if kind == "map":
        return _png_bytes(draw_site_map(j["scene"], j["terrain"], key))
    c, img = j["commands"][key], j["renders"][key]
    if kind == "figure":
        return _png_bytes(draw_mscam_figure(j["model"], c, img))
    return _cv_png(mscam_preview(j["model"], j["terrain"], j["T"], c, render=img))


def _draw_all(jobs: list[tuple[str, str]], workers: int, data: dict) -> list[bytes]:
    if workers <= 1 or len(jobs) < 2:
        return [_draw(j, data) for j in jobs]
    ctx = multiprocessing.get_context("fork")
    with _POOL:
        _JOBS.update(data)
        try:
            with ProcessPoolExecutor(min(workers, len(jobs)), mp_context=ctx, initializer=keep_freed_memory) as ex:
                # three jobs a message: the queue to the workers then holds nine, enough for the time the
                # parent's idle work (below) keeps the pool's feeder thread from the GIL
                drawn = ex.map(_draw, jobs, chunksize=3)
                run_idle()  # what the day queued for a wait (the replay: the next station's terrain)
                return list(drawn)
        finally:
            _JOBS.clear()


def write_report(out: Path, terrain: TerrainProducts, sheet: Sheet, model: RoverModel, T_site_rover_dem: np.ndarray,
                 scene: MapScene, extra: dict | None = None, workers: int | None = None,
                 max_previews: int = MAX_PREVIEWS) -> Path:
    """``out/report.md`` with its pictures (see the module doc); returns the Markdown path.

    The MSCam views (of the first ``max_previews`` commands) are ray-cast here; the pictures are drawn on
    ``workers`` forked processes (:func:`report_workers` by default), the same bytes as in-process.
    """
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    commands = {c.target_id: c for c in sheet.commands[:max_previews]}
    rays = mscam_rays(model) if commands else None
    renders = {tid: mscam_render(model, terrain, T_site_rover_dem, c, rays=rays) for tid, c in commands.items()}
    maps = (("dom", "dom_targets.png"), ("hillshade", "hillshade.png"))
    pics = [(k, tid) for tid in commands for k in ("figure", "view")]
    # a site map (the longest jobs) at the head of each of the first two chunks of three (see _draw_all)
    jobs = [("map", maps[0][0]), *pics[:2], ("map", maps[1][0]), *pics[2:]]
    data = dict(scene=scene, terrain=terrain, model=model, T=T_site_rover_dem, commands=commands, renders=renders)
    drawn = _draw_all(jobs, report_workers() if workers is None else workers, data)
    pictures = dict(zip(jobs, drawn))
    files = {layer: _write(out / name, pictures[("map", layer)]) for layer, name in maps}
    previews = {tid: (_write(out / f"mscam_{tid}_figure.png", pictures[("figure", tid)]),
                      _write(out / f"mscam_{tid}.png", pictures[("view", tid)])) for tid in commands}
    lines = _head(sheet) + _commands(sheet) + _refusals(sheet, scene)
    for k, v in (extra or {}).items():
        lines += ["", f"## {k}", "", v]
    lines += _terrain_section(scene, files) + _preview_section(sheet, previews, model)
    lines += _undrawn_previews(sheet, previews)
    md = out / "report.md"
    atomic_write_text(md, "\n".join(lines) + "\n")
    return md


def _head(sheet: Sheet) -> list[str]:
    p = sheet.rover_pose
    pose = (f"Rover pose of the sheet: N {p.position_ned_m[0]:.3f} E {p.position_ned_m[1]:.3f} "
            f"D {p.position_ned_m[2]:.3f} m, heading {p.heading_deg:.2f}°, pitch {p.pitch_deg:.2f}°, "
            f"roll {p.roll_deg:.2f}° (source: {p.source})." if p else "The sheet states no rover pose.")
    return [f"# mastaim run report — station {sheet.station}", "",
            f"Software {sheet.software.version} ({str(sheet.software.git_commit or '')[:12]}), rover "
            f"{sheet.rover.name}, created {sheet.created_utc}.", "", pose]


def _commands(sheet: Sheet) -> list[str]:
    lines = ["", "## Commands", ""]
    if not sheet.commands:
        return lines + ["None: every target was refused." if sheet.refused else "None: there were no targets."]
    lines += ["| target | flow | yaw deg | pitch deg | range m | windows | 3σ deg | margin u, v px |",
              "|---|---|---|---|---|---|---|---|"]
    for c in sheet.commands:
        e = c.aiming_error
        flow = "cross_station (hand-over)" if c.flow == "cross_station" else c.flow
        lines.append(f"| {c.target_id} | {flow} | {c.mast.yaw_deg:.4f} | {c.mast.pitch_deg:.4f} | "
                     f"{c.range_m:.2f} | {','.join(map(str, c.mscam.roi_windows))} | {e.three_sigma_deg:.2f} | "
                     f"{e.margin_px[0]:.0f}, {e.margin_px[1]:.0f}{' FLAG' if e.flagged else ''} |")
    return lines


def _refusals(sheet: Sheet, scene: MapScene) -> list[str]:
    if not sheet.refused:
        return []
    where = {t.id: t for t in scene.targets if t.kind == "refused"}
    lines = ["", "## Refused (no command)", ""]
    for r in sheet.refused:
        t = where.get(r.target_id)
        pos = ("not on the maps (no position)" if t is None or t.ne_m is None
               else f"drawn on the maps at N {t.ne_m[0]:.2f} E {t.ne_m[1]:.2f} of the DEM's frame ({t.position_note})")
        lines.append(f"- **{r.target_id}** [{r.check}]: {r.reason}" + (f" — {r.advice}" if r.advice else "")
                     + f" — {pos}.")
        s = r.suggested_pose
        if s:
            n, e, d = s.position_ned_m
            lines.append(f"  - drive spot (sheet's site frame): N {n:.2f} E {e:.2f} D {d:.2f} m, heading "
                         f"{s.heading_deg:.1f}°; {s.drive_m:.1f} m from the rover; from there the MSCam is "
                         f"{s.range_m:.2f} m from the target; ground slope {s.slope_deg:.1f}°, roughness "
                         f"{s.roughness_m:.2f} m")
    return lines


def _terrain_section(scene: MapScene, files: dict) -> list[str]:
    kinds = {t.kind for t in scene.targets if t.ne_m is not None}
    drawn = ["the rover's origin (cyan dot) and heading (cyan arrow), in the pose the DEM was built with"]
    if "commanded" in kinds:
        drawn.append("each commanded target (green dot) with its ROI block's footprint on the DEM (green polygon: "
                     "where the block's edge rays meet the terrain)")
    if "handover" in kinds:
        drawn.append("each hand-over target commanded here (magenta diamond, dashed magenta footprint)")
    if "refused" in kinds:
        drawn.append("each refused target (red X, labelled with its check; a magenta edge marks a refused hand-over)")
    if scene.drive_spots:
        drawn.append("the advised drive spot of each out-of-range target (orange star, orange arrow: the heading to "
                     "drive to; dashed: the straight line from the rover; dotted: to the target)")
    missing = [t.id for t in scene.targets if t.ne_m is None]
    if missing:
        drawn.append(f"not drawn, for want of a position: {', '.join(missing)}")
    common = ("Axes: site east (right) and north (up) in metres of site frame "
              f"{scene.site_frame}, as the DEM was built (the station's telemetry pose); a scale bar at the lower "
              "right, a north arrow at the upper left. Pale blue stripes: no data (cells the navcams did not see or "
              "beyond the DEM's range), never ground. Drawn: " + "; ".join(drawn) + ".")
    return ["", "## Terrain", "",
            f"![DOM with the day's targets]({files['dom']})", "",
            "**DOM** (orthoimage, grey = reflectance, 1-99 % stretch). " + common, "",
            f"![hillshade with the day's targets]({files['hillshade']})", "",
            "**Hillshade** of the DEM (sun from azimuth 315°, elevation 45°, 1-99 % stretch): relief, rocks and slopes around the "
            "targets and the drive spots; the same marks as on the DOM."]


def _preview_section(sheet: Sheet, previews: dict, model: RoverModel) -> list[str]:
    if not previews:
        return []
    g = model.mscam.grid
    lines = ["", "## MSCam previews (rendered from the rebuilt terrain)", "",
             f"Each figure is what the plan expects the MSCam to see at the commanded yaw/pitch: the rebuilt DEM "
             f"textured with the DOM (never the truth), on MSCam pixel axes (u right, v down). White lines: the "
             f"{g.n_rows}×{g.n_cols} ROI windows of {g.window_px} px, each with its number (1-{g.n_windows}, row-major; "
             "green: the commanded block's windows); green box: the ROI block; cyan +: the aim point; red x: where "
             "the target is predicted to land (on the aim point when the solver converged); dashed yellow: its 3σ "
             "aiming error; pale blue stripes: rays that miss the DEM or land on DOM nodata. The title gives the "
             "target, yaw/pitch, range and allowed range, windows, 3σ and margin. The plain 1/4-scale view (as on "
             "the picking page) is linked under each figure.", ""]
    for c in sheet.commands:
        if c.target_id not in previews:  # beyond the first MAX_PREVIEWS: listed after (_undrawn_previews)
            continue
        fig, raw = previews[c.target_id]
        lines += [f"![{c.target_id}]({fig})", "", f"[{c.target_id}: plain view]({raw})", ""]
    return lines


def _undrawn_previews(sheet: Sheet, previews: dict) -> list[str]:
    """The commands beyond the first :data:`MAX_PREVIEWS`, named, with where their views are drawn."""
    rest = [c.target_id for c in sheet.commands if c.target_id not in previews]
    if not rest:
        return []
    return ["", f"### The other {len(rest)} commands (no preview drawn here)", "",
            f"This report draws the MSCam previews of the sheet's first {len(previews)} commands only (drawing "
            "each takes a third of a second). The picking page draws any target's plain view on demand "
            "(`mastaim serve WS`: pick the target and Aim, or `POST /api/preview`), aimed by the same code on the "
            "same terrain; their commands are in the table above: "
            + ", ".join(rest) + "."]
