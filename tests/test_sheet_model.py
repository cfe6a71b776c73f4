"""The typed sheet (pipeline/products/sheet_model.py) against its published JSON Schema, its JSON as written,
the one loader of the rover a sheet names, and the aim camera's frame taken from the config."""

import copy
import json
import typing

import numpy as np
import pytest
from pydantic import BaseModel, ValidationError

from pipeline.errors import BadInput
from pipeline.products.sheet import (
    load_sheet,
    schema,
    schema_errors,
    sheet_rover,
    write_sheet,
)
from pipeline.products.sheet_model import Sheet, SheetPart


def _resolve(node: dict) -> dict:
    while "$ref" in node:
        node = schema()["$defs"][node["$ref"].split("/")[-1]]
    return node


def _object_of(node: dict) -> dict | None:
    """The object schema a property holds (through $ref and a oneOf with null), or None."""
    node = _resolve(node)
    if node.get("type") == "object" and "properties" in node:
        return node
    for alt in node.get("oneOf", []):
        o = _object_of(alt)
        if o is not None:
            return o
    return None


def _items(node: dict) -> dict | None:
    node = _resolve(node)
    return _resolve(node["items"]) if node.get("type") == "array" and isinstance(node.get("items"), dict) else None


def _model_of(annotation):
    """The SheetPart class a field holds (itself, Optional, or a list of it), or None."""
    if isinstance(annotation, type) and issubclass(annotation, BaseModel):
        return annotation
    for a in typing.get_args(annotation):
        m = _model_of(a)
        if m is not None:
            return m
    return None


def _literals(annotation) -> set:
    if typing.get_origin(annotation) is typing.Literal:
        return set(typing.get_args(annotation))
    return set().union(*(_literals(a) for a in typing.get_args(annotation))) if typing.get_args(annotation) else set()


def _pairs(node: dict, model: type[SheetPart], at: str = ""):
    """(where, object schema, model) of the sheet and every object part inside it."""
    yield at or "/", node, model
    for name, f in model.model_fields.items():
        key = f.alias or name
        sub = _model_of(f.annotation)
        if sub is None or key not in node["properties"]:
            continue
        prop = node["properties"][key]
        o = _object_of(prop) or _object_of(_items(prop) or {})
        assert o is not None, f"{at}/{key}: the model holds {sub.__name__}, the schema no object"
        yield from _pairs(o, sub, f"{at}/{key}")


def test_every_part_has_the_schema_properties_required_as_the_schema_requires():
    """Each object of the schema and its model: the same keys, the same required ones, no unknown key allowed,
    and every enumeration (enum/const) the model's Literal values."""
    seen = []
    for at, node, model in _pairs(schema(), Sheet):
        seen.append(model.__name__)
        fields = {f.alias or n: f for n, f in model.model_fields.items()}
        assert set(fields) == set(node["properties"]), (at, set(fields) ^ set(node["properties"]))
        assert {k for k, f in fields.items() if f.is_required()} == set(node.get("required", [])), at
        assert node.get("additionalProperties") is False and model.model_config["extra"] == "forbid", at
        for key, prop in node["properties"].items():
            p = _resolve(prop)
            allowed = set(p["enum"]) if "enum" in p else {p["const"]} if "const" in p else None
            if allowed is None and _items(prop) is not None and "enum" in _items(prop):
                allowed = set(_items(prop)["enum"])
            if allowed is not None:
                assert _literals(fields[key].annotation) == allowed, (at, key)
    assert {"Sheet", "SheetCommand", "SheetRefusal", "SheetSuggestedPose", "SheetChecks", "SheetRoverPose",
            "SheetRover", "SheetInput", "SheetSettings", "SheetSoftware", "SheetBlock"} <= set(seen)


def test_a_written_sheet_is_the_model_dump_byte_for_byte(mini_runs):
    """The day's sheets (A; B with a hand-off and a displacement pose) load into the model and dump to the same
    JSON text, keys in the same order; the dump validates against the schema."""
    from pipeline.products.sheet import to_json

    for sid in ("A", "B"):
        p = mini_runs["root"] / sid / "sheet.json"
        s = load_sheet(p)
        assert isinstance(s, Sheet) and s.commands and s.station == sid
        assert to_json(s) == p.read_text()
        assert schema_errors(s.to_json_dict()) == []


def test_optional_keys_stay_absent_and_the_model_refuses_what_the_schema_refuses(mini_runs):
    raw = json.loads((mini_runs["root"] / "A" / "sheet.json").read_text())
    old = copy.deepcopy(raw)
    c = old["commands"][0]
    for k in ("advice",):
        c.pop(k)
    c["checks"].pop("block_3sigma")
    c["aiming_error"].pop("error_model")
    c["aiming_error"].pop("survey_sigma_px")
    c["solver"].pop("alternatives_deg")
    assert schema_errors(old) == []
    assert Sheet.model_validate(old).to_json_dict() == old  # left out again: nothing added
    bad = {
        "unknown key": lambda s: s["commands"][0]["mast"].update(roll_deg=0.0),
        "missing required": lambda s: s["commands"][0]["aiming_error"].pop("flagged"),
        "refusal check not enumerated": lambda s: s["refused"][0].update(check="too far, I think"),
        "flow not enumerated": lambda s: s["commands"][0].update(flow="sideways"),
        "null note of a check": lambda s: s["commands"][0]["checks"].update(visibility_note=None),
        "null block_3sigma": lambda s: s["commands"][0]["checks"].update(block_3sigma=None),
        "another schema": lambda s: s.update(schema="mastaim.command_sheet/2"),
        "a 2-vector of 3": lambda s: s["commands"][0]["mscam"].update(aim_px=[1.0, 2.0, 3.0]),
        "pose without source": lambda s: s["rover_pose"].pop("source"),
    }
    for name, edit in bad.items():
        s = copy.deepcopy(raw)
        edit(s)
        assert schema_errors(s), name
        with pytest.raises(ValidationError):
            Sheet.model_validate(s)


def test_a_legacy_command_gets_its_unchecked_list_in_the_model(mini_runs):
    raw = json.loads((mini_runs["root"] / "A" / "sheet.json").read_text())
    for c in raw["commands"]:
        del c["unchecked"]
    raw["commands"][0]["checks"]["visibility"] = "not_checked"
    s = Sheet.model_validate(raw)
    assert s.commands[0].unchecked == ["pick", "visibility"] and all(c.unchecked == [] for c in s.commands[1:])


def test_the_rover_a_sheet_names_is_checked_by_sha256(mini_runs, tmp_path):
    """One loader for spice, calibrate and write_sheet: the config the sheet records, gone or changed is exit 2
    naming the sheet and the field."""
    import shutil

    from pipeline.rover.model import RoverModel

    s = load_sheet(mini_runs["root"] / "A" / "sheet.json")
    assert sheet_rover(s).sha256 == s.rover.sha256 == RoverModel.load(s.rover.file).sha256
    cfg = tmp_path / "rover.yaml"
    shutil.copy(s.rover.file, cfg)
    moved = s.model_copy(update={"rover": s.rover.model_copy(update={"file": str(cfg)})})
    assert sheet_rover(moved, tmp_path / "sheet.json").sha256 == s.rover.sha256
    cfg.write_text(cfg.read_text() + "\n# edited\n")
    with pytest.raises(BadInput, match="changed since the sheet was planned") as e:
        sheet_rover(moved, tmp_path / "sheet.json")
    assert e.value.file == str(tmp_path / "sheet.json") and e.value.field == "rover.sha256"
    with pytest.raises(BadInput, match="changed since"):
        write_sheet(moved, tmp_path / "s.json")
    cfg.unlink()
    with pytest.raises(BadInput, match="is not there") as e:
        sheet_rover(moved, tmp_path / "sheet.json")
    assert e.value.field == "rover.file"


def test_spice_refuses_a_sheet_whose_rover_config_changed(mini_runs, tmp_path):
    import shutil

    from typer.testing import CliRunner

    from pipeline.app.cli import app

    raw = json.loads((mini_runs["root"] / "A" / "sheet.json").read_text())
    cfg = tmp_path / "rover.yaml"
    shutil.copy(raw["rover"]["file"], cfg)
    raw["rover"]["file"] = str(cfg)
    sp = tmp_path / "sheet.json"
    sp.write_text(json.dumps(raw))
    ok = CliRunner().invoke(app, ["spice", str(sp), "--out", str(tmp_path / "k")])
    assert ok.exit_code == 0, ok.output
    cfg.write_text(cfg.read_text() + "\n# edited\n")
    r = CliRunner().invoke(app, ["spice", str(sp), "--out", str(tmp_path / "k2")])
    assert r.exit_code == 2 and str(sp) in r.output and "rover.sha256" in r.output, r.output


def test_the_solver_follows_the_aim_camera_frame_of_the_config(write_rover):
    """The aim camera's optical frame renamed in the config: the same mast solution, the same Jacobians."""
    from pipeline.pointing.solve import aim_target, local_jacobians
    from pipeline.rover.model import RoverModel
    from tests.conftest import nominal_dict

    def renamed(c):
        c["frames"]["ms_optical"] = c["frames"].pop("mscam_optical")
        c["cameras"]["mscam"]["frame"] = "ms_optical"

    a = RoverModel.load(write_rover(nominal_dict(), name="a.yaml"))
    b = RoverModel.load(write_rover(nominal_dict(), edit=renamed, name="b.yaml"))
    assert b.mscam.frame == "ms_optical" and "mscam_optical" not in b.frame_names
    p = np.array([-0.3, 0.5, 3.0])
    sa, sb = aim_target(a, p, (1023.5, 1023.5)), aim_target(b, p, (1023.5, 1023.5))
    assert 0 < abs(sa.yaw_deg) and (sa.yaw_deg, sa.pitch_deg) == (sb.yaw_deg, sb.pitch_deg)
    for x, y in zip(local_jacobians(a, p, 5.0, -20.0), local_jacobians(b, p, 5.0, -20.0)):
        assert np.array_equal(x, y)


def test_the_model_keeps_the_key_order_the_sheet_was_written_in(model):
    """What the sheet stage wrote before the model (the aim stage's Command/Refusal dumps, ``unchecked`` last,
    the header in this order) is what the model dumps: the same JSON text."""
    from pipeline.inputs.settings import Settings
    from pipeline.inputs.targets import Target
    from pipeline.products.sheet import build_sheet
    from stages.aim.plan import plan_targets

    cmds, refused = plan_targets(model, [Target(id="a", rover_m=(-0.3, 0.5, 3.0), range_m=(1.5, 6.0)),
                                         Target(id="far", rover_m=(-0.3, 0.5, 14.0), range_m=(1.5, 6.0))], None, Settings())
    s = build_sheet(station="X", rover=model, inputs=[], settings=Settings(), rover_pose=None, current_mast_deg=(0, 0),
                    commands=cmds, refused=refused).to_json_dict()
    assert list(s) == ["schema", "software", "created_utc", "station", "rover", "inputs", "settings", "rover_pose",
                       "current_mast_deg", "commands", "refused"]
    assert list(s["software"]) == ["name", "version", "git_commit"] and list(s["rover"]) == ["name", "file", "sha256"]
    assert list(s["settings"]) == ["sha256", "values"] and list(s["current_mast_deg"]) == ["yaw_deg", "pitch_deg"]
    assert json.dumps(s["commands"]) == json.dumps([{**c.model_dump(mode="json"), "unchecked": ["pick", "visibility"]} for c in cmds])
    assert json.dumps(s["refused"]) == json.dumps([r.model_dump(mode="json") for r in refused]) and s["refused"]
    assert json.dumps(s["settings"]["values"]) == json.dumps(Settings().model_dump(mode="json"))


def test_the_pipeline_reads_the_sheet_by_attribute():
    """No module of pipeline/ or stages/ indexes a sheet as a dict, but the validators of the raw JSON (sheet.py)
    and the CLI's rendering of the JSON object it prints (render.py)."""
    import re

    from tests.conftest import REPO

    raw_json = {"pipeline/products/sheet.py", "pipeline/app/render.py"}
    hits = [f"{p.relative_to(REPO)}:{i}: {ln.strip()}" for d in ("pipeline", "stages") for p in sorted((REPO / d).rglob("*.py"))
            if str(p.relative_to(REPO)) not in raw_json
            for i, ln in enumerate(p.read_text().splitlines(), 1) if re.search(r"\bsheet(\[[\"']|\.get\([\"'])", ln)]
    assert not hits, hits
