"""The picking page's HTTP API (FastAPI): everything the page does, so scripts can drive it too.

The OpenAPI document is at ``/openapi.json``; the interactive docs pages that
FastAPI would load from a CDN are switched off (nothing is fetched from the
network at run time).  Errors are JSON ``{"detail": "..."}`` with one line
naming the field: 400 bad input, 404 no such thing, 409 the workspace is
locked by another process or the id is taken, 422 well-formed but unusable
(a malformed body, or a preview of a target that gets no command).
"""

from __future__ import annotations

import threading
from pathlib import Path
from typing import Annotated

from fastapi import Body, FastAPI, Query, Request
from fastapi.exceptions import RequestValidationError
from fastapi.responses import FileResponse, JSONResponse, Response
from fastapi.staticfiles import StaticFiles

from pipeline import __version__
from pipeline.errors import BadInput, MastaimError
from pipeline.inputs.targets import Target
from pipeline.run.lock import WorkspaceLocked

from .models import (
    AimOutcome,
    ApiError,
    HandOver,
    HandOverRequest,
    OpenStation,
    PickOutcome,
    Saved,
    SheetBuilt,
    TargetState,
    TraverseInfo,
    WorkspaceInfo,
)
from .session import Conflict, NotFound, Session, Unprocessable
from .traverse_view import TraverseView

STATIC = Path(__file__).resolve().parent / "static"
ERRORS = {400: {"model": ApiError}, 404: {"model": ApiError}, 409: {"model": ApiError}, 422: {"model": ApiError}}
NO_STORE = {"Cache-Control": "no-store"}

TargetBody = Annotated[Target, Body(description="the target as in a targets file (SPEC §8): an id, exactly one of "
                                    "dom_px [row, col], navcam {pair, u, v}, site_ned_m [N, E, D] or rover_m, "
                                    "and optionally range_m [min, max], block, bands_nm, note",
                                    examples=[{"id": "rock_1", "dom_px": [400.0, 420.0], "range_m": [1.5, 6.0]}])]
Force = Annotated[bool, Query(description="accept a target without enough measured DEM support around it (like mastaim pick --force)")]


def _status(exc: BadInput) -> int:
    if isinstance(exc, (WorkspaceLocked, Conflict)):
        return 409
    if isinstance(exc, NotFound):
        return 404
    if isinstance(exc, Unprocessable):
        return 422
    return 400


class Pages:
    """The station the page shows (its :class:`Session`) and, on a traverse, the others it can switch to (one
    session per workspace, opened when first shown)."""

    def __init__(self, session: Session, traverse: TraverseView | None):
        self.session, self.traverse = session, traverse
        self._open = {session.root: session}
        self._lock = threading.Lock()

    def station(self) -> str:
        return self.traverse.station_of(self.session.root)

    def switch(self, sid: str) -> Session:
        ws = self.traverse.workspace(sid).resolve()
        with self._lock:
            if ws not in self._open:
                self._open[ws] = Session(ws)
            self.session = self._open[ws]
        return self.session

    def need_traverse(self) -> TraverseView:
        if self.traverse is None:
            raise NotFound("the page shows no traverse (start it with mastaim serve WS --traverse DIR, or run the "
                           "day with --traverse)", field="traverse")
        return self.traverse


def create_app(session: Session, traverse: TraverseView | None = None) -> FastAPI:
    pages = Pages(session, traverse)
    app = FastAPI(title="mastaim picking page", version=__version__, docs_url=None, redoc_url=None,
                  description="Pick and review MSCam targets on a station workspace: DOM, hillshade and navcam views, "
                              "picks through the pick and aim stages' code, the catalogue, the command sheet "
                              "(SPEC §14).  Frames: site N, E, D (m) of the station's DEM; dom_px (row, col) of the "
                              "north-up DOM; navcam (u, v) of a left image.")

    @app.exception_handler(BadInput)
    async def _bad(request: Request, exc: BadInput):
        return JSONResponse({"detail": str(exc)}, status_code=_status(exc))

    @app.exception_handler(RequestValidationError)
    async def _invalid(request: Request, exc: RequestValidationError):
        e = exc.errors()[0]
        loc = ".".join(str(x) for x in e.get("loc", ()) if not str(x).startswith("function-"))
        more = f" (and {len(exc.errors()) - 1} more)" if len(exc.errors()) > 1 else ""
        return JSONResponse({"detail": f"{loc}: {e.get('msg')}; got {e.get('input')!r}{more}"}, status_code=422)

    @app.exception_handler(MastaimError)
    async def _err(request: Request, exc: MastaimError):
        return JSONResponse({"detail": f"{type(exc).__name__}: {exc}"}, status_code=500)

    # ---------------------------------------------------------------- the page
    @app.get("/", include_in_schema=False)
    def index():
        return FileResponse(STATIC / "index.html", headers=NO_STORE)

    app.mount("/static", StaticFiles(directory=STATIC), name="static")

    @app.get("/api/health", summary="Liveness: the workspace the page shows")
    def health() -> dict:
        return {"ok": True, "workspace": str(pages.session.root), "version": __version__}

    # ---------------------------------------------------------------- what the page shows
    @app.get("/api/workspace", response_model=WorkspaceInfo, responses=ERRORS,
             summary="Station, rover, DEM grid, navcam images, the day's targets and the sheet's state")
    def workspace():
        info = pages.session.info()
        info.traverse = str(traverse.folder) if traverse is not None else None
        return info

    @app.get("/api/images/{which}.png", responses={**ERRORS, 200: {"content": {"image/png": {}}}},
             summary="The DOM or the hillshade of the dem stage (north up, one pixel per DEM cell)")
    def terrain_image(which: str):
        if which not in ("dom", "hillshade"):
            raise NotFound(f"no terrain image {which!r} (there are dom and hillshade)", field="which")
        return FileResponse(pages.session.dom_png(which), media_type="image/png", headers=NO_STORE)

    @app.get("/api/navcam/{pair}/left.png", responses={**ERRORS, 200: {"content": {"image/png": {}}}},
             summary="A navcam left image of the station (8-bit PNG), optionally downscaled")
    def navcam_image(pair: str, max_px: Annotated[int | None, Query(ge=16, le=8192,
                                                                  description="longest side (px)")] = None):
        path, data = pages.session.navcam_png(pair, max_px)
        if path is not None:
            return FileResponse(path, media_type="image/png")
        return Response(data, media_type="image/png")

    @app.get("/api/targets", response_model=list[TargetState], responses=ERRORS,
             summary="The catalogue's and the day's targets with their status (commanded, handed over, refused "
                     "with the reason, saved, catalogued) and, for commands, the ROI footprint on the DEM")
    def targets():
        return pages.session.targets()

    # ---------------------------------------------------------------- picking
    @app.post("/api/pick", response_model=PickOutcome, responses=ERRORS,
              summary="Pick a target (mastaim pick's code) and judge it: site point, height, sigma, range, flow "
                      "(same-station, or cross-station with the drive advice), visibility")
    def pick(target: TargetBody, force: Force = False):
        return pages.session.evaluate(target, force)

    @app.post("/api/aim", response_model=AimOutcome, responses=ERRORS,
              summary="The pick with its mast command (yaw/pitch, windows, 3 sigma, margin), the ROI footprint and "
                      "the predicted MSCam view (PNG, base64)")
    def aim(target: TargetBody, force: Force = False,
            preview: Annotated[bool, Query(description="render the predicted MSCam view")] = True):
        return pages.session.aim(target, force, preview)

    @app.post("/api/preview", responses={**ERRORS, 200: {"content": {"image/png": {}}}},
              summary="The predicted MSCam view of the target's command, rendered from the DEM + DOM (PNG)")
    def preview(target: TargetBody, force: Force = False):
        return Response(pages.session.preview_png(target, force), media_type="image/png")

    # ---------------------------------------------------------------- writing
    @app.post("/api/targets", response_model=Saved, status_code=201, responses=ERRORS,
              summary="Save a pick: into the catalogue and the day's targets file (WS/day_targets.yaml)")
    def save(target: TargetBody, force: Force = False,
             replace: Annotated[bool, Query(description="replace the day's target of the same id")] = False):
        return pages.session.save(target, force, replace)

    @app.delete("/api/targets/{target_id}", responses=ERRORS,
                summary="Drop a target from the day's targets file (its catalogue history stays)")
    def remove(target_id: str) -> dict:
        return {"day_targets": pages.session.remove(target_id)}

    @app.post("/api/sheet", response_model=SheetBuilt, responses=ERRORS,
              summary="Build the command sheet: run the day with the day's targets (fresh stages are reused)")
    def build_sheet():
        return pages.session.build_sheet()

    @app.get("/api/sheet.json", responses={**ERRORS, 200: {"content": {"application/json": {}}}},
             summary="Download the command sheet (JSON, schema mastaim.command_sheet/1)")
    def sheet_json():
        return FileResponse(pages.session.sheet_file(".json"), media_type="application/json", headers=NO_STORE,
                            filename=f"sheet_{pages.session.station_id}.json")

    @app.get("/api/sheet.txt", responses={**ERRORS, 200: {"content": {"text/plain": {}}}},
             summary="Download the command sheet's text rendering")
    def sheet_txt():
        return FileResponse(pages.session.sheet_file(".txt"), media_type="text/plain; charset=utf-8", headers=NO_STORE,
                            filename=f"sheet_{pages.session.station_id}.txt")

    # ---------------------------------------------------------------- the traverse
    @app.get("/api/traverse", response_model=TraverseInfo, responses=ERRORS,
             summary="The traverse the station belongs to: its stations in order, the path with each station's "
                     "3-sigma ellipse and the earlier stations' targets by status, in the shown station's DEM frame")
    def traverse_info():
        return pages.need_traverse().info(pages.station())

    @app.post("/api/traverse/station", response_model=WorkspaceInfo, responses=ERRORS,
              summary="Show another station of the traverse: the page then picks, aims and builds on its workspace")
    def open_station(body: OpenStation):
        pages.need_traverse()
        pages.switch(body.station)
        return workspace()

    @app.post("/api/traverse/handover", response_model=HandOver, responses=ERRORS,
              summary="Hand an earlier station's target over to the shown station (mastaim traverse-handoff's "
                      "code, not saved): its command, or the refusal with its reason and the chain")
    def hand_over(body: HandOverRequest):
        return pages.need_traverse().hand_over(pages.station(), body.target_id)

    return app
