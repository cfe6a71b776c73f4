"""Command sheets: schema validity, atomic writing, rendering."""

import json

import pytest
import yaml

from pipeline.errors import BadInput, MastaimError
from pipeline.inputs.settings import Settings
from pipeline.inputs.targets import Target
from pipeline.products.sheet import build_sheet, load_sheet, render_text, validate_sheet, write_sheet
from stages.aim.plan import plan_targets


def _dicts(cmds, refused):
    """Commands and refusals as their sheet entries."""
    return [c.model_dump(mode="json") for c in cmds], [r.model_dump(mode="json") for r in refused]


@pytest.fixture
def sheet(model):
    ts = [Target(id="a", rover_m=(-0.3, 0.5, 3.0), range_m=(1.5, 6.0)),
          Target(id="far", rover_m=(-0.3, 0.5, 14.0), range_m=(1.5, 6.0))]
    cmds, refused = _dicts(*plan_targets(model, ts, None, Settings()))
    return build_sheet(station=None, rover=model, inputs=[{"role": "rover", "path": str(model.path), "sha256": model.sha256}],
                       settings=Settings(), rover_pose=None, current_mast_deg=(0, 0),
                       commands=cmds, refused=refused).to_json_dict()  # as its file holds it: edited by the tests


def test_sheet_validates_and_has_the_contract_fields(sheet):
    validate_sheet(sheet)
    c = sheet["commands"][0]
    assert c["flow"] == "same_station"
    assert set(c["mast"]) == {"yaw_deg", "pitch_deg"}
    assert c["mscam"]["roi_windows"] == [27, 28, 29, 35, 36, 37]
    assert c["solver"]["residual_px"] < 1e-3
    assert sheet["refused"][0]["target_id"] == "far" and sheet["refused"][0]["check"] == "science_range"


def test_schema_rejects_a_broken_sheet(sheet):
    del sheet["commands"][0]["mast"]["yaw_deg"]
    with pytest.raises(MastaimError, match="schema"):
        validate_sheet(sheet)


def test_schema_check_of_a_changed_sheet_is_never_a_remembered_one(sheet):
    """The check is remembered by content: the same sheet again passes; changed in place (an integer count
    made a float, then a yaw made a string) it is checked again and fails."""
    from pipeline.products.sheet import schema_errors

    assert schema_errors(sheet) == [] and schema_errors(json.loads(json.dumps(sheet))) == []
    sheet["commands"][0]["mast"]["yaw_deg"] = "12"
    assert any("yaw_deg" in e for e in schema_errors(sheet))
    sheet["commands"][0]["mast"]["yaw_deg"] = 12.0
    assert schema_errors(sheet) == []
    sheet["commands"][0]["mscam"]["roi_windows"][0] = 27.5
    assert any("roi_windows" in e for e in schema_errors(sheet))


def test_write_is_atomic_and_validates_first(sheet, tmp_path):
    path = tmp_path / "sheet.json"
    write_sheet(sheet, path)
    before = path.read_bytes()
    assert load_sheet(path).commands[0].target_id == "a"
    broken = json.loads(before)
    broken["commands"][0]["mast"]["yaw_deg"] = float("nan")
    with pytest.raises(MastaimError):
        write_sheet(broken, path)
    assert path.read_bytes() == before  # the earlier sheet is intact
    assert not [p for p in tmp_path.iterdir() if p.name.endswith(".tmp")]


def test_load_rejects_non_sheets(tmp_path):
    p = tmp_path / "x.json"
    p.write_text('{"schema": "other"}')
    with pytest.raises(BadInput, match=str(p)):
        load_sheet(p)


def test_rendering_lists_commands_and_refusals(sheet):
    text = render_text(sheet)
    assert "MASTAIM COMMAND SHEET" in text and "27,28,29,35,36,37" in text and "REFUSED" in text


# ---------------------------------------------------------------- schema mutations
@pytest.fixture
def full_sheet(model):
    """Two commands and a refusal, targets in site coordinates with a telemetry pose."""
    from pipeline.inputs.targets import RoverPose

    pose = RoverPose(position_ned_m=(10.0, -2.0, 0.1), heading_deg=30.0, pitch_deg=1.5, roll_deg=-1.0)
    T = pose.T_site_rover()
    from pipeline.geometry.frames import transform_points

    ts = [Target(id=i, site_ned_m=tuple(transform_points(T, p)), range_m=(1.5, 8.0))
          for i, p in (("a", [-0.3, 0.5, 3.0]), ("b", [-0.3, -1.0, 5.0]), ("far", [-0.3, 0.5, 14.0]))]
    cmds, refused = _dicts(*plan_targets(model, ts, T, Settings()))
    pose_d = {"position_ned_m": list(pose.position_ned_m), "heading_deg": 30.0, "pitch_deg": 1.5, "roll_deg": -1.0,
              "source": "telemetry"}
    s = build_sheet(station="X", rover=model, inputs=[{"role": "rover", "path": str(model.path), "sha256": model.sha256}],
                    settings=Settings(), rover_pose=pose_d, current_mast_deg=(0, 0), commands=cmds, refused=refused)
    assert len(s.commands) == 2 and len(s.refused) == 1
    return s.to_json_dict()


def _set(sheet, path, value):
    d = sheet
    for k in path[:-1]:
        d = d[k]
    d[path[-1]] = value


MUTATIONS = {
    "yaw NaN": lambda s: _set(s, ["commands", 0, "mast", "yaw_deg"], float("nan")),
    "yaw inf": lambda s: _set(s, ["commands", 0, "mast", "yaw_deg"], float("inf")),
    "yaw 1e6": lambda s: _set(s, ["commands", 0, "mast", "yaw_deg"], 1e6),
    "pitch 400": lambda s: _set(s, ["commands", 0, "mast", "pitch_deg"], 400.0),
    "window 65537": lambda s: _set(s, ["commands", 0, "mscam", "roi_windows", 0], 65537),
    "top-left window 0": lambda s: _set(s, ["commands", 0, "mscam", "block", "top_left_window"], 0),
    "aim_px outside any image": lambda s: _set(s, ["commands", 0, "mscam", "aim_px"], [65600.0, 1023.5]),
    "predicted px negative": lambda s: _set(s, ["commands", 0, "mscam", "predicted_target_px"], [-3.0, 10.0]),
    "range NaN": lambda s: _set(s, ["commands", 0, "range_m"], float("nan")),
    "duplicate target_id": lambda s: _set(s, ["commands", 1, "target_id"], "a"),
    "refusal repeats a command's id": lambda s: _set(s, ["refused", 0, "target_id"], "b"),
    "inverted allowed_range_m": lambda s: _set(s, ["commands", 0, "allowed_range_m"], [8.0, 1.5]),
    "NaN in the pose": lambda s: _set(s, ["rover_pose", "position_ned_m", 1], float("nan")),
    "NaN heading": lambda s: _set(s, ["rover_pose", "heading_deg"], float("nan")),
    "pose without source": lambda s: s["rover_pose"].pop("source"),
    "flagged with positive margin": lambda s: _set(s, ["commands", 0, "aiming_error", "flagged"], True),
    "free-text refusal check": lambda s: _set(s, ["refused", 0, "check"], "it looked too far"),
    "current mast NaN": lambda s: _set(s, ["current_mast_deg", "pitch_deg"], float("nan")),
    "sigma inf": lambda s: _set(s, ["commands", 0, "target", "sigma_m"], float("inf")),
    "residual NaN": lambda s: _set(s, ["commands", 0, "solver", "residual_px"], float("nan")),
    "unknown key": lambda s: _set(s, ["commands", 0, "mast"], {**s["commands"][0]["mast"], "roll_deg": 0.0}),
}


def test_unmutated_sheet_passes_schema_rules_and_rover(full_sheet, model):
    validate_sheet(full_sheet, model)


@pytest.mark.parametrize("name", list(MUTATIONS))
def test_schema_mutation_is_rejected(full_sheet, model, tmp_path, name):
    import copy

    s = copy.deepcopy(full_sheet)
    MUTATIONS[name](s)
    with pytest.raises(MastaimError, match="command sheet fails"):
        validate_sheet(s)
    with pytest.raises(MastaimError):
        write_sheet(s, tmp_path / "s.json", model)
    assert not (tmp_path / "s.json").exists()
    # and a file carrying it is bad input when read back
    p = tmp_path / "in.json"
    p.write_text(json.dumps(s))
    with pytest.raises(BadInput, match=str(p)):
        load_sheet(p)


def test_rover_checks_before_writing(full_sheet, model, write_rover, tmp_path):
    """Joint limits and image size come from the rover, not the schema."""
    import copy

    s = copy.deepcopy(full_sheet)
    s["commands"][0]["mast"]["yaw_deg"] = 178.0  # inside the schema's bounds, outside the +-175 deg limits
    validate_sheet(s)
    with pytest.raises(MastaimError, match="outside the joint limits"):
        validate_sheet(s, model)
    s = copy.deepcopy(full_sheet)
    s["commands"][0]["mast"]["pitch_deg"] = 95.0  # a joint angle to the schema, beyond this rover's tilt limits
    validate_sheet(s)
    with pytest.raises(MastaimError, match=r"pitch 95.0 deg is outside the joint limits"):
        validate_sheet(s, model)
    with pytest.raises(MastaimError, match="joint limits"):
        write_sheet(s, tmp_path / "s.json")  # the rover the sheet names is loaded and checked
    assert not (tmp_path / "s.json").exists()

    def small(c):
        c["cameras"]["mscam"].update(width_px=1024, height_px=1024, cx_px=511.5, cy_px=511.5)

    small_model = __import__("pipeline.rover.model", fromlist=["RoverModel"]).RoverModel.load(write_rover(edit=small))
    cmds, refused = _dicts(*plan_targets(small_model, [Target(id="a", rover_m=(-0.3, 0.5, 3.0), range_m=(1.5, 6.0))], None, Settings()))
    s2 = build_sheet(station=None, rover=small_model, inputs=[], settings=Settings(), rover_pose=None,
                     current_mast_deg=(0, 0), commands=cmds, refused=refused).to_json_dict()
    validate_sheet(s2, small_model)
    s2["commands"][0]["mscam"]["predicted_target_px"] = [1500.0, 500.0]  # outside this rover's 1024
    validate_sheet(s2)
    with pytest.raises(MastaimError, match="outside the 1024x1024 px MSCam image"):
        validate_sheet(s2, small_model)


def test_refusal_checks_cover_what_the_code_raises():
    """Every check name the planning code can refuse with is one the schema enumerates."""
    import re

    from pipeline.products.sheet import refusal_checks
    from tests.conftest import REPO

    names = set(refusal_checks())
    src = "\n".join(p.read_text() for p in (REPO / "stages").rglob("*.py"))
    raised = set(re.findall(r'TargetRefused\((?!"displacement")[^,]+,\s*"([a-z_]+)"', src))
    gates = set(re.findall(r'Gate\.check\("([a-z_0-9]+)"', src))
    disp = set(re.findall(r'TargetRefused\("displacement",\s*"([a-z_]+)"', src)) | gates
    assert raised and disp
    assert raised <= names, raised - names
    assert {f"displacement:{k}" for k in disp} <= names, {f"displacement:{k}" for k in disp} - names


def test_refusal_only_daily_run_still_has_its_sheet(mini_runs, tmp_path):
    """Every target of a day refused: the daily run returns a valid sheet with no commands and every refusal."""
    import shutil

    from pipeline.app.day import make_request, run_day

    ws = tmp_path / "ws"
    from tests.conftest import MINI_SETTINGS

    shutil.copytree(mini_runs["root"] / "A", ws)  # the terrain stages stay fresh: only picking and planning rerun
    far = next(t for t in mini_runs["A"].sheet.refused if t.check == "science_range")
    site = next(t for t in yaml.safe_load((mini_runs["build"] / "A" / "targets.yaml").read_text())["targets"]
                if t["id"] == far.target_id)["site_ned_m"]
    tf = tmp_path / "targets.yaml"
    tf.write_text(yaml.safe_dump({"targets": [{"id": "too_far", "site_ned_m": site, "range_m": [1.5, 2.5]},
                                              {"id": "off_dem", "site_ned_m": [40.0, 40.0, 0.0], "range_m": [1.5, 60.0]}]}))
    res = run_day(make_request(mini_runs["build"] / "A", targets=tf, settings_file=MINI_SETTINGS), ws)
    sheet = res.sheet
    assert [s["status"] for s in res.run_log["stages"]][:3] == ["fresh"] * 3
    assert sheet is not None and sheet.commands == []
    assert {r.target_id: r.check for r in sheet.refused} == {"too_far": "science_range", "off_dem": "pick"}
    assert sheet.rover_pose.source == "telemetry"
    write_sheet(sheet, ws / "sheet.json")
    assert load_sheet(ws / "sheet.json").refused[0].advice


def test_rendering_shows_everything_a_reviewer_checks(full_sheet):
    s = full_sheet
    s["refused"][0]["advice"] = "cross-station flow: drive to site N 1.00 E 2.00 (7.3 m), heading 50 deg"
    s["inputs"].append({"role": "station:navcam/000_left.png", "path": "/x/000_left.png", "sha256": "ab" * 32})
    text = render_text(s)
    c = s["commands"][0]
    e = c["aiming_error"]
    assert "drive to site N 1.00 E 2.00" in text  # the cross-station drive advice
    assert f"u {c['mscam']['aim_px'][0]:.2f}" in text and "predicted target px" in text
    assert "joint_limits passed" in text and "visibility not_checked" in text
    assert "480, 525, 650" in text and " nm" in text
    assert "heading 30.000" in text and "pose source  : telemetry" in text
    assert f"margin        : u {e['margin_px'][0]:.1f}  v {e['margin_px'][1]:.1f} px" in text
    rows = text[text.index("INPUTS"):].splitlines()[1:]
    cols = {ln.index(sha) for ln, sha in zip(rows[1:], [i["sha256"][:12] for i in s["inputs"]])}
    assert len(rows) == len(s["inputs"]) + 1 and len(cols) == 1 and rows[0].index("sha256") in cols


def test_rules_at_their_exact_bounds(full_sheet, model):
    """Each rule's boundary value is on the side the rule says (found by breaking the rules one token at a time)."""
    import copy

    def with_(edit):
        s = copy.deepcopy(full_sheet)
        edit(s["commands"][0])
        return s

    c0 = full_sheet["commands"][0]
    r = c0["range_m"]
    validate_sheet(with_(lambda c: c.update(allowed_range_m=[r, 8.0])), model)  # the range at the allowed minimum
    with pytest.raises(MastaimError, match="is not ordered"):
        validate_sheet(with_(lambda c: c.update(allowed_range_m=[r, r])), model)  # min < max, strictly
    validate_sheet(with_(lambda c: c["mast"].update(yaw_deg=175.0)), model)  # exactly the joint limit
    validate_sheet(with_(lambda c: c["mscam"].update(roi_windows=c["mscam"]["roi_windows"][:-1] + [64])), model)


def test_flagged_exactly_when_no_margin_is_left(full_sheet, model):
    """A margin equal to the 3-sigma extent leaves nothing: flagged; a hair more: not flagged."""
    import copy

    s = copy.deepcopy(full_sheet)
    e = s["commands"][0]["aiming_error"]
    e["margin_px"] = [e["three_sigma_px"][0], e["three_sigma_px"][1] + 50.0]
    s["commands"][0]["checks"].pop("block_3sigma", None)
    e["flagged"] = True
    validate_sheet(s, model)
    e["flagged"] = False
    with pytest.raises(MastaimError, match="flagged exactly when one is not positive"):
        validate_sheet(s, model)
    e["margin_px"][0] += 0.01
    validate_sheet(s, model)


def test_image_size_rules_of_a_camera_wider_than_tall(write_rover):
    """A 2048 x 1536 px MSCam (8 x 6 windows of 256 px): u is judged against the width, v against the height,
    the windows against its 48."""
    from pipeline.rover.model import RoverModel

    def wide(c):
        c["cameras"]["mscam"].update(width_px=2048, height_px=1536, cx_px=1023.5, cy_px=767.5)

    m = RoverModel.load(write_rover(edit=wide))
    assert m.mscam.grid.n_windows == 48
    cmds, refused = _dicts(*plan_targets(m, [Target(id="a", rover_m=(-0.3, 0.5, 3.0), range_m=(1.5, 6.0))], None, Settings()))
    s = build_sheet(station=None, rover=m, inputs=[], settings=Settings(), rover_pose=None, current_mast_deg=(0, 0),
                    commands=cmds, refused=refused).to_json_dict()
    validate_sheet(s, m)
    mc = s["commands"][0]["mscam"]
    mc["predicted_target_px"] = [1800.0, 1535.0]  # u beyond the height, v inside it: inside
    validate_sheet(s, m)
    mc["predicted_target_px"] = [1535.0, 1600.0]  # v beyond the height (inside the width): outside
    with pytest.raises(MastaimError, match=r"predicted_target_px: \[1535.0, 1600.0\] is outside the 2048x1536 px"):
        validate_sheet(s, m)
    mc["predicted_target_px"] = [1000.0, 700.0]
    mc["block"]["edges_px"] = [1535.5, 2047.5, 1023.5, 1535.5]  # the bottom-right corner, exactly
    validate_sheet(s, m)
    mc["block"]["edges_px"] = [1535.5, 2047.5, 1023.5, 1791.5]
    with pytest.raises(MastaimError, match="leaves the 2048x1536 px image"):
        validate_sheet(s, m)
    mc["block"]["edges_px"] = [1535.5, 2047.5, 1023.5, 1535.5]
    mc["roi_windows"] = mc["roi_windows"][:-1] + [49]
    with pytest.raises(MastaimError, match=r"\[49\] beyond the 48 windows"):
        validate_sheet(s, m)


def test_day_without_targets_has_terrain_report_and_an_empty_sheet(mini_build, mini_runs, tmp_path):
    """A station archive with no targets.yaml: the day is valid (terrain, report, a sheet with nothing in it)."""
    import shutil

    from pipeline.app.day import make_request, run_day
    from tests.conftest import MINI_SETTINGS

    st = tmp_path / "A"
    shutil.copytree(mini_build / "A", st)
    (st / "targets.yaml").unlink()
    ws = tmp_path / "ws"
    shutil.copytree(mini_runs["root"] / "A", ws)
    res = run_day(make_request(st, settings_file=MINI_SETTINGS), ws)
    assert res.sheet.commands == [] and res.sheet.refused == []
    assert [s["stage"] for s in res.run_log["stages"]][-2:] == ["sheet", "report"]
    assert (ws / "stages" / "dem" / "dem.tif").is_file()
    assert load_sheet(res.sheet_path).commands == []
    assert "(none: there were no targets)" in res.sheet_path.with_suffix(".txt").read_text()
    assert "None: there were no targets." in (ws / "stages" / "report" / "report.md").read_text()


def _bounded_fields(node, path=()):
    """(path, bounds) of every bounded number, string and array of the schema."""
    if isinstance(node, dict):
        b = {k: node[k] for k in ("minimum", "maximum", "exclusiveMinimum", "maxLength", "maxItems") if k in node}
        if node.get("minItems") == node.get("maxItems") is not None:  # a fixed-size vector
            b.pop("maxItems")
        if b:
            yield "/".join(path), b
        for k, v in node.items():
            yield from _bounded_fields(v, (*path, k))
    elif isinstance(node, list):
        for i, v in enumerate(node):
            yield from _bounded_fields(v, (*path, str(i)))


def test_every_bounded_field_of_the_schema_agrees_with_its_input_bound():
    """Input that passes validation makes a sheet that passes the schema: each bounded field of the schema has
    the range of the input type it comes from (pipeline/inputs/physical.py), or is computed and refused by a
    check beyond its bound (the 3-sigma) or bounded by construction (a margin inside the image)."""
    from pipeline.inputs import physical as ph
    from pipeline.products.sheet import schema

    b = ph.bounds_of
    img = b(ph.ImagePx)[1]
    site = b(ph.SiteM)[1] + b(ph.TargetRoverM)[1]  # a pose plus a rover-frame offset
    cmd, ae = "$defs/command/properties", "$defs/command/properties/aiming_error/properties"
    pose = "properties/rover_pose/oneOf/1/properties"
    from_input = {
        "$defs/site_m": (-site, site), "$defs/rover_m": b(ph.TargetRoverM), "$defs/yaw_deg": b(ph.AngleDeg),
        "$defs/pitch_deg": b(ph.AngleDeg), "$defs/pixel": (-0.5, img - 0.5), "$defs/window": b(ph.WindowNumber),
        f"{cmd}/target/properties/sigma_m": b(ph.SigmaM), f"{cmd}/range_m": (None, b(ph.RangeM)[1]),
        f"{cmd}/allowed_range_m/items": b(ph.RangeM),
        f"{cmd}/mscam/properties/block/properties/rows": b(ph.Windows),
        f"{cmd}/mscam/properties/block/properties/cols": b(ph.Windows),
        f"{cmd}/mscam/properties/bands_nm/oneOf/0/items": b(ph.WavelengthNm),
        f"{cmd}/solver/properties/iterations": (0, b(ph.Iterations)[1]),
        f"{cmd}/solver/properties/residual_px": (0, b(ph.SolverTolPx)[1]),
        f"{ae}/margin_px/items": (0, img), f"{ae}/joint_sigma_deg": b(ph.JointSigmaDeg),
        f"{ae}/target_sigma_m": b(ph.SigmaM), "$defs/suggested_pose/properties/heading_deg": b(ph.AngleDeg),
        "$defs/suggested_pose/properties/range_m": (None, b(ph.RangeM)[1]),
        f"{pose}/heading_deg": b(ph.AngleDeg), f"{pose}/pitch_deg": b(ph.TiltDeg), f"{pose}/roll_deg": b(ph.TiltDeg),
    }
    lengths = {"$defs/text": ph.TEXT_MAX_CHARS,
               f"{cmd}/mscam/properties/roi_windows": b(ph.Windows)[1] ** 2,
               f"{cmd}/mscam/properties/bands_nm/oneOf/0": 64}
    at_least = {"$defs/target_id": 64, "properties/station/oneOf/0": 64,  # ids: at most 64 characters
                f"{pose}/source": 4096 + len("rover_pose of ")}  # a path: at most 4096
    computed = {f"{ae}/three_sigma_deg", f"{ae}/three_sigma_px/items", f"{ae}/survey_sigma_px/oneOf/0/items",
                f"{ae}/margin_deg", "$defs/refusal/properties/reason", "$defs/suggested_pose/properties/drive_m",
                "$defs/suggested_pose/properties/slope_deg", "$defs/suggested_pose/properties/roughness_m",
                f"{cmd}/solver/properties/alternatives_deg", "properties/software/properties/version",
                f"{cmd}/unchecked"}
    seen = set()
    for path, bounds in _bounded_fields(schema()):
        seen.add(path)
        if path in from_input:
            lo, hi = from_input[path]
            assert bounds.get("maximum") == hi, (path, bounds, hi)
            assert lo is None or bounds.get("minimum") == lo, (path, bounds, lo)
        elif path in lengths:
            assert bounds.get("maxLength", bounds.get("maxItems")) == lengths[path], (path, bounds)
        elif path in at_least:
            assert bounds["maxLength"] >= at_least[path], (path, bounds)
        else:
            assert path in computed, f"bounded field {path} {bounds} is mapped to no input bound"
    assert not (set(from_input) | set(lengths) | set(at_least) | computed) - seen
    # the inputs that feed those fields take the same types: settings, the rover config's cameras and calibration
    from typing import Annotated

    from pydantic import TypeAdapter, ValidationError

    from pipeline.inputs.settings import ErrorModel, PickSettings, SolverSettings
    from pipeline.inputs.targets import Target
    from pipeline.rover.config import CalibrationSpec, CameraSpec

    fields = [(ErrorModel, "joint_sigma_deg", ph.JointSigmaDeg), (ErrorModel, "control_sigma_deg", ph.JointSigmaDeg),
              (CalibrationSpec, "control_sigma_deg", ph.JointSigmaDeg), (ErrorModel, "target_sigma_m", ph.SigmaM),
              (SolverSettings, "tol_px", ph.SolverTolPx), (SolverSettings, "max_iter", ph.Iterations),
              (PickSettings, "given_sigma_m", ph.SigmaM), (PickSettings, "max_sigma_z_m", ph.SigmaM)]
    def adapter(model_cls, name):
        f = model_cls.model_fields[name]
        return TypeAdapter(Annotated.__class_getitem__((f.annotation, *f.metadata)) if f.metadata else f.annotation)

    for model_cls, name, kind in fields:
        ta, hi = adapter(model_cls, name), b(kind)[1]
        ta.validate_python(hi)
        with pytest.raises(ValidationError):
            ta.validate_python(hi + 1)
    for model_cls in (Target, CameraSpec):
        ta = adapter(model_cls, "bands_nm")
        for bad in ([500.0, 500.0], [400.0 + i for i in range(65)], [5.0]):
            with pytest.raises(ValidationError):
                ta.validate_python(bad)


def test_a_command_no_terrain_check_passed_says_unchecked_everywhere(mini_build, tmp_path):
    """aim --station plans without terrain: the JSON lists pick and visibility under unchecked for every command, the
    text table, its detail blocks and the CLI table say UNCHECKED; a sheet that hides it fails its rules/schema."""
    import copy

    from typer.testing import CliRunner

    from pipeline.app.cli import app
    from pipeline.products.sheet import rule_errors, schema_errors, unchecked_warning

    out = tmp_path / "A.json"
    r = CliRunner().invoke(app, ["aim", "--station", str(mini_build / "A"), "--out", str(out)])
    assert r.exit_code == 3, r.output  # rock_nav (navcam) and soil_far refused
    sheet = load_sheet(out)
    assert {c.target_id for c in sheet.commands} >= {"soil_hidden"}
    assert all(c.unchecked == ["pick", "visibility"] for c in sheet.commands)
    txt = out.with_suffix(".txt").read_text()
    rows = [ln for ln in txt.splitlines() if ln.split()[:1] in ([c.target_id] for c in sheet.commands)]
    table = [ln for ln in rows if "same_station" in ln and "(" not in ln]
    assert len(table) == len(sheet.commands) and all("UNCHECKED: pick,visibility" in ln for ln in table)
    assert sum("UNCHECKED" in ln and "picked by" in ln for ln in rows) == len(sheet.commands)
    assert txt.count("WARNING") == 1 and "soil_hidden (pick+visibility)" in unchecked_warning(sheet)
    cli_rows = [ln for ln in r.stdout.splitlines() if "soil_hidden" in ln]
    assert cli_rows and "UNCHECKED pick,visibility" in cli_rows[0]
    hidden = copy.deepcopy(sheet.to_json_dict())
    hidden["commands"][0]["unchecked"] = []
    assert any("unchecked" in e for e in rule_errors(hidden))
    del hidden["commands"][0]["unchecked"]
    assert any("'unchecked' is a required property" in e for e in schema_errors(hidden))


def test_aim_on_the_workspace_terrain_refuses_what_the_day_refuses(mini_runs):
    """aim with the station's workspace runs the day's pick and visibility checks: the same commands (to the bit),
    the same refusals (soil_hidden occluded), nothing unchecked."""
    from pipeline.app.adhoc import AimRequest, aim_sheet
    from pipeline.products.sheet import unchecked_warning

    day = mini_runs["A"].sheet
    s = aim_sheet(AimRequest(workspace=mini_runs["root"] / "A"))
    validate_sheet(s)
    assert [(r.target_id, r.check) for r in s.refused] == [(r.target_id, r.check) for r in day.refused]
    assert ("soil_hidden", "visibility") in [(r.target_id, r.check) for r in s.refused]
    assert [(c.target_id, c.mast, c.unchecked) for c in s.commands] == [(c.target_id, c.mast, []) for c in day.commands]
    assert unchecked_warning(s) is None and unchecked_warning(day) is None
    with pytest.raises(BadInput, match="--pose-ned/--hpr"):
        aim_sheet(AimRequest(workspace=mini_runs["root"] / "A", pose_ned=(0, 0, 0), hpr=(0, 0, 0)))
    with pytest.raises(BadInput, match="--station"):
        aim_sheet(AimRequest(workspace=mini_runs["root"] / "A", station=mini_runs["build"] / "B"))


def test_a_sheet_from_before_the_unchecked_list_reads_with_it_derived(sheet, tmp_path):
    """Sheets written before commands listed ``unchecked`` (archives a replay or a hand-off reads) still load;
    one planned without terrain reads as unchecked, never as checked."""
    old = json.loads(json.dumps(sheet))
    for c in old["commands"]:
        del c["unchecked"]
    p = tmp_path / "old.json"
    p.write_text(json.dumps(old))
    assert [c.unchecked for c in load_sheet(p).commands] == [["pick", "visibility"]] * len(old["commands"])
    old["commands"][0]["checks"]["visibility"] = "passed"
    p.write_text(json.dumps(old))
    assert load_sheet(p).commands[0].unchecked == []
