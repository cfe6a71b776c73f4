"""Property: no mutation of a valid rover config, station or targets file ends as exit 1 or a traceback,
and every mutation the loaders accept is a valid document.

Mutations (hypothesis): replace a value by one of another type or an extreme (None, booleans, huge and
tiny numbers, NaN/inf, text, ids that climb folders, lists, mappings), perturb a value a little, scale it,
delete a key or an item, add an unknown key, grow a list, wrap a value in lists or mappings (nesting, up to
past the depth cap); the
document is then written as YAML, and sometimes broken as text (a line repeated: duplicate keys or bad
YAML; an anchor and aliases added).

Each example is loaded in-process the way the verbs do (rover: load, build the model, its cameras and every
frame, and aim one target; station: ``open_day`` without writing; targets: load, check against the rover
and the station, plan the targets).  The only outcomes allowed are BadInput (exit 2) with one line naming
the file, a TargetRefused (exit 3), or acceptance; an accepted document must be valid: the values the file
gave are the values loaded, unchanged in type (no ``true`` read as 1.0, no "5" read as 5), all finite, and
the loaded model validates again from its own dump.
"""

from __future__ import annotations

import copy
import json
import math
import os
import shutil
from collections import Counter
from pathlib import Path

import pytest
import yaml
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from pipeline.errors import BadInput, TargetRefused
from tests.conftest import DATA, MINI_SETTINGS

EXAMPLES = int(os.environ.get("MASTAIM_HYPOTHESIS_EXAMPLES", "220"))
SETTINGS = settings(max_examples=EXAMPLES, deadline=None, derandomize=True, database=None,
                    suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture,
                                           HealthCheck.data_too_large])


class QuotedDumper(yaml.SafeDumper):
    """Strings always double-quoted, so a string stays a string whatever YAML version reads it."""


QuotedDumper.add_representer(str, lambda d, s: d.represent_scalar("tag:yaml.org,2002:str", s, style='"'))


def dump(doc) -> str:
    return yaml.dump(doc, Dumper=QuotedDumper, sort_keys=False, allow_unicode=True, width=4096)


VALUES = st.one_of(
    st.none(), st.booleans(),
    st.integers(min_value=-10**15, max_value=10**15),
    st.floats(allow_nan=True, allow_infinity=True),
    st.sampled_from([1e30, -1e30, 1e300, 0.0, -0.0, 5e-324, 2048.0, 360.0001, -90.5, 1.0, 7, 0, -1, 65537]),
    st.text(max_size=12),
    st.sampled_from(["../x", "..", "", "x" * 80, "1e5", "true", "009", "/etc/passwd", "navcam_left", "rock_near"]),
    st.lists(st.floats(min_value=-1e3, max_value=1e3), max_size=6),
    st.lists(st.integers(min_value=-3, max_value=3), max_size=4),
    st.dictionaries(st.sampled_from(["a", "id", "x_m", "parent"]), st.integers(-5, 5), max_size=2),
)
OPS = ["replace", "replace", "replace", "delete", "add_key", "grow", "nest", "deep_nest", "scale", "perturb", "perturb"]


def _paths(doc, prefix=()):
    """Every (path) to a value inside ``doc`` (mappings and lists)."""
    out = []
    items = doc.items() if isinstance(doc, dict) else enumerate(doc) if isinstance(doc, list) else ()
    for k, v in items:
        out.append(prefix + (k,))
        out += _paths(v, prefix + (k,))
    return out


def _get(doc, path):
    for k in path:
        doc = doc[k]
    return doc


@st.composite
def mutated(draw, base: dict):
    doc = copy.deepcopy(base)
    for _ in range(draw(st.integers(1, 3))):
        paths = _paths(doc)
        if not paths:
            break
        path = draw(st.sampled_from(paths))
        parent, key = _get(doc, path[:-1]), path[-1]
        op = draw(st.sampled_from(OPS))
        if op == "replace":
            parent[key] = draw(VALUES)
        elif op == "delete":
            del parent[key]
        elif op == "add_key":
            target = parent[key] if isinstance(parent[key], dict) else parent if isinstance(parent, dict) else None
            if target is not None:
                target[draw(st.sampled_from(["extra", "fx", "xyz", "heading", "id_m", "note2"]))] = draw(VALUES)
        elif op == "grow":
            if isinstance(parent[key], list):
                parent[key].append(copy.deepcopy(parent[key][0]) if parent[key] else draw(VALUES))
        elif op == "nest":
            parent[key] = draw(st.sampled_from([[parent[key]], {"value": parent[key]}]))
        elif op == "deep_nest":
            v = parent[key]
            for _ in range(draw(st.integers(2, 40))):
                v = [v]
            parent[key] = v
        elif op == "perturb":  # a plausible edit: most of these are accepted, and then checked as valid documents
            v = parent[key]
            if isinstance(v, float):
                parent[key] = v * draw(st.floats(min_value=0.9, max_value=1.1))
            elif isinstance(v, int) and not isinstance(v, bool):
                parent[key] = v + draw(st.integers(-2, 2))
            elif isinstance(v, str):
                parent[key] = v + draw(st.sampled_from(["", "_b", "x"]))
        elif op == "scale":
            v = parent[key]
            if isinstance(v, (int, float)) and not isinstance(v, bool):
                parent[key] = v * draw(st.sampled_from([-1, 10, 1e6, 1e30, 0]))
    text = dump(doc)
    how = draw(st.sampled_from(["plain"] * 6 + ["repeat_line", "aliases"]))
    if how == "repeat_line":
        lines = text.splitlines(keepends=True)
        i = draw(st.integers(0, max(0, len(lines) - 1)))
        lines.insert(i, lines[i])
        text = "".join(lines)
        doc = None  # the text is no longer the document
    elif how == "aliases":
        text = "x_anchor: &a [1, 2, 3]\n" + text + "x_alias: *a\n"
        doc = None
    return doc, text


def _same(given_value, loaded) -> bool:
    """The loaded value is the value the file gave, in kind too (a bool is not a number, text is not)."""
    if isinstance(given_value, bool) or isinstance(loaded, bool):
        return type(given_value) is type(loaded) and given_value == loaded
    if isinstance(given_value, (int, float)):
        return isinstance(loaded, (int, float)) and math.isfinite(loaded) and float(given_value) == float(loaded)
    if isinstance(given_value, str) or given_value is None:
        return given_value == loaded
    if isinstance(given_value, (list, tuple)):
        return isinstance(loaded, (list, tuple)) and len(given_value) == len(loaded) and all(
            _same(a, b) for a, b in zip(given_value, loaded))
    if isinstance(given_value, dict):
        return isinstance(loaded, dict) and all(k in loaded and _same(v, loaded[k]) for k, v in given_value.items())
    return False


def _finite(v) -> bool:
    if isinstance(v, float):
        return math.isfinite(v)
    if isinstance(v, dict):
        return all(_finite(x) for x in v.values())
    if isinstance(v, (list, tuple)):
        return all(_finite(x) for x in v)
    return True


def _valid(doc, model_obj, model_cls, path: Path) -> None:
    """An accepted document: its values unchanged, finite, and the model re-validates from its own dump."""
    from pipeline.files.strict_io import validate_model

    dumped = json.loads(model_obj.model_dump_json())
    if doc is not None:
        assert _same(doc, dumped), (doc, dumped)
    assert _finite(dumped)
    assert validate_model(dumped, model_cls, path) == model_obj


def _outcome(fn, path: Path):
    """Run ``fn``; BadInput must be one line naming a file of the inputs (the mutated one, or the one a
    cross-file check blames, e.g. targets.yaml for a navcam pair the mutation removed) and the field;
    TargetRefused is fine; anything else fails."""
    try:
        fn()
        return "accepted"
    except BadInput as exc:
        msg = str(exc)
        assert "\n" not in msg and len(msg) < 700, msg
        assert exc.file is not None and msg.startswith(exc.file), msg
        assert Path(exc.file).parent in (path.parent, path.parent / "navcam") or exc.file.endswith(".yaml"), msg
        if exc.file == str(path) and "not valid YAML" not in msg and "nesting" not in msg and "aliases" not in msg:
            assert exc.field or "top level" in msg, msg
        return "bad_input"
    except TargetRefused:
        return "refused"


ROVER = yaml.safe_load((DATA / "mini_rover.yaml").read_text())


def _tally(outcomes: Counter) -> None:
    """The property is not vacuous: mutations were both accepted (and checked) and refused."""
    assert sum(outcomes.values()) >= EXAMPLES, outcomes
    assert outcomes["accepted"] >= EXAMPLES // 20 and outcomes["bad_input"] >= EXAMPLES // 5, outcomes


def test_mutated_rover_configs(tmp_path_factory):
    from pipeline.inputs.settings import Settings
    from pipeline.inputs.targets import Target
    from pipeline.rover.config import RoverConfig, load_rover_config
    from pipeline.rover.model import RoverModel
    from stages.aim.plan import plan_command

    path = tmp_path_factory.getbasetemp() / "hyp_rover.yaml"
    outcomes: Counter = Counter()

    @SETTINGS
    @given(mutated(ROVER))
    def check(case):
        doc, text = case
        path.write_text(text)

        def use():
            cfg, p, _ = load_rover_config(path)
            _valid(doc, cfg, RoverConfig, path)
            model = RoverModel(cfg, p)
            for f in model.frame_names:
                assert all(math.isfinite(x) for x in model.T_rover(f, 10.0, -20.0).ravel())
            for c in cfg.cameras:
                model.camera(c)
            if cfg.aim_camera is not None:
                plan_command(model, Target(id="t", rover_m=(-0.3, 0.8, 4.0), range_m=(0.0, 100.0)), None, Settings())
            return cfg

        outcomes[_outcome(use, path)] += 1

    check()
    _tally(outcomes)
    print(f"rover: {dict(outcomes)}")


@pytest.fixture(scope="module")
def station_copy(mini_build, tmp_path_factory):
    """A copy of mini station A (images hard-linked, never edited)."""
    root = tmp_path_factory.mktemp("hyp_station") / "A"
    shutil.copytree(mini_build / "A", root, copy_function=os.link, ignore=shutil.ignore_patterns("truth"))
    for name in ("station.yaml", "navcam.yaml", "targets.yaml", "rover.yaml"):
        (root / name).unlink()
        shutil.copy(mini_build / "A" / name, root / name)
    return root


def _open_day(st_root: Path, targets: Path | None = None):
    from pipeline.app.day import make_request, open_day

    req = make_request(st_root, settings_file=MINI_SETTINGS, targets=targets)
    return open_day(req, st_root.parent / "ws", out_option=None)


@pytest.mark.parametrize("which", ["station.yaml", "navcam.yaml"])
def test_mutated_stations(which, station_copy, mini_build):
    from pipeline.inputs.station import NavcamIndex, StationInfo

    base = yaml.safe_load((mini_build / "A" / which).read_text())
    model_cls = StationInfo if which == "station.yaml" else NavcamIndex
    path = station_copy / which
    original = path.read_text()
    outcomes: Counter = Counter()

    @SETTINGS
    @given(mutated(base))
    def check(case):
        doc, text = case
        path.unlink()
        path.write_text(text)

        def use():
            ctx = _open_day(station_copy)
            obj = ctx.station.info if which == "station.yaml" else ctx.station.navcam
            _valid(doc, obj, model_cls, path)
            ctx.station.T_site_rover()
            return ctx

        outcomes[_outcome(use, path)] += 1

    try:
        check()
    finally:
        path.unlink()
        path.write_text(original)
    _tally(outcomes)
    print(f"{which}: {dict(outcomes)}")


def test_mutated_targets_files(station_copy, mini_build, tmp_path_factory):
    from pipeline.inputs.settings import Settings
    from pipeline.inputs.station import check_targets
    from pipeline.inputs.targets import TargetsFile, load_targets
    from stages.aim.plan import plan_targets

    base = yaml.safe_load((mini_build / "A" / "targets.yaml").read_text())
    base["targets"].append({"id": "by_rover", "rover_m": [-0.3, 0.8, 4.0], "range_m": [1.5, 6.0],
                            "block": {"rows": 2, "cols": 3, "top_left_window": 19}, "sigma_m": 0.05})
    base["rover_pose"] = {"position_ned_m": [1.0, 2.0, 0.0], "heading_deg": 30.0, "pitch_deg": 1.0, "roll_deg": -1.0}
    ctx = _open_day(station_copy)
    path = tmp_path_factory.getbasetemp() / "hyp_targets.yaml"
    outcomes: Counter = Counter()

    @SETTINGS
    @given(mutated(base))
    def check(case):
        doc, text = case
        path.write_text(text)

        def use():
            tf, _ = load_targets(path)
            _valid(doc, tf, TargetsFile, path)
            check_targets(list(tf.targets), path, ctx.model, ctx.station)
            pose = tf.rover_pose.T_site_rover() if tf.rover_pose else ctx.station.T_site_rover()
            plan_targets(ctx.model, [t for t in tf.targets if t.rover_m or t.site_ned_m], pose, Settings())
            return tf

        outcomes[_outcome(use, path)] += 1

    check()
    _tally(outcomes)
    print(f"targets: {dict(outcomes)}")
