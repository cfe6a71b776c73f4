"""The one strict loading path (pipeline/files/strict_io.py) and the physical ranges (pipeline/inputs/physical.py)."""

from __future__ import annotations

import hashlib
import os
import threading
import time
import typing

import pytest
from pydantic import BaseModel, ConfigDict, TypeAdapter, ValidationError

from pipeline.errors import BadInput
from pipeline.files.strict_io import MAX_BYTES, load_model, read_data
from pipeline.inputs import physical


class Cam(BaseModel):
    model_config = ConfigDict(extra="forbid")
    fx_px: physical.FocalPx
    width_px: physical.ImagePx
    axis: tuple[float, float, float] = (0.0, 0.0, 1.0)
    note: str | None = None


def _bad(path) -> str:
    with pytest.raises(BadInput) as e:
        read_data(path)
    return str(e.value)


def test_yaml_1_2_core_schema(tmp_path):
    p = tmp_path / "a.yaml"
    p.write_text("a: 1e30\nb: yes\nc: 009\nd: 012x\ne: 2024-01-01\nf: 10:30\ng: .inf\nh: ~\ni: True\nj: 0x10\nk: 7\n")
    v, _ = read_data(p)
    assert v == {"a": 1e30, "b": "yes", "c": "009", "d": "012x", "e": "2024-01-01", "f": "10:30", "g": float("inf"),
                 "h": None, "i": True, "j": 16, "k": 7}


@pytest.mark.parametrize("text,words", [
    ("a:\n  b: 1\n  b: 2\n", ["a.b", "duplicate key 'b'", "lines 2 and 3"]),
    ("cameras:\n  mscam: {fx_px: 1, fx_px: 2}\n", ["cameras.mscam.fx_px", "duplicate key"]),
    ("a: !!python/object/apply:os.system [ls]\n", ["not allowed"]),
    ("a: !!binary aGk=\n", ["not allowed"]),
    ("1: x\n", ["not a plain string"]),
    ("a: &x [*x]\n", ["recursive alias"]),
    ("a: [1,\n", ["not valid YAML", "line 2"]),
    ("a: " + "[" * 5000 + "]" * 5000 + "\n", ["nesting deeper"]),
    ("".join(f"{'  ' * i}k:\n" for i in range(100)), ["nesting deeper than 32"]),
])
def test_hostile_yaml_is_one_bad_input_line(tmp_path, text, words):
    p = tmp_path / "x.yaml"
    p.write_text(text)
    msg = _bad(p)
    assert str(p) in msg and all(w in msg for w in words) and "\n" not in msg and len(msg) < 400, msg


def test_an_alias_bomb_is_refused_at_once_and_briefly(tmp_path):
    lines = ["l0: &l0 [lol, lol, lol, lol, lol, lol, lol, lol, lol]"]
    lines += [f"l{i}: &l{i} [" + ", ".join([f"*l{i - 1}"] * 9) + "]" for i in range(1, 9)]
    p = tmp_path / "bomb.yaml"
    p.write_text("\n".join(lines + ["name: [" + ", ".join(["*l8"] * 9) + "]"]) + "\n")
    t0 = time.perf_counter()
    msg = _bad(p)
    assert time.perf_counter() - t0 < 1.0 and "aliases" in msg and len(msg) < 300, msg
    # a few aliases are fine, and merge keys override as YAML says
    q = tmp_path / "ok.yaml"
    q.write_text("base: &b {x: 1, y: 2}\nc: {<<: *b, y: 3}\nd: [*b, *b]\n")
    assert read_data(q)[0] == {"base": {"x": 1, "y": 2}, "c": {"x": 1, "y": 3}, "d": [{"x": 1, "y": 2}] * 2}


def test_devices_pipes_folders_and_big_files_are_refused_before_reading(tmp_path):
    os.symlink("/dev/zero", tmp_path / "zero.yaml")
    os.mkfifo(tmp_path / "fifo.yaml")
    (tmp_path / "dir.yaml").mkdir()
    (tmp_path / "big.yaml").write_bytes(b"#" * (MAX_BYTES + 1))
    (tmp_path / "ok.yaml").write_bytes(b"#" * (MAX_BYTES - 10) + b"\na: 1\n")
    out = {}
    worker = threading.Thread(target=lambda: out.update({n: _bad(tmp_path / n) for n in
                                                         ("zero.yaml", "fifo.yaml", "dir.yaml", "big.yaml", "none.yaml")}))
    worker.start()
    worker.join(5)
    assert not worker.is_alive(), "blocked on a device or a pipe"
    assert "character device" in out["zero.yaml"] and "a pipe" in out["fifo.yaml"] and "is a folder" in out["dir.yaml"]
    assert f"limit for this file is {MAX_BYTES} bytes" in out["big.yaml"] and "file not found" in out["none.yaml"]
    assert read_data(tmp_path / "ok.yaml")[0] == {"a": 1}


@pytest.mark.parametrize("text,words", [
    ('{"a": 1, "a": 2}', ["a: duplicate key"]),
    ('{"a": NaN}', ["NaN is not a JSON number"]),
    ('{"a": ' + "[" * 100 + "]" * 100 + "}", ["nesting deeper than 32"]),
    ('{"a": 1', ["not valid JSON", "line 1"]),
])
def test_hostile_json(tmp_path, text, words):
    p = tmp_path / "x.json"
    p.write_text(text)
    msg = _bad(p)
    assert str(p) in msg and all(w in msg for w in words), msg


@pytest.mark.parametrize("doc,words", [
    ("fx_px: true\nwidth_px: 512\n", ["fx_px", "valid number", "True"]),
    ("fx_px: '600'\nwidth_px: 512\n", ["fx_px", "valid number", "'600'"]),
    ("fx_px: 1e30\nwidth_px: 512\n", ["fx_px", "less than or equal to 1000000", "1e+30"]),
    ("fx_px: .nan\nwidth_px: 512\n", ["fx_px", "finite"]),
    ("fx_px: 600\nwidth_px: 512.0\n", ["width_px", "valid integer", "512.0"]),
    ("fx_px: 600\nwidth_px: 512\naxis: [0, 1]\n", ["axis", "too few values: 2 given"]),
    ("fx: 600\nwidth_px: 512\n", ["unknown key 'fx'", "did you mean 'fx_px'"]),
    ("fx_px: 600\nwidth_px: 512\nnote: " + "x" * 100000 + "\nfocal: 1\n", ["unknown key 'focal'"]),
    ("- 1\n- 2\n", ["expected a mapping", "got a list"]),
    ("", ["expected a mapping", "empty"]),
])
def test_strict_validation_names_file_field_value(tmp_path, doc, words):
    p = tmp_path / "cam.yaml"
    p.write_text(doc)
    with pytest.raises(BadInput) as e:
        load_model(p, Cam)
    msg = str(e.value)
    assert msg.startswith(f"{p}: ") and all(w in msg for w in words), msg


def test_huge_values_are_never_echoed_whole(tmp_path):
    p = tmp_path / "cam.yaml"
    p.write_text("fx_px: '" + "9" * 500000 + "'\nwidth_px: 512\n")
    with pytest.raises(BadInput) as e:
        load_model(p, Cam)
    assert "fx_px" in str(e.value) and len(str(e.value)) < 300 and "chars)" in str(e.value)


def test_load_model_returns_the_digest_of_the_bytes_read(tmp_path):
    p = tmp_path / "cam.yaml"
    p.write_text("fx_px: 600\nwidth_px: 512\n")
    cam, digest = load_model(p, Cam)
    assert cam.fx_px == 600.0 and cam.width_px == 512 and isinstance(cam.axis, tuple)
    assert digest == hashlib.sha256(p.read_bytes()).hexdigest()


def test_scenario_and_settings_go_through_the_strict_path(tmp_path):
    from pipeline.inputs.settings import Settings
    from pipeline.tools.simulator.scenario import Scenario

    p = tmp_path / "s.yaml"
    p.write_text("solver: {tol_px: true}\n")
    with pytest.raises(BadInput, match="solver.tol_px.*valid number"):
        Settings.load(p)
    p.write_text("")
    assert Settings.load(p) == Settings()
    q = tmp_path / "sc.yaml"
    q.write_text("drive_to_target: a\ndrive_to_target: b\nstations: []\ntargets: []\n")
    with pytest.raises(BadInput, match="duplicate key 'drive_to_target'"):
        Scenario.load(q)


# ------------------------------------------------------------------------------------------ physical ranges
RANGES = [(name, getattr(physical, name)) for name in dir(physical)
          if typing.get_origin(getattr(physical, name)) is typing.Annotated
          and typing.get_args(getattr(physical, name))[0] in (int, float)]


@pytest.mark.parametrize("name,typ", RANGES, ids=[n for n, _ in RANGES])
def test_every_physical_range_accepts_its_ends_and_refuses_beyond(name, typ):
    """Two-sided: the bounds are accepted, a step beyond each is refused, and so are bool, NaN and text."""
    base, *meta = typing.get_args(typ)
    f = next(m for m in meta if hasattr(m, "metadata"))
    lo = next((getattr(c, "ge", None) for c in f.metadata if getattr(c, "ge", None) is not None), None)
    lo_open = next((getattr(c, "gt", None) for c in f.metadata if getattr(c, "gt", None) is not None), None)
    hi = next(getattr(c, "le") for c in f.metadata if getattr(c, "le", None) is not None)
    ta = TypeAdapter(typ)
    step = 1 if base is int else max(1e-9, abs(hi) * 1e-9)
    assert ta.validate_json(str(hi), strict=True) == hi
    with pytest.raises(ValidationError):
        ta.validate_json(str(hi + step if base is int else hi * (1 + 1e-6) + 1e-6), strict=True)
    if lo is not None:
        assert ta.validate_json(str(lo), strict=True) == lo
        with pytest.raises(ValidationError):
            ta.validate_json(str(lo - step if base is int else lo - abs(lo) * 1e-6 - 1e-6), strict=True)
    else:
        with pytest.raises(ValidationError):
            ta.validate_json(str(lo_open), strict=True)
    for bad in ("true", '"1"', "NaN" if base is float else "1.5"):
        with pytest.raises(ValidationError):
            ta.validate_json(bad, strict=True)


@pytest.mark.parametrize("ok,value", [(True, "rock_1"), (True, "000"), (True, "A"), (True, "a.b-c"), (False, "../x"),
                                      (False, ".."), (False, ".hidden"), (False, "a/b"), (False, ""), (False, "x" * 65),
                                      (False, "a b"), (False, "a\\b")])
def test_safe_ids(ok, value):
    ta = TypeAdapter(physical.Id)
    if ok:
        assert ta.validate_python(value) == value
    else:
        with pytest.raises(ValidationError):
            ta.validate_python(value)


def test_the_rover_body_box_refuses_the_origin_and_passes_the_ground_in_front(model):
    from pipeline.errors import TargetRefused
    from pipeline.inputs.settings import Settings
    from pipeline.inputs.targets import Target
    from stages.aim.plan import plan_command

    assert model.config.body is not None and model.config.body.contains([0, 0, 0])
    for p in ([0.0, 0.0, 0.0], [0.3, 1.2, -1.4], [-0.05, -1.0, 1.0]):
        with pytest.raises(TargetRefused) as e:
            plan_command(model, Target(id="t", rover_m=tuple(p), range_m=(0.0, 50.0)), None, Settings())
        assert e.value.check == "rover_body"
    for p in ([-0.3, 0.0, 1.4], [0.4, 0.0, 3.0], [-0.3, 0.8, 4.0]):  # ground under the front, above the deck, ahead
        try:
            plan_command(model, Target(id="t", rover_m=tuple(p), range_m=(0.0, 50.0)), None, Settings())
        except TargetRefused as exc:
            assert exc.check != "rover_body", exc


def test_a_workspace_manifest_that_is_a_device_is_no_manifest(tmp_path):
    from pipeline.run.workspace import Workspace

    (tmp_path / "stages" / "dem").mkdir(parents=True)
    os.symlink("/dev/zero", tmp_path / "stages" / "dem" / "manifest.json")
    (tmp_path / "stages" / "pick").mkdir()
    (tmp_path / "stages" / "pick" / "manifest.json").write_text('{"key": "k", "key": "k2"}')
    (tmp_path / "stages" / "aim").mkdir()
    (tmp_path / "stages" / "aim" / "manifest.json").write_text('{"key": "k"}')
    w = Workspace(tmp_path)
    assert w.manifest("dem") is None and w.manifest("pick") is None and w.manifest("aim") == {"key": "k"}
