"""The command sheet as typed values (``mastaim.command_sheet/1``, SPEC §9): what the ``sheet`` stage writes and
every reader loads.

The JSON Schema (``schemas/command_sheet.schema.json``) stays the published contract and the authority on
bounds (finite numbers, ranges, patterns); these models state its shape: every object's fields in the order
the sheet writes them, the required ones required, enumerations as ``Literal``, no unknown key
(``extra="forbid"``).  ``Sheet.to_json_dict()`` is the sheet as written: a field a sheet left out (an
optional key: ``note``, ``block_3sigma``, ``advice``, ...) is left out again (``exclude_unset``), so a sheet
loaded and dumped gives back the same keys in the same order.  ``tests/test_sheet_model.py`` checks the models
and the schema agree.  Angles in degrees, lengths in metres, pixels (u = column, v = row) on the MSCam image.

Readers use attributes (``sheet.commands[0].mast.yaw_deg``).  Every part also answers ``part["key"]`` and
``part.get("key")`` (read only) for code outside ``pipeline/`` and ``stages/`` (tests, benchmarks) that still
reads the sheet as the dict it was.
"""

from __future__ import annotations

from typing import Any, Literal

from pydantic import BaseModel, ConfigDict, Field, model_validator

SCHEMA_ID = "mastaim.command_sheet/1"

Vec2 = tuple[float, float]
Vec3 = tuple[float, float, float]
CheckState = Literal["passed", "not_checked"]
RefusalCheck = Literal[
    "finite", "pick", "catalogue", "rover_body", "behind_camera", "joint_limits", "min_range", "convergence",
    "science_range", "visibility", "block_3sigma", "displacement:overlap", "displacement:matches",
    "displacement:inliers", "displacement:sigma_heading_deg", "displacement:sigma_position_m",
    "displacement:spread_m", "displacement:prior_position_m", "displacement:prior_heading_deg",
    "displacement:prior_attitude_deg", "displacement:shared_ground_m2", "displacement:coarse_inliers",
    "displacement:bearing_spread_deg", "displacement:range_spread_m", "displacement:rms_px"]

#: The day's checks a command planned without the station's terrain has not passed (they did not run)
TERRAIN_CHECKS = ("pick", "visibility")


class SheetPart(BaseModel):
    """A part of the sheet: no unknown key; read as attributes (``part["key"]``/``part.get``: see the module doc)."""

    model_config = ConfigDict(extra="forbid", populate_by_name=True)

    def __getitem__(self, key: str):
        name = _ALIASES.get(key, key)
        if name not in type(self).model_fields:
            raise KeyError(key)
        return getattr(self, name)

    def get(self, key: str, default=None):
        return self[key] if key in self else default  # noqa: SIM401 (this is the dict-like get)

    def __contains__(self, key: str) -> bool:
        return _ALIASES.get(key, key) in self.model_fields_set


_ALIASES = {"schema": "schema_id"}


# ----------------------------------------------------------------------------- a command
class SheetTarget(SheetPart):
    picked_by: Literal["rover_m", "site_ned_m", "dom_px", "navcam", "catalogue"]
    rover_m: Vec3
    site_ned_m: Vec3 | None
    sigma_m: float
    note: str | None = None


class MastDeg(SheetPart):
    yaw_deg: float
    pitch_deg: float


class SheetBlock(SheetPart):
    rows: int
    cols: int
    top_left_window: int
    edges_px: tuple[float, float, float, float]  # u_min, u_max, v_min, v_max


class SheetMscam(SheetPart):
    aim_px: Vec2
    predicted_target_px: Vec2
    roi_windows: list[int]
    block: SheetBlock
    bands_nm: list[float] | None = None


class SheetSolver(SheetPart):
    method: Literal["newton", "paper"]
    iterations: int
    residual_px: float
    alternatives_deg: list[Vec2] = []


class SheetAimingError(SheetPart):
    three_sigma_deg: float
    three_sigma_px: Vec2
    margin_px: Vec2
    margin_deg: float
    flagged: bool
    joint_sigma_deg: float
    target_sigma_m: float
    error_model: Literal["flat_joint_sigma", "calibrated_covariance"] = None  # absent on older sheets
    survey_sigma_px: Vec2 | None = None


class SheetChecks(SheetPart):
    in_front: Literal["passed"]
    joint_limits: Literal["passed"]
    min_range: Literal["passed"]
    science_range: Literal["passed"]
    converged: Literal["passed"]
    visibility: CheckState
    visibility_note: str = None  # optional, never null (the schema's ``text``)
    block_3sigma: Literal["passed", "flagged"] = None  # optional, never null


class SheetHandoff(SheetPart):
    """How a handed-over target came to this station: ``via`` the day's displacement from the previous station,
    or through a traverse's best connection (``chain``: the stations and the kind of each hop); from which
    station; how its position was found (``reidentification``)."""

    via: Literal["displacement", "traverse"]
    from_station: str
    chain: str | None = None
    reidentification: str | None = None


class SheetCommand(SheetPart):
    """One mast command: the target, the joint angles to uplink, the MSCam block, the solver, the predicted
    aiming error, the checks passed and (``unchecked``) the terrain checks that did not run."""

    target_id: str
    flow: Literal["same_station", "cross_station"]
    target: SheetTarget
    range_m: float
    allowed_range_m: Vec2
    mast: MastDeg
    mscam: SheetMscam
    solver: SheetSolver
    aiming_error: SheetAimingError
    checks: SheetChecks
    advice: str | None = None
    frame: str | None = None  # the site frame ``target.site_ned_m`` is in (absent on older sheets)
    handoff: SheetHandoff | None = None  # a target handed over from an earlier station
    unchecked: list[Literal["pick", "visibility"]]

    @model_validator(mode="before")
    @classmethod
    def _legacy(cls, raw):
        return with_legacy_unchecked(raw)


# ----------------------------------------------------------------------------- a refusal
class SheetSuggestedPose(SheetPart):
    """The advised drive spot of an out-of-range target: rover origin in the sheet's site frame (m), heading
    (deg), the same origin in the current rover frame (m), and what the advice found there."""

    position_ned_m: Vec3
    heading_deg: float
    rover_m: Vec3
    drive_m: float
    range_m: float
    slope_deg: float
    roughness_m: float


class SheetRefusal(SheetPart):
    """A target that got no command: the check that refused it, why, and advice where there is some."""

    target_id: str
    check: RefusalCheck
    reason: str
    advice: str | None = None
    suggested_pose: SheetSuggestedPose | None = None


# ----------------------------------------------------------------------------- the sheet's header
class SheetSoftware(SheetPart):
    name: Literal["mastaim"]
    version: str
    git_commit: str | None


class SheetRover(SheetPart):
    """The rover the sheet was planned for: its name, its config file (None: a model without a file) and the
    config's sha256."""

    name: str
    file: str | None
    sha256: str


class SheetInput(SheetPart):
    role: str
    path: str
    sha256: str


class SheetSettings(SheetPart):
    sha256: str
    values: dict[str, Any]


class SheetRoverPose(SheetPart):
    """T_site_rover of the day: rover origin in site NED (m), heading/pitch/roll (deg), where it came from."""

    position_ned_m: Vec3
    heading_deg: float
    pitch_deg: float
    roll_deg: float
    source: str


class Sheet(SheetPart):
    """A command sheet (``mastaim.command_sheet/1``)."""

    schema_id: Literal["mastaim.command_sheet/1"] = Field(alias="schema")
    software: SheetSoftware
    created_utc: str
    station: str | None
    rover: SheetRover
    inputs: list[SheetInput]
    settings: SheetSettings
    rover_pose: SheetRoverPose | None
    current_mast_deg: MastDeg
    commands: list[SheetCommand]
    refused: list[SheetRefusal]

    def to_json_dict(self) -> dict:
        """The sheet as its JSON file holds it (keys in the written order; optional keys only where set)."""
        return self.model_dump(mode="json", by_alias=True, exclude_unset=True)

    def command(self, target_id: str) -> SheetCommand | None:
        return next((c for c in self.commands if c.target_id == target_id), None)

    def refusal(self, target_id: str) -> SheetRefusal | None:
        return next((r for r in self.refused if r.target_id == target_id), None)


def with_legacy_unchecked(raw):
    """A command written before commands listed ``unchecked`` (d9e0b91), with it derived (exact for those
    sheets: one planned without terrain had visibility not_checked and no pick; one of the day passed both).
    Anything else is returned as it is."""
    if isinstance(raw, dict) and "unchecked" not in raw and isinstance(raw.get("checks"), dict):
        return {**raw, "unchecked": list(TERRAIN_CHECKS) if raw["checks"].get("visibility") == "not_checked" else []}
    return raw
