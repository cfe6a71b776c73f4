"""The command sheet (SPEC §9): build, validate against the JSON Schema, write atomically, render.

Schema: ``pipeline/products/schemas/command_sheet.schema.json`` (``mastaim.command_sheet/1``); the typed
sheet (:class:`pipeline.products.sheet_model.Sheet`) is what ``build_sheet`` makes and ``load_sheet`` returns.
A sheet is written only after it validates: the schema (every number finite
and bounded), the cross-field rules JSON Schema cannot state (unique target
ids, ordered allowed ranges, the flag against the margin, ranges inside them)
and the rover it was planned for (joint limits, image size, window grid).  The
JSON and its text rendering are each replaced atomically.  Failed targets
appear under ``refused`` with their reason and get no command; a day on which
every target was refused still has its sheet (``commands: []``), and so does a
day with nothing to aim (a station without targets: both lists empty).
"""

from __future__ import annotations

import hashlib
import json
import math
import subprocess
from datetime import datetime, timezone
from functools import lru_cache
from pathlib import Path

import jsonschema
from jsonschema import Draft202012Validator
from pydantic import ValidationError

from pipeline import __version__
from pipeline.errors import BadInput, MastaimError
from pipeline.files.atomic import atomic_write_text
from pipeline.products.sheet_model import SCHEMA_ID, Sheet, with_legacy_unchecked

SCHEMA_PATH = Path(__file__).resolve().parent / "schemas" / "command_sheet.schema.json"
#: Size cap of a sheet read back (bytes): a sheet of a few hundred commands is well under it.
SHEET_MAX_BYTES = 16 * 1024 * 1024


@lru_cache(maxsize=1)
def schema() -> dict:
    return json.loads(SCHEMA_PATH.read_text(encoding="utf-8"))


def _finite_number(checker, instance) -> bool:
    return Draft202012Validator.TYPE_CHECKER.is_type(instance, "number") and math.isfinite(instance)


#: Draft 2020-12 where a "number" (and an "integer") must also be finite: NaN and inf are no numbers here.
FiniteValidator = jsonschema.validators.extend(
    Draft202012Validator,
    type_checker=Draft202012Validator.TYPE_CHECKER.redefine_many({
        "number": _finite_number,
        "integer": lambda c, x: _finite_number(c, x) and Draft202012Validator.TYPE_CHECKER.is_type(x, "integer"),
    }),
)


@lru_cache(maxsize=1)
def _validator():
    return FiniteValidator(schema())


def aiming_error_limits() -> tuple[float, float]:
    """The largest predicted 3-sigma aiming error a command can state: (deg, px along u or v).  A prediction
    beyond them says the pixel is unknown (a huge target sigma at close range): the planner refuses it."""
    e = schema()["$defs"]["command"]["properties"]["aiming_error"]["properties"]
    return float(e["three_sigma_deg"]["maximum"]), float(e["three_sigma_px"]["items"]["maximum"])


def refusal_checks() -> tuple[str, ...]:
    """The enumerated names a refusal's ``check`` may take."""
    return tuple(schema()["$defs"]["refusal_check"]["enum"])


#: schema_errors of recently validated sheets, by their canonical JSON's sha256 (a day validates the same sheet
#: when the sheet stage writes it and whenever a later stage or command loads it back)
_CHECKED: dict[bytes, tuple[str, ...]] = {}


def schema_errors(sheet: dict) -> list[str]:
    """Every schema violation as ``path: message`` (deepest first); a sheet of the same content as one checked
    in this process gets that check's result (JSON keeps 1 and 1.0, true and 1 apart, so the key does too)."""
    key = hashlib.sha256(json.dumps(sheet, sort_keys=True, default=repr).encode()).digest()
    if key not in _CHECKED:
        errs = sorted(_validator().iter_errors(sheet), key=lambda e: (list(e.absolute_path), e.message))
        if len(_CHECKED) >= 32:
            _CHECKED.pop(next(iter(_CHECKED)))
        _CHECKED[key] = tuple(f"{'/'.join(str(p) for p in e.absolute_path) or '/'}: {e.message}" for e in errs)
    return list(_CHECKED[key])


def rule_errors(sheet: dict) -> list[str]:
    """The cross-field rules JSON Schema cannot state (call on a schema-valid sheet)."""
    out = []
    ids = [c["target_id"] for c in sheet["commands"]] + [r["target_id"] for r in sheet["refused"]]
    dup = sorted({i for i in ids if ids.count(i) > 1})
    if dup:
        out.append(f"target ids {dup} appear more than once (commands and refusals together)")
    for k, c in enumerate(sheet["commands"]):
        at = f"commands/{k} ({c['target_id']})"
        lo, hi = c["allowed_range_m"]
        if not lo < hi:
            out.append(f"{at}/allowed_range_m: [{lo}, {hi}] is not ordered (min < max)")
        elif not lo <= c["range_m"] <= hi:
            out.append(f"{at}/range_m: {c['range_m']} m is outside allowed_range_m [{lo}, {hi}] though science_range passed")
        e = c["aiming_error"]
        slack = [m - s for m, s in zip(e["margin_px"], e["three_sigma_px"])]
        if e["flagged"] != (min(slack) <= 0):
            out.append(f"{at}/aiming_error/flagged: {e['flagged']} but the margin left after the 3-sigma extent is "
                       f"{slack[0]:.1f}, {slack[1]:.1f} px (flagged exactly when one is not positive)")
        if ("visibility" in c["unchecked"]) != (c["checks"]["visibility"] == "not_checked"):
            out.append(f"{at}/unchecked: {c['unchecked']} but checks/visibility is {c['checks']['visibility']!r} (visibility "
                       "is listed unchecked exactly when it was not checked)")
        bc = c["checks"].get("block_3sigma")
        if bc is not None and (bc == "flagged") != e["flagged"]:
            out.append(f"{at}/checks/block_3sigma: {bc!r} but aiming_error/flagged is {e['flagged']}")
        b = c["mscam"]["block"]
        if len(c["mscam"]["roi_windows"]) != b["rows"] * b["cols"] or b["top_left_window"] not in c["mscam"]["roi_windows"]:
            out.append(f"{at}/mscam/roi_windows: {c['mscam']['roi_windows']} is not the {b['rows']}x{b['cols']} block "
                       f"from window {b['top_left_window']}")
    return out


def rover_errors(sheet: dict, model) -> list[str]:
    """What the sheet asks of its rover that the rover cannot do: joint limits, image size, window grid."""
    out = []
    if sheet["rover"]["sha256"] != model.sha256:
        out.append(f"rover: the sheet names sha256 {sheet['rover']['sha256'][:12]}, the model is {str(model.sha256)[:12]}")
    cam = model.mscam
    w, h = cam.width_px, cam.height_px
    lim = {j: model.limits_deg(j) for j in ("yaw", "pitch")}
    nwin = cam.grid.n_windows

    def inside(uv):
        return -0.5 <= uv[0] <= w - 0.5 and -0.5 <= uv[1] <= h - 0.5

    for k, c in enumerate(sheet["commands"]):
        at = f"commands/{k} ({c['target_id']})"
        states = [("mast", (c["mast"]["yaw_deg"], c["mast"]["pitch_deg"]))]
        states += [(f"solver/alternatives_deg/{i}", tuple(a)) for i, a in enumerate(c["solver"].get("alternatives_deg", []))]
        for where, (y, p) in states:
            for j, v in (("yaw", y), ("pitch", p)):
                lo, hi = lim[j]
                if not lo - 1e-9 <= v <= hi + 1e-9:
                    out.append(f"{at}/{where}: {j} {v} deg is outside the joint limits [{lo}, {hi}] deg of {model.name}")
        m = c["mscam"]
        for key in ("aim_px", "predicted_target_px"):
            if not inside(m[key]):
                out.append(f"{at}/mscam/{key}: {m[key]} is outside the {w}x{h} px MSCam image")
        u0, u1, v0, v1 = m["block"]["edges_px"]
        if not (inside((u0, v0)) and inside((u1, v1))):
            out.append(f"{at}/mscam/block/edges_px: {m['block']['edges_px']} leaves the {w}x{h} px image")
        bad = [x for x in m["roi_windows"] if x > nwin]
        if bad:
            out.append(f"{at}/mscam/roi_windows: {bad} beyond the {nwin} windows of {model.name}'s MSCam")
    return out


@lru_cache(maxsize=1)
def software_version() -> dict:
    """Package version plus the git commit of the source tree when there is one."""
    commit = None
    try:
        out = subprocess.run(["git", "rev-parse", "HEAD"], cwd=Path(__file__).parent, capture_output=True,
                             text=True, timeout=5)
        if out.returncode == 0:
            commit = out.stdout.strip()
    except (OSError, subprocess.SubprocessError):
        pass
    return {"name": "mastaim", "version": __version__, "git_commit": commit}


def unchecked_of(command: dict, picked_on_terrain: bool) -> list[str]:
    """The terrain checks a command did not pass because they did not run (its sheet entry's ``unchecked``)."""
    out = [] if picked_on_terrain else ["pick"]
    if command["checks"]["visibility"] != "passed":
        out.append("visibility")
    return out


def as_sheet(sheet: Sheet | dict) -> Sheet:
    """``sheet`` as the typed Sheet (a dict is validated into one: pydantic's ValidationError if it is no sheet)."""
    return sheet if isinstance(sheet, Sheet) else Sheet.model_validate(sheet)


def as_dict(sheet: Sheet | dict) -> dict:
    """``sheet`` as the JSON object its file holds."""
    return sheet.to_json_dict() if isinstance(sheet, Sheet) else sheet


def unchecked_commands(sheet: Sheet) -> dict[str, list[str]]:
    """``{target_id: [unchecked checks]}`` of the sheet's commands that did not pass every check."""
    return {c.target_id: list(c.unchecked) for c in as_sheet(sheet).commands if c.unchecked}


def unchecked_warning(sheet: Sheet) -> str | None:
    """One line for ``simulate``/``spice``/``aim``: the commands no terrain check has passed, or None."""
    sheet = as_sheet(sheet)
    u = unchecked_commands(sheet)
    if not u:
        return None
    names = ", ".join(f"{k} ({'+'.join(v)})" for k, v in u.items())
    return (f"{len(u)} of {len(sheet.commands)} commands UNCHECKED: {names}: no check over the station's terrain "
            "ran (the target's place on the DEM, the line of sight); the day (mastaim run) refuses what it cannot see")


def build_sheet(*, station: str | None, rover, inputs: list[dict], settings, rover_pose: dict | None,
                current_mast_deg, commands: list, refused: list, picked_on_terrain: bool = False) -> Sheet:
    """The typed sheet (not yet validated against its schema, rules and rover: ``write_sheet`` does) of
    ``commands`` and ``refused`` (``results.Command``/``Refusal`` or their JSON dicts).  ``picked_on_terrain``:
    every command's target went through the pick stage on the station's DEM (the day); otherwise (default) each
    command lists ``pick`` as unchecked."""
    commands = [c if isinstance(c, dict) else c.model_dump(mode="json") for c in commands]
    refused = [r if isinstance(r, dict) else r.model_dump(mode="json") for r in refused]
    commands = [{**c, "unchecked": unchecked_of(c, picked_on_terrain)} for c in commands]
    return Sheet.model_validate({
        "schema": SCHEMA_ID,
        "software": software_version(),
        "created_utc": datetime.now(timezone.utc).strftime("%Y-%m-%dT%H:%M:%SZ"),
        "station": station,
        "rover": {"name": rover.name, "file": str(rover.path) if rover.path else None, "sha256": rover.sha256},
        "inputs": inputs,
        "settings": {"sha256": settings.sha256(), "values": settings.model_dump(mode="json")},
        "rover_pose": rover_pose,
        "current_mast_deg": {"yaw_deg": float(current_mast_deg[0]), "pitch_deg": float(current_mast_deg[1])},
        "commands": commands,
        "refused": refused,
    })


def validate_sheet(sheet: Sheet | dict, model=None) -> None:
    """Raise MastaimError (exit 1) if the sheet breaks its schema or rules, or (``model``) its rover: a bug."""
    sheet = as_dict(sheet)
    errs = schema_errors(sheet)
    if errs:
        raise MastaimError(f"command sheet fails its schema at {errs[0]}" + (f" (+{len(errs) - 1} more)" if len(errs) > 1 else ""))
    errs = rule_errors(sheet) + (rover_errors(sheet, model) if model is not None else [])
    if errs:
        raise MastaimError(f"command sheet fails a check at {errs[0]}" + (f" (+{len(errs) - 1} more)" if len(errs) > 1 else ""))


def sheet_rover(sheet: Sheet | dict, sheet_file: str | Path | None = None):
    """The RoverModel the sheet was planned for: the config file it records (a sheet of a model without a file:
    the rover of that name), checked against the sheet's sha256.  BadInput (exit 2) naming ``sheet_file`` (the
    sheet's own path, when it was read from one) and the field if that file is gone or changed since."""
    from pipeline.rover.model import RoverModel

    r = as_sheet(sheet).rover
    where = str(sheet_file) if sheet_file is not None else None
    if r.file is not None and not Path(r.file).is_file():
        raise BadInput(f"the rover config the sheet was planned with ({r.file!r}) is not there", file=where,
                       field="rover.file")
    model = RoverModel.load(r.file if r.file is not None else r.name)
    if model.sha256 != r.sha256:
        raise BadInput(f"{r.file or r.name} changed since the sheet was planned (sha256 {str(model.sha256)[:12]}, "
                       f"the sheet names {r.sha256[:12]})", file=where, field="rover.sha256")
    return model


def to_json(sheet: Sheet | dict) -> str:
    return json.dumps(as_dict(sheet), indent=2, sort_keys=False) + "\n"


def write_sheet(sheet: Sheet | dict, path: str | Path, model=None) -> tuple[Path, Path]:
    """Validate (schema, rules, the rover: ``model`` or the config the sheet names), then atomically write
    ``path`` (JSON) and ``path`` with suffix .txt (rendering)."""
    d = as_dict(sheet)
    validate_sheet(d, model if model is not None else sheet_rover(d))
    path = Path(path)
    txt = path.with_suffix(".txt")
    atomic_write_text(txt, render_text(as_sheet(sheet)))
    atomic_write_text(path, to_json(d))
    return path, txt


def load_sheet(path: str | Path) -> Sheet:
    """Read a sheet through the strict loading path (pipeline/files/strict_io.py); BadInput (exit 2) naming the file
    and field unless it passes its schema and rules and its target ids are safe ids (they name files)."""
    import re

    from pipeline.files.strict_io import read_data
    from pipeline.inputs.physical import ID_PATTERN

    if Path(path).suffix.lower() != ".json":
        raise BadInput("a command sheet is a .json file", file=str(path))
    sheet, _ = read_data(path, max_bytes=SHEET_MAX_BYTES)
    if not isinstance(sheet, dict):
        raise BadInput(f"not a valid {SCHEMA_ID} sheet: expected a JSON object", file=str(path))
    if isinstance(sheet.get("commands"), list):
        sheet["commands"] = [with_legacy_unchecked(c) for c in sheet["commands"]]
    errs = schema_errors(sheet) or rule_errors(sheet)
    if errs:
        where, _, msg = errs[0].partition(": ")
        raise BadInput(f"not a valid {SCHEMA_ID} sheet: {msg[:200]}", file=str(path), field=where) from None
    for part in ("commands", "refused"):
        for i, c in enumerate(sheet[part]):
            if not re.match(ID_PATTERN, c["target_id"]):
                raise BadInput(f"target id {c['target_id'][:80]!r} is not a safe id (letters, digits, _ - ., at most "
                               "64)", file=str(path), field=f"{part}/{i}/target_id")
    try:
        return Sheet.model_validate(sheet)
    except ValidationError as exc:  # the schema passed it: the model and the schema disagree (a bug)
        raise MastaimError(f"{path}: a schema-valid sheet the sheet model refuses: {exc.errors()[0]}") from None


def _xyz(v, labels="XYZ") -> str:
    return "-" if v is None else "  ".join(f"{a} {x:+.3f}" for a, x in zip(labels, v))


def _wrap_field(first: str, text: str, width: int = 110) -> list[str]:
    """``text`` wrapped after the prefix ``first``, continuation lines indented under the text."""
    import textwrap

    return textwrap.wrap(text, width, initial_indent=first, subsequent_indent=" " * len(first)) or [first]


def render_text(sheet: Sheet) -> str:
    """Human-readable rendering for the uplink review: every command in full, every refusal with its advice."""
    sheet = as_sheet(sheet)
    p = sheet.rover_pose
    pose = "none (targets given in the rover frame)" if p is None else (
        f"N {p.position_ned_m[0]:+.3f}  E {p.position_ned_m[1]:+.3f}  D {p.position_ned_m[2]:+.3f} m, "
        f"heading {p.heading_deg:.3f}  pitch {p.pitch_deg:.3f}  roll {p.roll_deg:.3f} deg")
    lines = [
        f"MASTAIM COMMAND SHEET  ({sheet.schema_id})",
        f"station      : {sheet.station or '-'}",
        f"rover        : {sheet.rover.name}  sha256 {str(sheet.rover.sha256)[:12]}",
        f"software     : {sheet.software.name} {sheet.software.version}"
        f"  {str(sheet.software.git_commit or '')[:12]}",
        f"created (UTC): {sheet.created_utc}",
        f"rover pose   : {pose}",
    ]
    if p is not None:
        lines.append(f"pose source  : {p.source}")
    lines += [f"mast before  : yaw {sheet.current_mast_deg.yaw_deg:.3f} deg, "
              f"pitch {sheet.current_mast_deg.pitch_deg:.3f} deg", ""]
    warning = unchecked_warning(sheet)
    if warning:
        lines += _wrap_field("WARNING      : ", warning) + [""]
    head = (f"{'target':<14}{'flow':<14}{'yaw_deg':>10}{'pitch_deg':>11}{'range_m':>9}  {'windows':<22}"
            f"{'3sig_deg':>9}{'margin_u_px':>13}{'margin_v_px':>13}  {'checked':<28}flag")
    lines += [f"COMMANDS ({len(sheet.commands)})", head]
    for c in sheet.commands:
        m = c.aiming_error
        flags = (["3SIGMA-OUT"] if m.flagged else []) + (["UNCHECKED"] if c.unchecked else [])
        checked = f"UNCHECKED: {','.join(c.unchecked)}" if c.unchecked else "all"
        lines.append(
            f"{c.target_id:<14}{c.flow:<14}{c.mast.yaw_deg:>10.4f}{c.mast.pitch_deg:>11.4f}"
            f"{c.range_m:>9.3f}  {','.join(map(str, c.mscam.roi_windows)):<22}"
            f"{m.three_sigma_deg:>9.3f}{m.margin_px[0]:>13.1f}{m.margin_px[1]:>13.1f}  {checked:<28}"
            f"{' '.join(flags) or 'ok'}")
    if not sheet.commands:
        lines.append("  (none: every target was refused)" if sheet.refused else "  (none: there were no targets)")
    for c in sheet.commands:
        t, ms, e, sv = c.target, c.mscam, c.aiming_error, c.solver
        b = ms.block
        slack = [mg - s3 for mg, s3 in zip(e.margin_px, e.three_sigma_px)]
        checks = ", ".join(f"{k} {v}" for k, v in c.checks.model_dump(exclude_unset=True).items() if k != "visibility_note")
        lines += ["", f"{c.target_id}  ({c.flow}, picked by {t.picked_by})"
                  + ("  UNCHECKED" if c.unchecked else "") + (f"  - {t.note}" if t.note else "")]
        if c.unchecked:
            lines += _wrap_field("  UNCHECKED     : ", f"{', '.join(c.unchecked)}: not run (no station terrain); "
                                 "no check has passed them")
        lines += [
            f"  mast (uplink) : yaw {c.mast.yaw_deg:.6f} deg   pitch {c.mast.pitch_deg:.6f} deg",
            f"  target site   : {_xyz(t.site_ned_m, 'NED')} m",
            f"  target rover  : {_xyz(t.rover_m)} m   sigma {t.sigma_m:.3f} m",
            f"  range         : {c.range_m:.3f} m (allowed {c.allowed_range_m[0]:g} - {c.allowed_range_m[1]:g} m)",
            f"  aim px        : u {ms.aim_px[0]:.2f}  v {ms.aim_px[1]:.2f}   predicted target px: "
            f"u {ms.predicted_target_px[0]:.2f}  v {ms.predicted_target_px[1]:.2f}",
            f"  ROI windows   : {','.join(map(str, ms.roi_windows))}  ({b.rows}x{b.cols} from window "
            f"{b.top_left_window}; u {b.edges_px[0]:g}..{b.edges_px[1]:g}, v {b.edges_px[2]:g}..{b.edges_px[3]:g} px)",
            f"  bands         : {', '.join(f'{x:g}' for x in ms.bands_nm) + ' nm' if ms.bands_nm else 'all (none chosen)'}",
            f"  aiming 3-sigma: {e.three_sigma_deg:.3f} deg = u {e.three_sigma_px[0]:.1f}  v {e.three_sigma_px[1]:.1f} px"
            + (f"  (fitted survey covariance u {e.survey_sigma_px[0]:.1f}  v {e.survey_sigma_px[1]:.1f} px, control "
               f"{e.joint_sigma_deg:g} deg, target {e.target_sigma_m:.3f} m 1-sigma)"
               if e.error_model == "calibrated_covariance" and e.survey_sigma_px else
               f"  (joint {e.joint_sigma_deg:g} deg, target {e.target_sigma_m:.3f} m 1-sigma)"),
            f"  margin        : u {e.margin_px[0]:.1f}  v {e.margin_px[1]:.1f} px to the block edge ({e.margin_deg:.3f} deg);"
            f" left after 3-sigma u {slack[0]:.1f}  v {slack[1]:.1f} px -> {'FLAGGED' if e.flagged else 'inside'}",
            f"  solver        : {sv.method}, {sv.iterations} iterations, residual {sv.residual_px:.2e} px"
            + (f"; other solutions {', '.join(f'({a:.2f}, {b_:.2f})' for a, b_ in sv.alternatives_deg)} deg"
               if sv.alternatives_deg else ""),
            *_wrap_field("  checks        : ", checks + (f" ({c.checks.visibility_note})"
                                                     if c.checks.visibility_note else "")),
        ]
        if c.advice:
            lines += _wrap_field("  advice        : ", c.advice)
    if sheet.refused:
        lines += ["", f"REFUSED ({len(sheet.refused)}, no command)"]
        w = max(len(r.target_id) for r in sheet.refused)
        for r in sheet.refused:
            lines += _wrap_field(f"  {r.target_id:<{w}}  ", f"[{r.check}] {r.reason}")
            if r.advice:
                lines += _wrap_field(f"  {'':<{w}}  ", f"advice: {r.advice}")
    w = max([len("role")] + [len(i.role) for i in sheet.inputs])
    lines += ["", "INPUTS", f"  {'role':<{w}}  {'sha256':<12}  path"]
    for i in sheet.inputs:
        lines.append(f"  {i.role:<{w}}  {i.sha256[:12]:<12}  {i.path}")
    return "\n".join(lines) + "\n"
