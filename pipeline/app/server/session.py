"""The workspace behind the picking page: every answer of the HTTP API, without HTTP.

A click becomes a :class:`~pipeline.inputs.targets.Target` (``dom_px``, ``navcam`` or
``site_ned_m``, as in a targets file) and goes through the code the day uses:
``stages.pick.picking.pick`` (what ``mastaim pick`` runs) resolves it on the
committed terrain; ``stages.aim.judge.judgement`` decides it at the
workspace's built station (``BuiltStation``): the aim stage's own decision (the
DEM visibility check with the pick's sigma, the run's ROI block, the mast
solution; out of range, the drive advice and its suggested pose).  Saving adds
the pick to the catalogue and to the day's targets file (``day_targets``) under
the workspace lock; building the sheet runs the day
(``pipeline.app.day.run_day``) with that file.  Nothing is written anywhere but
inside the workspace.
"""

from __future__ import annotations

import base64
import json
import re
import threading
import time
from dataclasses import dataclass
from functools import cached_property
from pathlib import Path

import cv2
import numpy as np

from pipeline.errors import BadInput, TargetRefused
from pipeline.geometry.frames import invert_T, transform_points
from pipeline.inputs.catalogue import Catalogue
from pipeline.inputs.targets import Target
from pipeline.products.artifacts import (
    aim_exists,
    load_aim,
    load_picks,
    load_sheet,
    picks_exist,
    sheet_exists,
    stage_manifest_path,
)
from pipeline.products.context import BuiltStation, RunContext
from pipeline.products.results import Command, PickedTarget, Refusal
from pipeline.products.terrain import TerrainProducts
from pipeline.run.lock import LOCK_NAME, WorkspaceLock
from stages.aim.judge import judgement
from stages.pick.picking import pick
from stages.sheet.mscam_view import footprint, mscam_preview

from . import day_targets
from .models import (
    Advice,
    AimOutcome,
    CommandSummary,
    Grid,
    NavcamImage,
    PickOutcome,
    RoverInfo,
    Saved,
    SheetBuilt,
    TargetState,
    Visibility,
    WorkspaceInfo,
)

#: Ids the page may give a target: they name files of the report (``mscam_<id>.png``).
TARGET_ID = re.compile(r"^[A-Za-z0-9][A-Za-z0-9_.-]{0,63}$")
THUMB_PX = 256


class Conflict(BadInput):
    """The request clashes with the workspace's state (HTTP 409)."""


class NotFound(BadInput):
    """No such target, image or sheet (HTTP 404)."""


class Unprocessable(BadInput):
    """Well-formed, but nothing can be made of it (HTTP 422): e.g. a preview of a refused target."""


@dataclass
class _View:
    """What every request reads, for one version of the request and the dem stage: the validated day context
    (its request, targets, previous station) and the built station the page judges at (its terrain loaded)."""

    ctx: RunContext
    built: BuiltStation
    version: tuple

    @property
    def terrain(self) -> TerrainProducts:
        return self.built.terrain()

    @cached_property
    def T_dem(self) -> np.ndarray:
        """T_site_rover the DEM was built with (the station's pose)."""
        return self.built.T_site_rover

    @cached_property
    def extent(self) -> tuple[tuple[float, float], tuple[float, float]]:
        g, ok = self.terrain.grid, np.isfinite(self.terrain.dem)
        if not ok.any():
            return (g.north0_m, g.east0_m), (float(g.north[-1]), float(g.east[-1]))
        i, j = np.flatnonzero(ok.any(axis=1)), np.flatnonzero(ok.any(axis=0))
        return (float(g.north[i[0]]), float(g.east[j[0]])), (float(g.north[i[-1]]), float(g.east[j[-1]]))


class Session:
    def __init__(self, ws_root: str | Path):
        self.root = Path(ws_root).resolve()
        self._compute = threading.RLock()  # the terrain's ray-casting scene and the caches are shared
        self._view: _View | None = None
        self._thumbs: dict[tuple[str, tuple], bytes] = {}
        self.view()  # validates the workspace: BadInput if it is not one with terrain
        self.warm_up()

    # ------------------------------------------------------------------ the day's context
    def _version(self) -> tuple:
        req = self.root / "request.json"
        dem = stage_manifest_path(self.root, "dem")
        return (req.stat().st_mtime_ns if req.exists() else None, dem.stat().st_mtime_ns if dem.exists() else None)

    def view(self) -> _View:
        """The current context, reopened when ``request.json`` or the dem stage changed on disk."""
        from pipeline.app.day import open_day, recorded_request

        with self._compute:
            v = self._version()
            if self._view is not None and self._view.version == v:
                return self._view
            ctx = open_day(recorded_request(self.root), self.root)
            if ctx.ws.manifest("dem") is None:
                raise BadInput("the workspace has no terrain yet (run mastaim terrain STATION --out WS first)",
                               file=str(self.root))
            # the same station over the same committed DEM: keep its terrain and ray-casting scene
            built = ctx.built.with_terrain_of(self._view.built if self._view is not None else None)
            built.terrain()
            self._view = _View(ctx, built, v)
            self._thumbs.clear()
            return self._view

    def warm_up(self) -> None:
        """Build the DEM's ray-casting scene and run the solver once, so the first click is as fast as the rest."""
        v = self.view()
        with self._compute:
            v.terrain.scene  # noqa: B018 - builds it
            p = transform_points(v.T_dem, np.array([-0.3, 0.0, 3.0]))  # ground 3 m ahead of the rover
            try:
                self._judge(v, PickedTarget(id="warm-up", site_ned_m=tuple(p), sigma_m=0.05, picked_by="site_ned_m",
                                            range_m=(0.1, 1e3)))
            except BadInput:
                pass

    # ------------------------------------------------------------------ workspace description
    @property
    def station_id(self) -> str:
        return self.view().built.station.id

    def info(self) -> WorkspaceInfo:
        v = self.view()
        ctx, st, model = v.ctx, v.built.station, v.built.model
        g = v.terrain.grid
        cam = model.camera(st.navcam.camera_left)
        pose, est = st.info.rover_pose, st.info.estimated
        yaw, pitch = v.built.current_mast_deg
        mast = (v.T_dem @ model.T_rover(model.mscam.frame, yaw, pitch))[:2, 3]
        grid = model.mscam.grid
        saved = day_targets.read(self.root)
        sheet_file = self.root / "sheet.json"
        dt_file = day_targets.path_of(self.root)
        stale = sheet_file.exists() and dt_file.exists() and dt_file.stat().st_mtime_ns > sheet_file.stat().st_mtime_ns
        return WorkspaceInfo(
            workspace=str(self.root), station=st.id, sol=st.info.sol, site_frame=st.info.site_frame,
            rover=RoverInfo(name=model.name, position_ned_m=tuple(pose.position_ned_m), heading_deg=pose.heading_deg,
                            mast_ne_m=(float(mast[0]), float(mast[1])), mscam_grid=(grid.n_rows, grid.n_cols),
                            default_block=tuple(model.mscam.default_block)),
            grid=Grid(north0_m=g.north0_m, east0_m=g.east0_m, cell_m=g.cell_m, n_north=g.n_north, n_east=g.n_east),
            data_extent_ne_m=v.extent,
            dom_url="/api/images/dom.png", hillshade_url="/api/images/hillshade.png",
            navcam=[NavcamImage(pair=p.id, yaw_deg=p.yaw_deg, pitch_deg=p.pitch_deg, width_px=cam.width_px,
                                height_px=cam.height_px, url=f"/api/navcam/{p.id}/left.png",
                                thumb_url=f"/api/navcam/{p.id}/left.png?max_px={THUMB_PX}",
                                estimated=est.pair_angles(p.id) if est else [])
                    for p in st.navcam.pairs],
            estimated=est.describe() if est else None,
            previous_station=ctx.previous.station.id if ctx.previous else None,
            day_targets_file=str(dt_file),
            day_targets=[t.id for t in (saved if saved is not None else ctx.targets)],
            default_range_m=tuple(Target.model_fields["range_m"].default),
            sheet=sheet_file.exists(), sheet_stale=stale, locked_by=self.lock_holder())

    def lock_holder(self) -> dict | None:
        """The process holding the workspace lock, if any (without taking it)."""
        import fcntl
        import os

        p = self.root / LOCK_NAME
        if not p.exists():
            return None
        fd = os.open(p, os.O_RDONLY)
        try:
            try:
                fcntl.flock(fd, fcntl.LOCK_SH | fcntl.LOCK_NB)
            except BlockingIOError:
                raw = p.read_text(errors="replace").strip()
                try:
                    return json.loads(raw) if raw else {"pid": None}
                except json.JSONDecodeError:
                    return {"pid": None}
            fcntl.flock(fd, fcntl.LOCK_UN)
            return None
        finally:
            os.close(fd)

    # ------------------------------------------------------------------ images
    def dom_png(self, which: str) -> Path:
        v = self.view()
        f = v.terrain.source / f"{which}.png"
        if not f.is_file():
            raise NotFound(f"the dem stage has no {which}.png", file=str(v.terrain.source))
        return f

    def navcam_png(self, pair: str, max_px: int | None) -> tuple[Path | None, bytes | None]:
        """The left image of a pair: the archive's file (8-bit) or an 8-bit rendering, downscaled to ``max_px``."""
        v = self.view()
        st = v.built.station
        if pair not in [p.id for p in st.navcam.pairs]:
            raise NotFound(f"no navcam pair {pair!r} (the station has {', '.join(p.id for p in st.navcam.pairs)})",
                           field="pair")
        f = st.image_path(pair, "left")
        key = (pair, (max_px, f.stat().st_mtime_ns))
        with self._compute:
            if key in self._thumbs:
                return None, self._thumbs[key]
        img = st.read_image(pair, "left", raw=True)
        if img.dtype == np.uint8 and max_px is None:
            return f, None
        if img.dtype != np.uint8:
            lo, hi = np.percentile(img, (0.5, 99.5))
            img = np.clip((img.astype(np.float32) - lo) * (255.0 / max(hi - lo, 1.0)), 0, 255).astype(np.uint8)
        if max_px is not None and max(img.shape) > max_px:
            s = max_px / max(img.shape)
            img = cv2.resize(img, (max(1, round(img.shape[1] * s)), max(1, round(img.shape[0] * s))),
                             interpolation=cv2.INTER_AREA)
        ok, buf = cv2.imencode(".png", img)
        data = buf.tobytes()
        with self._compute:
            self._thumbs[key] = data
        return None, data

    # ------------------------------------------------------------------ picking and judging
    def check_target(self, t: Target) -> None:
        """Requests the pick code would misread: bad ids, pixels off the DOM or off a navcam image (400)."""
        v = self.view()
        if not TARGET_ID.match(t.id):
            raise BadInput(f"target id {t.id!r} is not 1-64 letters, digits, '_', '.', '-' (starting with a letter or "
                           "digit)", field="id")
        g = v.terrain.grid
        if t.dom_px is not None:
            r, c = t.dom_px
            if not (-0.5 <= r <= g.n_north - 0.5 and -0.5 <= c <= g.n_east - 0.5):
                raise BadInput(f"DOM pixel (row {r}, col {c}) is outside the DOM ({g.n_north} rows x {g.n_east} cols)",
                               field="dom_px")
        if t.navcam is not None:
            st = v.built.station
            if t.navcam.pair not in [p.id for p in st.navcam.pairs]:
                raise BadInput(f"no navcam pair {t.navcam.pair!r} (the station has "
                               f"{', '.join(p.id for p in st.navcam.pairs)})", field="navcam.pair")
            cam = v.built.model.camera(st.navcam.camera_left)
            if not bool(cam.in_image(np.array([[t.navcam.u, t.navcam.v]]))[0]):
                raise BadInput(f"pixel ({t.navcam.u}, {t.navcam.v}) is outside the {cam.width_px}x{cam.height_px} px "
                               f"left image of pair {t.navcam.pair}", field="navcam.u/v")

    def _pick(self, v: _View, t: Target, force: bool) -> PickedTarget:
        b = v.built
        return pick(t, b.station, b.ws, b.model, b.terrain(), force=force, settings=b.settings.pick)

    def _judge(self, v: _View, pt: PickedTarget) -> tuple[PickOutcome, Command | None]:
        """Range, flow, visibility of a picked target: the aim stage's decision (``stages.aim.judge``)."""
        j = judgement(v.built, pt, v.ctx.request.block)
        out = PickOutcome(target_id=pt.id, picked=pt, height_m=-float(pt.site_ned_m[2]), allowed_range_m=pt.range_m,
                          dom_px=self._dom_px(v, pt.p_site), navcam_px=self._navcam_px(v, pt.p_site),
                          range_m=j.range_m, flow=j.flow)
        if j.visibility is not None:
            out.visibility = Visibility(clear=j.visibility[0], note=j.visibility[1])
        if isinstance(j.decision, Command):
            return out, j.decision
        out.refusal = j.decision
        if j.flow == "cross_station":
            s, text = j.advice, j.decision.advice
            out.advice = Advice(text=text) if s is None else Advice(
                text=text, position_ned_m=tuple(s["position_ned_m"]), heading_deg=s["heading_deg"],
                drive_m=s["drive_m"], range_m=s["range_m"])
        return out, None

    def _dom_px(self, v: _View, p_site: np.ndarray) -> tuple[float, float]:
        g = v.terrain.grid
        i, j = g.ij_of(p_site[0], p_site[1])
        return float(g.n_north - 1 - i), float(j)

    def _navcam_px(self, v: _View, p_site: np.ndarray) -> dict[str, tuple[float, float]]:
        """(u, v) of a site point in each left image it falls into (in front, inside; occlusion not checked)."""
        st, model = v.built.station, v.built.model
        cam = model.camera(st.navcam.camera_left)
        out = {}
        for p in st.navcam.pairs:
            T = v.T_dem @ model.T_rover(cam.frame, p.yaw_deg, p.pitch_deg)
            pc = transform_points(invert_T(T), np.asarray(p_site, float))[None]
            if float(cam.depth(pc)[0]) <= 0.05:
                continue
            uv = cam.project(pc)[0]
            if bool(cam.in_image(uv[None])[0]):
                out[p.id] = (float(uv[0]), float(uv[1]))
        return out

    def evaluate(self, t: Target, force: bool = False) -> PickOutcome:
        """Pick ``t`` on the terrain and judge it (no command shown): what a click on the page answers."""
        self.check_target(t)
        v = self.view()
        with self._compute:
            try:
                pt = self._pick(v, t, force)
            except TargetRefused as exc:
                return PickOutcome(target_id=t.id, picked=None, allowed_range_m=tuple(t.range_m),
                                   refusal=Refusal.of(exc))
            return self._judge(v, pt)[0]

    def aim(self, t: Target, force: bool = False, preview: bool = True) -> AimOutcome:
        """The pick, judged, with its mast command, ROI footprint and (``preview``) the predicted MSCam view."""
        self.check_target(t)
        v = self.view()
        with self._compute:
            try:
                pt = self._pick(v, t, force)
            except TargetRefused as exc:
                return AimOutcome(target_id=t.id, picked=None, allowed_range_m=tuple(t.range_m), refusal=Refusal.of(exc))
            judged, cmd = self._judge(v, pt)
            out = AimOutcome(**judged.model_dump())
            if cmd is None:
                return out
            d = cmd.model_dump(mode="json")
            fp = footprint(v.built.model, v.terrain, v.T_dem, d)
            out.command = cmd
            out.footprint_ne_m = None if fp is None else [(float(a), float(b)) for a, b in fp]
            if preview:
                out.preview_png_base64 = base64.b64encode(self._preview_png(v, d)).decode("ascii")
            return out

    def preview_png(self, t: Target, force: bool = False) -> bytes:
        a = self.aim(t, force, preview=True)
        if a.preview_png_base64 is None:
            r = a.refusal
            why = f"refused by {r.check}: {r.reason}" if r else "no command"
            raise Unprocessable(f"target {t.id!r} gets no command, so there is no MSCam view: {why}", field="target")
        return base64.b64decode(a.preview_png_base64)

    def _preview_png(self, v: _View, cmd: dict) -> bytes:
        rgb = mscam_preview(v.built.model, v.terrain, v.T_dem, cmd)
        ok, buf = cv2.imencode(".png", rgb)
        return buf.tobytes()

    # ------------------------------------------------------------------ targets of the catalogue and the day
    def targets(self) -> list[TargetState]:
        """Every target of the catalogue and of the day, with its status here and where to draw it."""
        v = self.view()
        ctx, ws = v.ctx, v.ctx.ws
        sheet = load_sheet(ws) if sheet_exists(ws) else None
        handed = set(load_aim(ws).handed_over) if aim_exists(ws) else set()
        picks = load_picks(ws) if picks_exist(ws) else None
        prev = ctx.previous
        saved = day_targets.read(self.root)
        day = {t.id: t for t in (saved if saved is not None else ctx.targets)}
        cat_path = self.root / "catalogue.sqlite"
        history: dict[str, dict] = {}
        if cat_path.exists():  # read only: an existing catalogue is not changed by opening it
            cat = Catalogue(cat_path)
            try:
                for tid in cat.ids():
                    history[tid] = cat.target(tid)
            finally:
                cat.close()
        out: dict[str, TargetState] = {}
        with self._compute:
            for c in sheet.commands if sheet else []:
                tid = c.target_id
                p = v.T_dem[:3, :3] @ np.array(c.target.rover_m) + v.T_dem[:3, 3]
                fp = footprint(v.built.model, v.terrain, v.T_dem, c)
                e = c.aiming_error
                out[tid] = TargetState(
                    id=tid, status="handed_over" if tid in handed else "commanded", flow=c.flow,
                    handed_over_from=prev.station.id if prev and tid in handed else None,
                    site_ned_m=tuple(float(x) for x in p), position_source="command (rover_m through the DEM pose)",
                    range_m=c.range_m, allowed_range_m=tuple(c.allowed_range_m),
                    command=CommandSummary(yaw_deg=c.mast.yaw_deg, pitch_deg=c.mast.pitch_deg,
                                           roi_windows=c.mscam.roi_windows,
                                           three_sigma_deg=e.three_sigma_deg, margin_px=tuple(e.margin_px),
                                           flagged=e.flagged),
                    footprint_ne_m=None if fp is None else [(float(a), float(b)) for a, b in fp],
                    picked_by=c.target.picked_by, note=c.target.note)
        for r in sheet.refused if sheet else []:
            tid = r.target_id
            st = TargetState(id=tid, status="refused", refusal=Refusal.model_validate(r.model_dump()))
            pk = picks.get(tid) if picks else None
            if pk is not None:
                st.site_ned_m, st.position_source = pk.site_ned_m, "pick at this station"
                st.allowed_range_m, st.picked_by, st.note = pk.range_m, pk.picked_by, pk.note
            elif prev is not None and tid in prev.handoff and prev.picks.get(tid) is not None:
                pp = prev.picks.get(tid)
                st.handed_over_from = prev.station.id
                st.site_ned_m = pp.site_ned_m
                st.position_source = f"pick at station {prev.station.id} (its telemetry frame)"
                st.allowed_range_m, st.picked_by, st.note = pp.range_m, pp.picked_by, pp.note
            out[tid] = st
        for tid, t in day.items():
            if tid not in out:
                out[tid] = TargetState(id=tid, status="saved", allowed_range_m=tuple(t.range_m), picked_by=t.picked_by,
                                       note=t.note)
        for tid, h in history.items():
            if tid not in out:
                out[tid] = TargetState(id=tid, status="catalogued", allowed_range_m=tuple(h["range_m"]), note=h["note"])
        handoff = set(prev.handoff) if prev is not None else set()
        for tid, st in out.items():
            st.in_day_targets = tid in day or tid in handoff
            h = history.get(tid)
            if h is not None:
                st.history = h["history"]
                if st.site_ned_m is None:
                    here = [o for o in h["history"] if o["station"] == ctx.station.id and o["picked_by"] != "handoff"]
                    if here:
                        st.site_ned_m = tuple(here[-1]["site_ned_m"])
                        st.position_source = "catalogue (latest pick at this station)"
            if st.site_ned_m is not None:
                st.navcam_px = self._navcam_px(v, np.array(st.site_ned_m))
        return list(out.values())

    # ------------------------------------------------------------------ writing: catalogue, day targets, sheet
    def save(self, t: Target, force: bool = False, replace: bool = False) -> Saved:
        """Pick ``t`` again, add it to the catalogue and to the day's targets file, under the workspace lock."""
        self.check_target(t)
        v = self.view()
        ctx = v.ctx
        if ctx.previous is not None and t.id in ctx.previous.handoff:
            raise Conflict(f"target {t.id!r} is handed over from station {ctx.previous.station.id} today; "
                           "give the new pick another id", field="id")
        with WorkspaceLock(self.root):
            with self._compute:
                try:
                    pt = self._pick(v, t, force)
                except TargetRefused as exc:
                    raise Unprocessable(f"the pick is refused, nothing saved: {exc.reason}", field=exc.check) from None
            current = day_targets.read(self.root)
            if current is None:
                current = list(ctx.targets)
            if any(x.id == t.id for x in current) and not replace:
                raise Conflict(f"the day already has a target {t.id!r}; save it with replace to pick it again",
                               field="id")
            updated = day_targets.upsert(current, t)
            cat = Catalogue.of_workspace(self.root)
            try:
                cat.add(pt.id, ctx.station.id, pt.site_ned_m, pt.sigma_m, pt.picked_by, pt.range_m, pt.block,
                        pt.bands_nm, pt.note, {**pt.detail, "via": "mastaim serve"})
            finally:
                cat.close()
            path = day_targets.write(self.root, updated)
        return Saved(target=t.model_dump(mode="json", exclude_none=True), picked=pt, day_targets_file=str(path),
                     day_targets=[x.id for x in updated], catalogue=str(self.root / "catalogue.sqlite"))

    def remove(self, target_id: str) -> list[str]:
        """Drop a target from the day's targets file (its catalogue history stays); the remaining ids."""
        with WorkspaceLock(self.root):
            current = day_targets.read(self.root)
            if current is None:
                current = list(self.view().ctx.targets)
            if not any(t.id == target_id for t in current):
                raise NotFound(f"the day has no target {target_id!r} (it has {', '.join(t.id for t in current) or 'none'})",
                               field="target_id")
            updated = day_targets.remove(current, target_id)
            day_targets.write(self.root, updated)
        return [t.id for t in updated]

    def build_sheet(self, log=lambda m: None) -> SheetBuilt:
        """Run the day (pick -> [displacement] -> aim -> sheet -> report; fresh stages reused) with the day's targets."""
        from pipeline.app.day import rebased_request, recorded_request, run_day

        rec = recorded_request(self.root)
        dt = day_targets.path_of(self.root)
        req = rebased_request(rec, targets=dt if dt.is_file() else rec.targets, until="report")
        t0 = time.perf_counter()
        res = run_day(req, self.root, log=log)
        secs = time.perf_counter() - t0
        self.view()
        return SheetBuilt(station=res.station, seconds=round(secs, 3), commands=[c.target_id for c in res.commands],
                          refused=[Refusal.model_validate(r.model_dump()) for r in res.refused],
                          stages={s["stage"]: s["status"] for s in res.run_log["stages"]},
                          sheet_json_url="/api/sheet.json", sheet_txt_url="/api/sheet.txt")

    def sheet_file(self, suffix: str) -> Path:
        f = self.root / f"sheet{suffix}"
        if not f.is_file():
            raise NotFound("the workspace has no command sheet yet (build it first)", file=str(self.root))
        return f
