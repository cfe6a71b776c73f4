"""The whole pipeline wired in one place: which stages, in which order, on which context.

``open_terrain_run`` builds the runner for ``mastaim terrain`` (and ``status``):
the request (station, settings) is recorded in the workspace so that a later
``status`` or rerun judges freshness against the same inputs.
"""

from __future__ import annotations

from pathlib import Path

from .errors import BadInput
from .rover_model import RoverModel
from .runner import Runner
from .settings import Settings
from .station import Station
from .workspace import Workspace


def terrain_stages():
    from stages.terrain.stages import TERRAIN_STAGES

    return [cls() for cls in TERRAIN_STAGES]


def open_terrain_run(station_dir: str | Path | None, ws_dir: str | Path, settings_file: str | Path | None = None,
                     progress_factory=None, record: bool = True, rover: str | Path | None = None,
                     settings: Settings | None = None) -> Runner:
    """Runner over the terrain stages.  With ``station_dir`` None, the workspace's recorded request is used."""
    from stages.terrain.stages import TerrainContext

    ws = Workspace(ws_dir)
    req = ws.read_json("request.json")
    if station_dir is None:
        if req is None:
            raise BadInput("not a mastaim workspace (no request.json)", file=str(ws.root))
        station_dir = req["station"]
        settings = Settings.model_validate(req["settings"])
        rover = rover or req.get("rover")
    elif settings is None:
        settings = Settings.load(settings_file)
    station = Station.open(station_dir)
    model = RoverModel.load(rover or station.info.rover_config)
    ctx = TerrainContext(station, model, settings, ws)
    if record:
        ws.write_json("request.json", {"station": str(Path(station_dir).resolve()),
                                       "settings": settings.model_dump(mode="json")})
    return Runner(ws, terrain_stages(), ctx, progress_factory)
