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
