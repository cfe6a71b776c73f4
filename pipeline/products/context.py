"""The run context: what a daily run was asked (``DayRequest``, recorded as ``request.json``)
and what every stage reads (``RunContext``: the validated station, rover, settings,
targets and, on a cross-station day, the previous station).

A context is built only after every input validated (``pipeline.app.day.open_day``);
stages never re-validate and never read anything the context does not name.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from pydantic import BaseModel, ConfigDict

from pipeline.geometry.frames import T_site_rover_from_pose
from pipeline.inputs.physical import Id, Name
from pipeline.inputs.settings import Settings
from pipeline.inputs.station import Station
from pipeline.inputs.targets import Target
from pipeline.products.results import PickResult
from pipeline.rover.model import RoverModel
from pipeline.run.workspace import Workspace


class DayRequest(BaseModel):
    """The request of a run, as recorded in ``WS/request.json`` (paths absolute)."""

    model_config = ConfigDict(extra="forbid")
    station: Path
    settings: Settings = Settings()
    rover: str | None = None  # config name or path; None: the one the station names
    targets: Path | None = None  # None: the station's targets.yaml, if any
    previous: Path | None = None  # workspace of the previous station (cross-station day)
    handoff: list[Id] | None = None  # targets to hand over; None: the previous sheet's out-of-range refusals
    force: bool = False  # accept targets on thinly supported DEM cells
    until: Name = "report"  # last stage to run (``dem`` for ``mastaim terrain``)
    block: tuple[int, int] | None = None  # ROI block rows x cols for targets without their own (None: the rover's)


@dataclass
class PreviousStation:
    """The station a cross-station day hands targets over from."""

    ws: Workspace
    station: Station
    sheet: dict
    picks: PickResult
    handoff: list[str]
    stage_keys: dict[str, str]  # keys of its committed stages (pick, stereo, dem, ...)

    @property
    def T_site_rover(self) -> np.ndarray:
        """The pose its sheet states (telemetry, or corrected by its own displacement)."""
        p = self.sheet["rover_pose"]
        return T_site_rover_from_pose(p["position_ned_m"], p["heading_deg"], p["pitch_deg"], p["roll_deg"])


@dataclass
class RunContext:
    request: DayRequest
    ws: Workspace
    station: Station
    model: RoverModel
    targets: list[Target]
    targets_path: Path | None
    previous: PreviousStation | None = None
    _terrain: dict = field(default_factory=dict, repr=False)

    @property
    def settings(self) -> Settings:
        return self.request.settings

    @property
    def current_mast_deg(self) -> tuple[float, float]:
        """The mast state before the commands: the last navcam pair's angles."""
        last = self.station.navcam.pairs[-1]
        return (last.yaw_deg, last.pitch_deg)

    def terrain(self):
        """The committed DEM products of this workspace, loaded once per version of the dem stage (or taken
        from :func:`pipeline.products.terrain_warm.warm` when they were loaded ahead)."""
        from pipeline.products.terrain import TerrainProducts
        from pipeline.products.terrain_warm import take_warm

        m = self.ws.manifest("dem")
        key = m.get("key") if m else None
        if key not in self._terrain:
            self._terrain.clear()
            self._terrain[key] = take_warm(self.ws.root) or TerrainProducts.load(self.ws.root)
        return self._terrain[key]
