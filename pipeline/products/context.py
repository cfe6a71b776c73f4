"""The run context: what a daily run was asked (``DayRequest``, recorded as ``request.json``),
the station as it was built (``BuiltStation``: the validated station, the rover model, the
workspace and the settings, with the workspace's terrain loaded once) and what every stage
reads (``RunContext``: its built station, the targets and, on a cross-station day, the
previous station).

A context is built only after every input validated (``pipeline.app.day.open_day``);
stages never re-validate and never read anything the context does not name.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
from pydantic import BaseModel, ConfigDict

from pipeline.geometry.frames import (
    T_site_rover_from_pose,
    hpr_deg_from_T_site_rover,
    invert_T,
    transform_points,
)
from pipeline.inputs.physical import Id, Name
from pipeline.inputs.settings import Settings
from pipeline.inputs.station import Station
from pipeline.inputs.targets import BlockSpec, Target
from pipeline.products.results import PickResult
from pipeline.products.sheet_model import Sheet
from pipeline.rover.model import RoverModel
from pipeline.run.workspace import Workspace

if TYPE_CHECKING:
    from pipeline.geometry.roi import RoiBlock
    from pipeline.products.terrain import TerrainProducts


class DayRequest(BaseModel):
    """The request of a run, as recorded in ``WS/request.json`` (paths absolute)."""

    model_config = ConfigDict(extra="forbid")
    station: Path
    settings: Settings = Settings()
    rover: str | None = None  # config name or path; None: the one the station names
    targets: Path | None = None  # None: the station's targets.yaml, if any
    previous: Path | None = None  # workspace of the previous station (cross-station day)
    handoff: list[Id] | None = None  # targets to hand over; None: the previous sheet's out-of-range refusals
    traverse: Path | None = None  # a traverse folder: the previous station's pose from its graph (None: its sheet's)
    force: bool = False  # accept targets on thinly supported DEM cells
    until: Name = "report"  # last stage to run (``dem`` for ``mastaim terrain``)
    block: tuple[int, int] | None = None  # ROI block rows x cols for targets without their own (None: the rover's)


def posed_station(station: Station, T_site_rover: np.ndarray, cov6: np.ndarray | None = None) -> Station:
    """``station`` with its rover pose replaced by ``T_site_rover`` (and, with ``cov6`` [rad, m], its sigmas:
    the rms position sigma, the heading and the larger tilt sigma); everything else as its archive states."""
    pos, hpr = hpr_deg_from_T_site_rover(T_site_rover)
    sig = {}
    if cov6 is not None:
        c = np.asarray(cov6, float)
        sig = {"position_sigma_m": float(np.sqrt(np.trace(c[3:, 3:]) / 3)),
               "heading_sigma_deg": float(np.rad2deg(np.sqrt(c[2, 2]))),
               "attitude_sigma_deg": float(np.rad2deg(np.sqrt(max(c[0, 0], c[1, 1]))))}
    pose = station.info.rover_pose.model_copy(update={
        "position_ned_m": tuple(float(v) for v in pos), "heading_deg": float(hpr[0]), "pitch_deg": float(hpr[1]),
        "roll_deg": float(hpr[2]), **sig})
    return replace(station, info=station.info.model_copy(update={"rover_pose": pose}))


@dataclass
class PreviousStation:
    """The station a cross-station day hands targets over from, posed where the traverse puts it.

    ``station`` carries the previous station's corrected pose (the traverse graph's, else the one its sheet
    states: its own displacement's, or its telemetry for the first station), never its telemetry alone; and
    ``picks`` are moved into that frame (a station's picks are made in its telemetry frame).  The new station's
    displacement is then relative to the corrected pose, and a chain of stations stays in one site frame.
    ``telemetry`` keeps the station as its archive states it."""

    ws: Workspace
    station: Station
    sheet: Sheet
    picks: PickResult
    handoff: list[str]
    stage_keys: dict[str, str]  # keys of its committed stages (pick, stereo, dem, ...)
    telemetry: Station | None = None  # as its archive states it (None: ``station`` is not re-posed)
    cov6: np.ndarray | None = None  # the corrected pose's covariance ([rad, m], left, site axes), if known
    pose_source: str = "telemetry"

    @classmethod
    def posed(cls, ws: Workspace, station: Station, sheet: Sheet, picks: PickResult, handoff: list[str],
              stage_keys: dict[str, str], T_site_rover: np.ndarray | None = None, cov6: np.ndarray | None = None,
              source: str | None = None) -> PreviousStation:
        """The previous station at ``T_site_rover`` (the traverse graph's pose; None: the pose its sheet states)."""
        if T_site_rover is None:
            p = sheet.rover_pose
            T_site_rover = T_site_rover_from_pose(p.position_ned_m, p.heading_deg, p.pitch_deg, p.roll_deg)
            source = source or f"sheet ({p.source})"
        T_corr_tel = T_site_rover @ invert_T(station.T_site_rover())
        if cov6 is None and np.allclose(T_corr_tel, np.eye(4), rtol=0, atol=1e-12):  # a first station: as it is
            return cls(ws, station, sheet, picks, handoff, stage_keys, telemetry=station, pose_source=source)
        at = posed_station(station, T_site_rover, cov6)
        moved = picks.model_copy(update={"picked": [
            pt.model_copy(update={"site_ned_m": tuple(float(v) for v in transform_points(T_corr_tel, pt.p_site))})
            for pt in picks.picked]})
        return cls(ws, at, sheet, moved, handoff, stage_keys, telemetry=station,
                   cov6=None if cov6 is None else np.asarray(cov6, float), pose_source=source or "traverse")

    @property
    def T_site_rover(self) -> np.ndarray:
        """The corrected pose (the one ``station`` carries; see the class)."""
        return self.station.T_site_rover()

    @property
    def pose_key(self) -> str:
        """A digest of the corrected pose (for the keys of the stages that use it: displacement, aim)."""
        import hashlib

        return hashlib.sha256((np.round(self.T_site_rover, 9) + 0.0).tobytes()).hexdigest()[:16]


def roi_block(model: RoverModel, spec: BlockSpec | dict | None = None) -> RoiBlock:
    """The MSCam ROI block of a target's ``block`` (rows, cols, top_left_window; None: the rover's default block)."""
    grid = model.mscam.grid
    if spec is None:
        return grid.block(*model.mscam.default_block)
    if isinstance(spec, dict):
        spec = BlockSpec(**spec)
    return grid.block(spec.rows, spec.cols, spec.top_left_window)


@dataclass(frozen=True)
class BuiltStation:
    """A station as its workspace built it: what the aim decision, the picking page and calibration read.

    ``station`` validated, ``model`` the rover it is planned with, ``ws`` the workspace holding its committed
    products, ``settings`` the day's.  The terrain (:meth:`terrain`) is the workspace's committed DEM products,
    loaded once per version of the dem stage; ``T_site_rover`` is the pose the DEM was built with (the station's
    pose), ``current_mast_deg`` the mast state before the commands (the last navcam pair's yaw, pitch; deg).
    """

    station: Station
    model: RoverModel
    ws: Workspace
    settings: Settings
    _terrain: dict = field(default_factory=dict, repr=False, compare=False)  # dem key -> TerrainProducts

    @property
    def T_site_rover(self) -> np.ndarray:
        """T_site_rover of the station (the pose its DEM was built with)."""
        return self.station.T_site_rover()

    @property
    def current_mast_deg(self) -> tuple[float, float]:
        """The mast state before the commands: the last navcam pair's (yaw, pitch) in deg."""
        last = self.station.navcam.pairs[-1]
        return (last.yaw_deg, last.pitch_deg)

    @property
    def dem_key(self) -> str | None:
        """The key of the committed dem stage (None: none committed)."""
        m = self.ws.manifest("dem")
        return m.get("key") if m else None

    def terrain(self) -> TerrainProducts:
        """The committed DEM products of the workspace, loaded once per version of the dem stage (or taken
        from :func:`pipeline.products.terrain_warm.warm` when they were loaded ahead)."""
        from pipeline.products.terrain import TerrainProducts
        from pipeline.products.terrain_warm import take_warm

        key = self.dem_key
        if key not in self._terrain:
            self._terrain.clear()
            self._terrain[key] = take_warm(self.ws.root) or TerrainProducts.load(self.ws.root)
        return self._terrain[key]

    def with_terrain_of(self, other: BuiltStation | None) -> BuiltStation:
        """This station, with the terrain ``other`` already loaded (and its ray-casting scene) when ``other`` is
        the same station over the same committed DEM; otherwise as it is (its terrain loaded when first asked)."""
        key = self.dem_key
        if other is None or other.station.root != self.station.root or key not in other._terrain:
            return self
        return replace(self, _terrain={key: other._terrain[key]})

    def block(self, spec: BlockSpec | dict | None = None) -> RoiBlock:
        """The MSCam ROI block of a target's ``block`` (:func:`roi_block`)."""
        return roi_block(self.model, spec)

    def aim_px(self, block: BlockSpec | dict | None = None) -> tuple[float, float]:
        """The MSCam pixel (u, v) a target is aimed at: the centre of ``block`` (None: the default block)."""
        return self.block(block).centre_px


@dataclass
class RunContext:
    """What every stage reads: the request, the built station (``built``), the day's targets and, on a
    cross-station day, the previous station."""

    request: DayRequest
    ws: Workspace
    station: Station
    model: RoverModel
    targets: list[Target]
    targets_path: Path | None
    previous: PreviousStation | None = None
    built: BuiltStation = field(init=False, repr=False)

    def __post_init__(self):
        self.built = BuiltStation(self.station, self.model, self.ws, self.request.settings)

    @property
    def settings(self) -> Settings:
        return self.request.settings

    @property
    def current_mast_deg(self) -> tuple[float, float]:
        """The mast state before the commands: the last navcam pair's angles."""
        return self.built.current_mast_deg

    def terrain(self) -> TerrainProducts:
        """The committed DEM products of this workspace (:meth:`BuiltStation.terrain`)."""
        return self.built.terrain()
