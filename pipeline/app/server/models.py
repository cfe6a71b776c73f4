"""Typed bodies of the picking page's HTTP API (they are its OpenAPI schema).

Frames and units as everywhere in mastaim: ``site`` is N, E, D (m) of the
station's telemetry site frame, the frame its DEM and DOM were built in;
``dom_px`` is (row, col) of the north-up DOM GeoTIFF (row 0 the northmost);
navcam pixels are (u, v) = (col, row) of a left image, (0, 0) the centre of the
top-left pixel; angles in degrees.
"""

from __future__ import annotations

from typing import Literal

from pydantic import BaseModel, ConfigDict, Field

from pipeline.products.results import Command, PickedTarget, Refusal, Vec2, Vec3


class _M(BaseModel):
    model_config = ConfigDict(extra="forbid")


class ApiError(_M):
    detail: str = Field(description="one line: what was wrong, naming the field and the value")


class Grid(_M):
    north0_m: float
    east0_m: float
    cell_m: float
    n_north: int
    n_east: int


class NavcamImage(_M):
    pair: str
    yaw_deg: float
    pitch_deg: float
    width_px: int
    height_px: int
    url: str = Field(description="the left image (PNG)")
    thumb_url: str
    estimated: list[str] = Field(default_factory=list,
                                 description="which of yaw_deg/pitch_deg are estimated, not measured (station.yaml)")


class RoverInfo(_M):
    name: str
    position_ned_m: Vec3
    heading_deg: float
    mast_ne_m: Vec2 = Field(description="site N, E of the MSCam at the current mast angles")
    mscam_grid: tuple[int, int] = Field(description="ROI window grid (rows, cols)")
    default_block: tuple[int, int]


class WorkspaceInfo(_M):
    workspace: str
    station: str
    sol: int
    site_frame: str
    rover: RoverInfo
    grid: Grid
    data_extent_ne_m: tuple[Vec2, Vec2] = Field(description="(N, E) min and max of the DEM cells with data")
    dom_url: str
    hillshade_url: str
    navcam: list[NavcamImage]
    estimated: str | None = Field(None, description="what of the station's pose and mast angles is estimated, and how "
                                                     "(station.yaml's estimated); None: all measured")
    previous_station: str | None
    day_targets_file: str
    day_targets: list[str]
    default_range_m: Vec2 = Field(description="allowed MSCam range a new pick gets unless told (as mastaim pick)")
    sheet: bool
    sheet_stale: bool = Field(description="picks were saved after the sheet was built")
    locked_by: dict | None = Field(description="the holder of the workspace lock, when another process holds it")
    traverse: str | None = Field(None, description="the traverse folder the page shows (GET /api/traverse), if any")


class Visibility(_M):
    clear: bool
    note: str


class Advice(_M):
    text: str
    position_ned_m: Vec3 | None = None
    heading_deg: float | None = None
    drive_m: float | None = None
    range_m: float | None = None


class PickOutcome(_M):
    """A target picked on this station's terrain and judged: range, flow, visibility (no command yet)."""

    target_id: str
    picked: PickedTarget | None = Field(description="the 3-D point and its sigma; None when the pick itself was refused")
    height_m: float | None = Field(None, description="height up (m) of the picked point, -D")
    dom_px: Vec2 | None = Field(None, description="(row, col) of the point on the DOM")
    navcam_px: dict[str, Vec2] = Field(default_factory=dict,
                                       description="(u, v) of the point in every left image it projects into")
    range_m: float | None = Field(None, description="MSCam-target distance once aimed (m)")
    allowed_range_m: Vec2
    flow: Literal["same_station", "cross_station"] | None = None
    advice: Advice | None = None
    visibility: Visibility | None = None
    refusal: Refusal | None = Field(None, description="why this target gets no command from here")


class AimOutcome(PickOutcome):
    command: Command | None = Field(None, description="the mast command (SPEC §9), as the aim stage makes it")
    footprint_ne_m: list[Vec2] | None = Field(None, description="site N, E polygon of the ROI block on the DEM")
    preview_png_base64: str | None = Field(None, description="predicted MSCam view from the DEM + DOM (PNG)")


class CommandSummary(_M):
    yaw_deg: float
    pitch_deg: float
    roi_windows: list[int]
    three_sigma_deg: float
    margin_px: Vec2
    flagged: bool


class TargetState(_M):
    """A target of the catalogue or of the day, with its status at this station."""

    id: str
    status: Literal["commanded", "handed_over", "refused", "saved", "catalogued"]
    flow: str | None = None
    handed_over_from: str | None = None
    site_ned_m: Vec3 | None = Field(None, description="where it is drawn, in this station's DEM frame")
    position_source: str | None = None
    range_m: float | None = None
    allowed_range_m: Vec2 | None = None
    command: CommandSummary | None = None
    refusal: Refusal | None = None
    footprint_ne_m: list[Vec2] | None = None
    navcam_px: dict[str, Vec2] = Field(default_factory=dict, description="(u, v) in the left images it falls into")
    in_day_targets: bool = False
    picked_by: str | None = None
    note: str | None = None
    history: list[dict] = []


class Saved(_M):
    target: dict = Field(description="the target as written into the day's targets file")
    picked: PickedTarget
    day_targets_file: str
    day_targets: list[str]
    catalogue: str


class SheetBuilt(_M):
    station: str
    seconds: float
    commands: list[str]
    refused: list[Refusal]
    stages: dict[str, str] = Field(description="stage -> ran | fresh")
    sheet_json_url: str
    sheet_txt_url: str


# ---------------------------------------------------------------------------------------- the traverse
class TraverseStation(_M):
    id: str
    order: int = Field(description="0 for the traverse's first station")
    workspace: str
    frame: str = Field(description="the site frame the traverse states its pose in")
    source: str = Field(description="what its pose rests on (the graph, or telemetry)")
    current: bool = Field(description="the station the page shows")
    earlier: bool = Field(description="before the current station in the traverse")
    position_ne_m: Vec2 = Field(description="N, E of its corrected pose, in the current station's DEM frame")
    heading_deg: float
    sigma_heading_deg: float
    ellipse_3sigma_m: tuple[float, float, float] = Field(description="3-sigma horizontal ellipse: semi-major, "
                                                                     "semi-minor (m), azimuth of the major axis (deg)")


class Ellipse(_M):
    station: str
    k_sigma: float
    ring_ne_m: list[Vec2] = Field(description="closed ring, N, E in the current station's DEM frame")


class EarlierTarget(_M):
    """A target of an earlier station's sheet (commanded, handed over or refused there), drawn here."""

    id: str
    station: str = Field(description="the earlier station whose sheet holds it")
    status: Literal["commanded", "handed over", "refused"]
    check: str | None = Field(None, description="the refusing check")
    reason: str | None = None
    note: str | None = None
    site_ne_m: Vec2 | None = Field(None, description="N, E in the current station's DEM frame (None: unplaced)")
    can_hand_over: bool = Field(description="refused there for its range: a hand-off to a later station takes it")


class TraverseInfo(_M):
    folder: str
    frame: str = Field(description="the site frame of the traverse products the path comes from")
    path_source: str = Field(description="the path.geojson read, or that it was made now")
    current: str
    stations: list[TraverseStation]
    path_ne_m: list[Vec2] = Field(description="the stations' corrected positions in order (current DEM frame)")
    ellipses: list[Ellipse]
    targets: list[EarlierTarget]


class OpenStation(_M):
    station: str = Field(description="id of a station of the traverse")


class HandOverRequest(_M):
    target_id: str = Field(description="a target catalogued at an earlier station of the traverse")


class HandOver(_M):
    """One earlier target handed to the current station (mastaim traverse-handoff's decision)."""

    target_id: str
    from_station: str
    to_station: str
    frame: str = Field(description="the site frame of the command's site coordinates")
    command: Command | None = Field(None, description="the mast command, when it fits its block")
    refusal: Refusal | None = Field(None, description="why not, naming the chain")
    chain: str = Field(description="the connection the target came through, e.g. A -[registration]-> B")
    connection: str = Field(description="graph or registration")
    stations: list[str]
    sigma_position_m: float
    sigma_heading_deg: float
    position: dict = Field(description="how the position was found (re-identified on this station's DOM, or the "
                                       "catalogue position)")
    cli: str = Field(description="the same hand-off on the command line (it writes DIR/handoffs/ID.json)")
