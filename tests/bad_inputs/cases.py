"""The bad-input corpus: generated cases, each a broken input or a misused option on one verb.

A case builds its inputs in a :class:`~tests.bad_inputs.sandbox.Sandbox` and
returns a :class:`Spec`: the command line, the exit codes allowed, and the
strings its one error line must contain (the file and the field, or the
option).  Classes (the closing note counts them):

- ``size_alias_depth``: size cap, /dev/zero, a FIFO, alias bombs, deep nesting, for every file kind;
- ``duplicate_keys``: a key given twice, for every file kind (YAML and JSON);
- ``types_ranges``: out-of-range and wrong-type numbers (1e30, 1e300, true, 2048.0, strings);
- ``ids_paths``: ids and paths that would escape a folder (``../``), symlinks out of an archive;
- ``output_locations``: --out a file / a folder / read-only / inside an archive / a full disk;
- ``where_messages``: cross-file checks that must name the right file (navcam cameras, ROI blocks,
  navcam pairs, empty targets, rover_config resolution);
- ``impossible_targets``: targets inside the rover body (exit 3, check ``rover_body``);
- ``foreign_archives``: ``simulate`` on an archive whose truth/ is not the simulator's;
- ``cli_options``: misused options.
"""

from __future__ import annotations

import json
import os
import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

from tests.bad_inputs.sandbox import Sandbox
from tests.conftest import DATA, MINI_SETTINGS

MINI_ROVER = DATA / "mini_rover.yaml"
AIM_T = ["--target-rover", "-0.3", "0.8", "4.0"]


@dataclass
class Spec:
    argv: list
    needles: list[str]
    codes: tuple[int, ...] = (2,)
    fsize_limit: int | None = None
    stages_may_run: bool = False  # log lines may come before the error line (a write failing mid-run)
    allow_new: tuple[str, ...] = ()  # paths (relative to the sandbox) that may appear, e.g. a workspace lock
    canaries: list[str] = field(default_factory=list)  # absolute paths that must not exist afterwards


@dataclass
class Case:
    id: str
    cls: str
    verb: str
    make: Callable[[Sandbox], Spec]


CASES: list[Case] = []


def case(cls: str, verb: str, name: str):
    def deco(fn):
        CASES.append(Case(f"{cls}-{verb}-{name}", cls, verb, fn))
        return fn

    return deco


def add(cls: str, verb: str, name: str, fn: Callable[[Sandbox], Spec]) -> None:
    CASES.append(Case(f"{cls}-{verb}-{name}", cls, verb, fn))


# ------------------------------------------------------------------------------------------ hostile content
def bomb_yaml(key: str = "name") -> str:
    """A billion-laughs document: 9 levels of 9 aliases (9**9 values expanded)."""
    lines = ["l0: &l0 [lol, lol, lol, lol, lol, lol, lol, lol, lol]"]
    for i in range(1, 9):
        lines.append(f"l{i}: &l{i} [" + ", ".join([f"*l{i - 1}"] * 9) + "]")
    lines.append(f"{key}: [" + ", ".join(["*l8"] * 9) + "]")
    return "\n".join(lines) + "\n"


def deep_yaml(key: str = "name") -> str:
    return f"{key}: " + "[" * 5000 + "]" * 5000 + "\n"


def deep_block_yaml(key: str = "name", depth: int = 200) -> str:
    return "".join(f"{'  ' * i}{key if i == 0 else 'k'}:\n" for i in range(depth)) + "  " * depth + "v: 1\n"


def deep_json() -> str:
    return '{"station": ' + "[" * 100000 + "]" * 100000 + "}\n"


def huge(text: str) -> str:
    return "# " + "x" * (3 * 1024 * 1024) + "\n" + text


def dup_after(text: str, pattern: str, extra: str) -> str:
    """``text`` with ``extra`` inserted after the first line matching ``pattern`` (a key given twice)."""
    lines = text.splitlines(keepends=True)
    for i, ln in enumerate(lines):
        if re.search(pattern, ln):
            return "".join(lines[: i + 1] + [extra + "\n"] + lines[i + 1:])
    raise AssertionError(f"no line matches {pattern!r}")


def run_argv(sb: Sandbox, st: Path, *extra) -> list:
    return ["run", st, "--out", sb.root / "out_ws", "--settings", MINI_SETTINGS, *extra]


def terrain_argv(sb: Sandbox, st: Path, *extra) -> list:
    return ["terrain", st, "--out", sb.root / "out_ws", "--settings", MINI_SETTINGS, *extra]


# ------------------------------------------------------------------------------------------ file kinds
# Each kind: (how to make a valid copy of the file in the sandbox, how a verb reads it, the field a dup hits)
def rover_file(sb: Sandbox) -> Path:
    return sb.put("rover.yaml", MINI_ROVER.read_text())


HOSTILE_YAML = {
    "alias_bomb": lambda text, f: bomb_yaml(),
    "deep_flow": lambda text, f: deep_yaml(),
    "deep_block": lambda text, f: deep_block_yaml(),
    "over_size": lambda text, f: huge(text),
}


def _hostile(sb: Sandbox, f: Path, how: str) -> Path:
    text = f.read_text() if f.exists() and f.is_file() else ""
    if how == "dev_zero":
        return sb.link(f, "/dev/zero")
    if how == "fifo":
        return sb.fifo(f)
    return sb.put(f, HOSTILE_YAML[how](text, f))


#: kind -> (verb, make(sb) -> (file to break, argv)), one per verb the kind is read by
KINDS: dict[str, list[tuple[str, Callable]]] = {
    "rover": [
        ("aim", lambda sb: (rover_file(sb), lambda f: ["aim", "--rover", f, *AIM_T])),
        ("rover", lambda sb: (rover_file(sb), lambda f: ["rover", f])),
        ("run", lambda sb: (sb.station("A") / "rover.yaml", lambda f: run_argv(sb, sb.station("A")))),
    ],
    "station.yaml": [
        ("run", lambda sb: (sb.station("A") / "station.yaml", lambda f: run_argv(sb, sb.station("A")))),
        ("terrain", lambda sb: (sb.station("A") / "station.yaml", lambda f: terrain_argv(sb, sb.station("A")))),
        ("aim", lambda sb: (sb.station("A") / "station.yaml", lambda f: ["aim", "--station", sb.station("A"), *AIM_T])),
        ("status", lambda sb: (sb.station("A") / "station.yaml", lambda f: ["status", sb.ws("A")])),
    ],
    "navcam.yaml": [
        ("terrain", lambda sb: (sb.station("A") / "navcam.yaml", lambda f: terrain_argv(sb, sb.station("A")))),
        ("run", lambda sb: (sb.station("A") / "navcam.yaml", lambda f: run_argv(sb, sb.station("A")))),
        ("status", lambda sb: (sb.station("A") / "navcam.yaml", lambda f: ["status", sb.ws("A")])),
        ("pick", lambda sb: (sb.station("A") / "navcam.yaml", lambda f: ["pick", sb.ws("A")])),
    ],
    "targets": [
        ("aim", lambda sb: (sb.put("targets.yaml", (sb.station("A") / "targets.yaml").read_text()),
                            lambda f: ["aim", "--station", sb.station("A"), "--targets", f])),
        ("pick", lambda sb: (sb.put("targets.yaml", (sb.station("A") / "targets.yaml").read_text()),
                             lambda f: ["pick", sb.ws("A"), "--targets", f])),
        ("run", lambda sb: (sb.station("A") / "targets.yaml", lambda f: run_argv(sb, sb.station("A")))),
    ],
    "settings": [
        ("run", lambda sb: (sb.put("settings.yaml", MINI_SETTINGS.read_text()),
                            lambda f: ["run", sb.station("A"), "--out", sb.root / "out_ws", "--settings", f])),
        ("aim", lambda sb: (sb.put("settings.yaml", MINI_SETTINGS.read_text()),
                            lambda f: ["aim", *AIM_T, "--settings", f])),
        ("terrain", lambda sb: (sb.put("settings.yaml", MINI_SETTINGS.read_text()),
                                lambda f: ["terrain", sb.station("A"), "--out", sb.root / "out_ws", "--settings", f])),
    ],
    "request.json": [
        ("status", lambda sb: (sb.ws("A") / "request.json", lambda f: ["status", sb.ws("A")])),
        ("pick", lambda sb: (sb.ws("A") / "request.json", lambda f: ["pick", sb.ws("A")])),
        ("handoff", lambda sb: (sb.ws("B") / "request.json", lambda f: ["handoff", "--from", sb.ws("A"), "--to", sb.ws("B")])),
        ("replay", lambda sb: (sb.ws("A") / "request.json", lambda f: ["replay", sb.ws("A"), "--out", sb.root / "replayed",
                                                                       "--jobs", "1"])),
    ],
    "sheet.json": [
        ("simulate", lambda sb: (sb.put("sheet.json", (sb.runs / "A" / "sheet.json").read_text()),
                                 lambda f: ["simulate", f, "--station", sb.station("A"), "--out", sb.root / "sim"])),
    ],
    "truth": [
        ("simulate", lambda sb: (sb.station("A") / "truth" / "scene.yaml",
                                 lambda f: ["simulate", sb.runs / "A" / "sheet.json", "--station", sb.station("A"),
                                            "--out", sb.root / "sim"])),
    ],
}

#: (kind, hostile, verb index) for the size/alias/depth class: every kind, every verb that reads it
SIZE_PLAN = {
    "rover": ["alias_bomb", "deep_flow", "over_size", "dev_zero", "fifo", "deep_block"],
    "station.yaml": ["alias_bomb", "deep_flow", "dev_zero", "over_size", "fifo", "deep_block"],
    "navcam.yaml": ["alias_bomb", "deep_block", "dev_zero", "over_size", "fifo"],
    "targets": ["alias_bomb", "deep_flow", "dev_zero", "over_size", "fifo"],
    "settings": ["alias_bomb", "deep_flow", "dev_zero", "over_size"],
    "truth": ["alias_bomb", "dev_zero", "deep_flow"],
}


def _size_case(kind: str, how: str, verb: str, make):
    def fn(sb: Sandbox) -> Spec:
        f, argv = make(sb)
        f = _hostile(sb, f, how)
        needle = {"alias_bomb": "aliases", "deep_flow": "nesting", "deep_block": "nesting", "dev_zero": "character device",
                  "over_size": "the limit for this file", "fifo": "a pipe"}[how]
        return Spec(argv(f), [str(f), needle])

    return fn


for kind, hows in SIZE_PLAN.items():
    verbs = KINDS[kind]
    for k, how in enumerate(hows):
        verb, make = verbs[k % len(verbs)]
        add("size_alias_depth", verb, f"{kind}-{how}", _size_case(kind, how, verb, make))


def _json_case(how: str, verb: str, make, kind: str):
    def fn(sb: Sandbox) -> Spec:
        f, argv = make(sb)
        if how == "dev_zero":
            f = sb.link(f, "/dev/zero")
            needle = "character device"
        elif how == "deep":
            f = sb.put(f, deep_json())
            needle = "nesting deeper"
        elif how == "over_size":
            f = sb.put(f, '{"x": "' + "y" * (17 * 1024 * 1024) + '"}')
            needle = "the limit for this file"
        elif how == "nan":
            f = sb.put(f, f.read_text().replace('"force": false', '"force": NaN').replace('"range_m": 3', '"range_m": NaN'))
            needle = "NaN is not a JSON number"
        return Spec(argv(f), [str(f), needle])

    return fn


for k, how in enumerate(["deep", "dev_zero", "over_size", "nan"]):
    verb, make = KINDS["request.json"][k % 4]
    add("size_alias_depth", verb, f"request.json-{how}", _json_case(how, verb, make, "request.json"))
for how in ["deep", "dev_zero", "over_size"]:
    verb, make = KINDS["sheet.json"][0]
    add("size_alias_depth", verb, f"sheet.json-{how}", _json_case(how, verb, make, "sheet.json"))


# ------------------------------------------------------------------------------------------ duplicate keys
DUPS = [  # kind, verb index, the line after which the key is repeated (None: at the end), the repeated line, the field
    ("rover", 0, r"^    fx_px:", "    fx_px: 600.0", "cameras.mscam.fx_px"),
    ("rover", 1, None, "name: twice", "name"),
    ("rover", 2, r"^    parent: mast_deploy", "    parent: rover", "frames.mast_yaw.parent"),
    ("station.yaml", 0, r"^  heading_deg:", "  heading_deg: 10.0", "rover_pose.heading_deg"),
    ("station.yaml", 1, None, "sol: 8", "sol"),
    ("station.yaml", 2, None, "rover_config: zhurong-nominal", "rover_config"),
    ("station.yaml", 3, None, "id: B", "id"),
    ("navcam.yaml", 0, None, "camera_left: navcam_right", "camera_left"),
    ("navcam.yaml", 3, None, "pairs: []", "pairs"),
    ("targets", 0, r"^  note: dark rock", "  note: again", "targets[0].note"),
    ("targets", 1, r"^  site_ned_m:", "  site_ned_m: [0, 0, 0]", "targets[0].site_ned_m"),
    ("targets", 2, None, "targets: []", "targets"),
    ("settings", 0, None, "terrain: {}", "terrain"),
    ("settings", 2, r"^  grid:", "  grid: {cell_m: 0.05}", "terrain.grid"),
    ("truth", 0, None, "sun: {azimuth_deg: 0.0, elevation_deg: 10.0}", "sun"),
]


def _dup_case(kind, vi, pattern, extra, fld):
    def fn(sb: Sandbox) -> Spec:
        f, argv = KINDS[kind][vi][1](sb)
        text = f.read_text()
        f = sb.put(f, dup_after(text, pattern, extra) if pattern else text.rstrip("\n") + "\n" + extra + "\n")
        return Spec(argv(f), [str(f), "duplicate key", fld])

    return fn


for kind, vi, pattern, extra, fld in DUPS:
    add("duplicate_keys", KINDS[kind][vi][0], f"{kind}-{fld}", _dup_case(kind, vi, pattern, extra, fld))


def _json_dup(verb_i: int, kind: str, key: str):
    def fn(sb: Sandbox) -> Spec:
        f, argv = KINDS[kind][verb_i][1](sb)
        text = f.read_text()
        f = sb.put(f, text.replace("{", "{\n" + f'  "{key}": null,', 1))
        return Spec(argv(f), [str(f), "duplicate key", key])

    return fn


add("duplicate_keys", "replay", "request.json-station", _json_dup(3, "request.json", "station"))
add("duplicate_keys", "handoff", "request.json-force", _json_dup(2, "request.json", "force"))
add("duplicate_keys", "status", "request.json-until", _json_dup(0, "request.json", "until"))
add("duplicate_keys", "simulate", "sheet.json-station", _json_dup(0, "sheet.json", "station"))


# ------------------------------------------------------------------------------------------ types and ranges
def _station_edit(verb: str, fn_edit, needles, *, file="station.yaml"):
    def fn(sb: Sandbox) -> Spec:
        st = sb.station("A")
        f = sb.edit_yaml(st / file, fn_edit)
        argv = {"run": lambda: run_argv(sb, st), "terrain": lambda: terrain_argv(sb, st),
                "aim": lambda: ["aim", "--station", st, *AIM_T], "status": lambda: ["status", sb.ws("A")],
                "pick": lambda: ["pick", sb.ws("A")]}[verb]()
        return Spec(argv, [str(f), *needles])

    return fn


def _pose(key, value):
    return lambda d: d["rover_pose"].__setitem__(key, value)


add("types_ranges", "run", "heading_1e30", _station_edit("run", _pose("heading_deg", 1e30), ["rover_pose.heading_deg", "1e+30"]))
add("types_ranges", "aim", "heading_1e30", _station_edit("aim", _pose("heading_deg", 1e30), ["rover_pose.heading_deg", "1e+30"]))
add("types_ranges", "terrain", "position_1e300",
    _station_edit("terrain", _pose("position_ned_m", [1e300, 0.0, 0.0]), ["rover_pose.position_ned_m[0]", "1e+300"]))
add("types_ranges", "status", "sol_bool", _station_edit("status", lambda d: d.__setitem__("sol", True), ["sol", "True"]))
add("types_ranges", "run", "pitch_95", _station_edit("run", _pose("pitch_deg", 95.0), ["rover_pose.pitch_deg", "95"]))
add("types_ranges", "terrain", "heading_sigma_neg",
    _station_edit("terrain", _pose("heading_sigma_deg", -1.0), ["rover_pose.heading_sigma_deg", "-1"]))


def _pair(key, value, k=0):
    return lambda d: d["pairs"][k].__setitem__(key, value)


add("types_ranges", "run", "navcam_yaw_1e30",
    _station_edit("run", _pair("yaw_deg", 1e30), ["pairs[0] (id '000').yaw_deg", "1e+30"], file="navcam.yaml"))
add("types_ranges", "terrain", "navcam_pitch_str",
    _station_edit("terrain", _pair("pitch_deg", "low"), ["pairs[0] (id '000').pitch_deg", "'low'"], file="navcam.yaml"))
add("types_ranges", "pick", "navcam_exposure_neg",
    _station_edit("pick", _pair("exposure_ms", -1.0), ["pairs[0] (id '000').exposure_ms", "-1"], file="navcam.yaml"))
add("types_ranges", "status", "navcam_yaw_bool",
    _station_edit("status", _pair("yaw_deg", True, 1), ["pairs[1] (id '001').yaw_deg", "True"], file="navcam.yaml"))


def _rover_edit(verb: str, fn_edit, needles):
    def fn(sb: Sandbox) -> Spec:
        if verb == "run":
            f = sb.edit_yaml(sb.station("A") / "rover.yaml", fn_edit)
            argv = run_argv(sb, sb.station("A"))
        else:
            f = sb.edit_yaml(rover_file(sb), fn_edit)
            argv = ["aim", "--rover", f, *AIM_T] if verb == "aim" else ["rover", f]
        return Spec(argv, [str(f), *needles])

    return fn


def _cam(key, value, cam="mscam"):
    return lambda d: d["cameras"][cam].__setitem__(key, value)


add("types_ranges", "aim", "fx_1e30", _rover_edit("aim", _cam("fx_px", 1e30), ["cameras.mscam.fx_px", "1e+30"]))
add("types_ranges", "aim", "fx_true", _rover_edit("aim", _cam("fx_px", True), ["cameras.mscam.fx_px", "True"]))
add("types_ranges", "rover", "xyz_1e300", _rover_edit(
    "rover", lambda d: d["frames"]["mast_base"].__setitem__("xyz_m", [1e300, 0.0, 0.0]), ["frames.mast_base.xyz_m[0]", "1e+300"]))
add("types_ranges", "rover", "width_float", _rover_edit("rover", _cam("width_px", 512.0, "navcam_left"),
                                                        ["cameras.navcam_left.width_px", "512.0"]))
add("types_ranges", "run", "limits_1e9", _rover_edit(
    "run", lambda d: d["frames"]["mast_yaw"]["joint"].__setitem__("limits_deg", [-175.0, 1e9]),
    ["frames.mast_yaw.joint.limits_deg[1]", "1000000000"]))
add("types_ranges", "aim", "distortion_nan", _rover_edit("aim", _cam("distortion", [float("nan"), 0, 0, 0, 0]),
                                                         ["cameras.mscam.distortion[0]", "nan"]))
add("where_messages", "run", "zero_stereo_baseline", _rover_edit(
    "run", lambda d: d["frames"]["navcam_right_optical"].__setitem__("xyz_m", d["frames"]["navcam_left_optical"]["xyz_m"]),
    ["frames.navcam_right_optical.xyz_m", "baseline"]))
add("types_ranges", "aim", "mscam_bands_twice", _rover_edit("aim", _cam("bands_nm", [480.0, 480.0]),
                                                            ["cameras.mscam.bands_nm", "480"]))
add("types_ranges", "rover", "cx_outside", _rover_edit("rover", _cam("cx_px", 5000.0), ["cameras.mscam", "cx_px 5000"]))
add("types_ranges", "rover", "bit_depth_99", _rover_edit("rover", _cam("bit_depth", 99), ["cameras.mscam.bit_depth", "99"]))
add("types_ranges", "aim", "body_inverted", _rover_edit(
    "aim", lambda d: d.__setitem__("body", {"min_m": [1, 1, 1], "max_m": [0, 0, 0]}), ["body", "min_m"]))


def _targets_edit(verb: str, fn_edit, needles, base: str = "station"):
    def fn(sb: Sandbox) -> Spec:
        st = sb.station("A")
        data = sb.yaml_of(st / "targets.yaml")
        fn_edit(data)
        f = sb.yaml_file("targets.yaml", data)
        argv = {"aim": ["aim", "--station", st, "--targets", f], "run": run_argv(sb, st, "--targets", f),
                "pick": ["pick", sb.ws("A"), "--targets", f]}[verb]
        return Spec(argv, [str(f), *needles])

    return fn


def _t(key, value, k=0):
    return lambda d: d["targets"][k].__setitem__(key, value)


add("types_ranges", "aim", "target_rover_bool", _targets_edit(
    "aim", lambda d: (d["targets"][0].pop("site_ned_m"), d["targets"][0].__setitem__("rover_m", [True, 0.0, 4.0])),
    ["targets[0] (id 'rock_near').rover_m[0]", "True"]))
add("types_ranges", "run", "target_range_str", _targets_edit("run", _t("range_m", ["a", 5.0]),
                                                             ["targets[0] (id 'rock_near').range_m[0]", "'a'"]))
add("types_ranges", "pick", "target_sigma_neg", _targets_edit("pick", _t("sigma_m", -1.0),
                                                              ["targets[0] (id 'rock_near').sigma_m", "-1"]))
add("types_ranges", "pick", "target_dom_1e30", _targets_edit(
    "pick", lambda d: (d["targets"][1].pop("site_ned_m"), d["targets"][1].__setitem__("dom_px", [1e30, 0.0])),
    ["targets[1] (id 'soil_mid').dom_px[0]", "1e+30"]))
add("types_ranges", "aim", "target_band_zero", _targets_edit("aim", _t("bands_nm", [0.0]),
                                                             ["targets[0] (id 'rock_near').bands_nm[0]", "0.0"]))
add("types_ranges", "run", "target_site_1e300", _targets_edit("run", _t("site_ned_m", [1e300, 0.0, 0.0], 1),
                                                              ["targets[1] (id 'soil_mid').site_ned_m[0]", "1e+300"]))

# bounds the command sheet cannot hold are refused at the input (they passed it, then failed the sheet's schema: exit 1)
add("types_ranges", "aim", "target_range_20km", _targets_edit("aim", _t("range_m", [1.5, 20000.0]),
                                                              ["targets[0] (id 'rock_near').range_m[1]", "20000"]))
add("types_ranges", "run", "target_bands_twice", _targets_edit("run", _t("bands_nm", [550.0, 550.0]),
                                                               ["targets[0] (id 'rock_near').bands_nm", "550"]))


def _settings_edit(verb: str, text: str, needles):
    def fn(sb: Sandbox) -> Spec:
        f = sb.put("settings.yaml", text)
        argv = {"run": ["run", sb.station("A"), "--out", sb.root / "out_ws", "--settings", f],
                "terrain": ["terrain", sb.station("A"), "--out", sb.root / "out_ws", "--settings", f],
                "aim": ["aim", *AIM_T, "--settings", f]}[verb]
        return Spec(argv, [str(f), *needles])

    return fn


add("types_ranges", "run", "settings_tol_bool", _settings_edit("run", "solver: {tol_px: true}\n", ["solver.tol_px", "True"]))
add("types_ranges", "terrain", "settings_disparities_17",
    _settings_edit("terrain", "terrain: {stereo: {num_disparities_px: 17}}\n", ["terrain.stereo.num_disparities_px", "17"]))
add("types_ranges", "aim", "settings_joint_sigma_20", _settings_edit("aim", "errors: {joint_sigma_deg: 20}\n",
                                                                     ["errors.joint_sigma_deg", "20"]))
add("types_ranges", "aim", "settings_tol_5px", _settings_edit("aim", "solver: {tol_px: 5}\n", ["solver.tol_px", "5"]))
add("types_ranges", "aim", "settings_target_sigma_1km", _settings_edit("aim", "errors: {target_sigma_m: 1000}\n",
                                                                       ["errors.target_sigma_m", "1000"]))
add("types_ranges", "aim", "settings_max_iter_float", _settings_edit("aim", "solver: {max_iter: 2.5}\n",
                                                                     ["solver.max_iter", "2.5"]))


def _request_edit(verb: str, key, value, needles):
    def fn(sb: Sandbox) -> Spec:
        f = sb.edit_json(sb.ws("A") / "request.json", lambda d: d.__setitem__(key, value))
        argv = {"status": ["status", sb.ws("A")], "pick": ["pick", sb.ws("A")],
                "replay": ["replay", sb.ws("A"), "--out", sb.root / "replayed", "--jobs", "1"]}[verb]
        return Spec(argv, [str(f), *needles])

    return fn


add("types_ranges", "status", "request_force_str", _request_edit("status", "force", "yes", ["force", "'yes'"]))
add("types_ranges", "pick", "request_station_int", _request_edit("pick", "station", 5, ["station", "5"]))
add("types_ranges", "replay", "request_unknown_key", _request_edit("replay", "forse", True, ["unknown key 'forse'"]))


@case("types_ranges", "simulate", "truth_heading_bool")
def _(sb: Sandbox) -> Spec:
    st = sb.station("A")
    f = sb.edit_yaml(st / "truth" / "pose.yaml", lambda d: d.__setitem__("heading_deg", True))
    return Spec(["simulate", sb.runs / "A" / "sheet.json", "--station", st, "--out", sb.root / "sim"],
                [str(f), "heading_deg", "True"])


# ------------------------------------------------------------------------------------------ ids and paths
def canary(sb: Sandbox) -> tuple[str, str]:
    """An id that climbs out of any folder to /tmp/<unique>, and the file it would become."""
    name = f"mastaim_canary_{os.getpid()}_{sb.root.name}"
    return "../" * 40 + f"tmp/{name}", f"/tmp/mscam_{name}.png"


def _escape_targets(verb: str):
    def fn(sb: Sandbox) -> Spec:
        st = sb.station("A")
        tid, can = canary(sb)
        data = sb.yaml_of(st / "targets.yaml")
        data["targets"][0]["id"] = tid
        f = sb.yaml_file("targets.yaml", data)
        argv = {"aim": ["aim", "--station", st, "--targets", f], "run": run_argv(sb, st, "--targets", f),
                "pick": ["pick", sb.ws("A"), "--targets", f]}[verb]
        return Spec(argv, [str(f), "targets[0]", "should match pattern"], canaries=[can, can.replace("mscam_", "")])

    return fn


for v in ("aim", "run", "pick"):
    add("ids_paths", v, "target_id_escape", _escape_targets(v))


@case("ids_paths", "pick", "cli_id_escape")
def _(sb: Sandbox) -> Spec:
    tid, can = canary(sb)
    return Spec(["pick", sb.ws("A"), "--id", tid, "--site", "0", "0"], ["--id", "should match pattern"], canaries=[can])


@case("ids_paths", "aim", "cli_id_escape")
def _(sb: Sandbox) -> Spec:
    tid, can = canary(sb)
    return Spec(["aim", *AIM_T, "--id", tid, "--out", sb.root / "s.json"], ["--id", "should match pattern"],
                canaries=[can])


@case("ids_paths", "handoff", "target_escape")
def _(sb: Sandbox) -> Spec:
    tid, can = canary(sb)
    return Spec(["handoff", "--from", sb.ws("A"), "--to", sb.ws("B"), "--target", tid], ["--target", "should match pattern"],
                canaries=[can])


add("ids_paths", "run", "pair_id_escape", _station_edit("run", _pair("id", "../x"), ["pairs[0]", "id", "'../x'"],
                                                        file="navcam.yaml"))
add("ids_paths", "run", "station_id_escape", _station_edit("run", lambda d: d.__setitem__("id", "../../x"),
                                                           ["id", "should match pattern", "'../../x'"]))
add("ids_paths", "run", "rover_config_dotdot", _station_edit(
    "run", lambda d: d.__setitem__("rover_config", "../../../../etc/passwd.yaml"), ["rover_config", "outside the station"]))
add("ids_paths", "aim", "rover_config_absolute", _station_edit(
    "aim", lambda d: d.__setitem__("rover_config", str(MINI_ROVER)), ["rover_config", "outside the station"]))
add("ids_paths", "status", "rover_config_name_dotdot", _station_edit(
    "status", lambda d: d.__setitem__("rover_config", "../x"), ["rover_config", "neither a config name"]))


@case("ids_paths", "terrain", "rover_config_symlink_out")
def _(sb: Sandbox) -> Spec:
    st = sb.station("A")
    outside = sb.put("elsewhere/rover.yaml", MINI_ROVER.read_text())
    sb.link(st / "rover.yaml", outside)
    return Spec(terrain_argv(sb, st), [str(st / "station.yaml"), "rover_config", "outside the station"])


@case("ids_paths", "simulate", "sheet_target_id_escape")
def _(sb: Sandbox) -> Spec:
    name = f"mcan_{os.getpid()}_{len(sb.root.name)}"
    tid, can = "../" * 20 + f"tmp/{name}", f"/tmp/mscam_{name}.png"  # under the schema's 128 characters

    def edit(d):
        d["commands"][0]["target_id"] = tid

    f = sb.edit_json(sb.put("sheet.json", (sb.runs / "A" / "sheet.json").read_text()), edit)
    return Spec(["simulate", f, "--station", sb.station("A"), "--out", sb.root / "sim"],
                [str(f), "commands/0/target_id", "not a safe id"], canaries=[can, can.replace("mscam_", "") + "_mscam.png"])


@case("ids_paths", "aim", "rover_name_dotdot")
def _(sb: Sandbox) -> Spec:
    return Spec(["aim", "--rover", "../../configs/rovers/zhurong-nominal", *AIM_T], ["--rover", "neither a YAML file"])


# ------------------------------------------------------------------------------------------ output locations
@case("output_locations", "run", "out_is_file")
def _(sb: Sandbox) -> Spec:
    f = sb.put("a_file", "x")
    return Spec(["run", sb.station("A"), "--out", f, "--settings", MINI_SETTINGS], [str(f), "--out", "is a file"])


@case("output_locations", "terrain", "out_is_file")
def _(sb: Sandbox) -> Spec:
    f = sb.put("a_file", "x")
    return Spec(["terrain", sb.station("A"), "--out", f, "--settings", MINI_SETTINGS], [str(f), "--out", "is a file"])


@case("output_locations", "replay", "out_is_file")
def _(sb: Sandbox) -> Spec:
    f = sb.put("a_file", "x")
    return Spec(["replay", sb.ws("A"), "--out", f, "--jobs", "1"], [str(f), "--out", "is a file"])


@case("output_locations", "simulate", "out_is_file")
def _(sb: Sandbox) -> Spec:
    f = sb.put("a_file", "x")
    return Spec(["simulate", sb.runs / "A" / "sheet.json", "--station", sb.station("A"), "--out", f],
                [str(f), "--out", "is a file"])


@case("output_locations", "aim", "out_is_folder")
def _(sb: Sandbox) -> Spec:
    d = sb.root / "inputs" / "sheet.json"
    d.mkdir()
    return Spec(["aim", *AIM_T, "--out", d], [str(d), "--out", "is a folder"])


@case("output_locations", "aim", "out_txt_is_folder")
def _(sb: Sandbox) -> Spec:
    d = sb.root / "inputs" / "s.txt"
    d.mkdir()
    return Spec(["aim", *AIM_T, "--out", sb.root / "inputs" / "s.json"], [str(d), "--out", "is a folder"])


@case("output_locations", "rover", "urdf_is_folder")
def _(sb: Sandbox) -> Spec:
    d = sb.root / "inputs" / "r.urdf"
    d.mkdir()
    return Spec(["rover", rover_file(sb), "--urdf", d], [str(d), "--urdf", "is a folder"])


@case("output_locations", "rover", "spice_parent_is_file")
def _(sb: Sandbox) -> Spec:
    f = sb.put("a_file", "x")
    return Spec(["rover", rover_file(sb), "--spice", f / "r.tf"], [str(f / "r.tf"), "--spice", "is a file"])


@case("output_locations", "handoff", "to_is_file")
def _(sb: Sandbox) -> Spec:
    f = sb.put("a_file", "x")
    return Spec(["handoff", "--from", sb.ws("A"), "--to", f], [str(f), "--to", "is a file"])


@case("output_locations", "pick", "ws_is_file")
def _(sb: Sandbox) -> Spec:
    f = sb.put("a_file", "x")
    return Spec(["pick", f], [str(f), "WORKSPACE", "is a file"])


def _ro(sb: Sandbox) -> Path:
    d = sb.root / "readonly"
    d.mkdir()
    os.chmod(d, 0o555)
    return d


@case("output_locations", "run", "out_read_only")
def _(sb: Sandbox) -> Spec:
    d = _ro(sb)
    return Spec(["run", sb.station("A"), "--out", d, "--settings", MINI_SETTINGS], [str(d), "--out", "read-only"])


@case("output_locations", "terrain", "out_in_read_only")
def _(sb: Sandbox) -> Spec:
    d = _ro(sb)
    return Spec(["terrain", sb.station("A"), "--out", d / "ws", "--settings", MINI_SETTINGS], [str(d / "ws"), "--out",
                                                                                               "read-only"])


@case("output_locations", "aim", "out_read_only")
def _(sb: Sandbox) -> Spec:
    d = _ro(sb)
    return Spec(["aim", *AIM_T, "--out", d / "s.json"], [str(d / "s.json"), "--out", "read-only"])


@case("output_locations", "simulate", "out_read_only")
def _(sb: Sandbox) -> Spec:
    d = _ro(sb)
    return Spec(["simulate", sb.runs / "A" / "sheet.json", "--station", sb.station("A"), "--out", d],
                [str(d), "--out", "read-only"])


@case("output_locations", "replay", "out_read_only")
def _(sb: Sandbox) -> Spec:
    d = _ro(sb)
    return Spec(["replay", sb.ws("A"), "--out", d, "--jobs", "1"], [str(d), "--out", "read-only"])


@case("output_locations", "run", "ws_stages_read_only")
def _(sb: Sandbox) -> Spec:
    ws = sb.ws("A")
    os.chmod(ws / "stages", 0o555)
    return Spec(["run", sb.station("A"), "--out", ws, "--settings", MINI_SETTINGS], [str(ws / "stages"), "read-only"])


@case("output_locations", "aim", "full_disk")
def _(sb: Sandbox) -> Spec:
    f = sb.root / "inputs" / "s.json"
    return Spec(["aim", *AIM_T, "--out", f], [str(f.with_suffix(".txt")), "cannot write", "File too large"],
                fsize_limit=300)


@case("output_locations", "run", "full_disk_mid_run")
def _(sb: Sandbox) -> Spec:
    ws = sb.ws("A")
    return Spec(["run", sb.station("A"), "--out", ws, "--settings", MINI_SETTINGS, "--rerun-from", "report"],
                [str(ws / "stages"), "report", "cannot write", "File too large"], fsize_limit=40_000,
                stages_may_run=True, allow_new=("ws_A/.lock",))


@case("output_locations", "terrain", "full_disk_in_stereo")
def _(sb: Sandbox) -> Spec:
    out = sb.root / "out_ws"
    return Spec(["terrain", sb.station("A"), "--out", out, "--settings", MINI_SETTINGS],
                [str(out / "stages" / ".stereo.tmp-"), "cannot write", "File too large"], fsize_limit=100_000,
                stages_may_run=True, allow_new=("out_ws", "out_ws/request.json", "out_ws/.lock", "out_ws/stages"))


@case("output_locations", "run", "out_is_the_station")
def _(sb: Sandbox) -> Spec:
    st = sb.station("A")
    return Spec(["run", st, "--out", st, "--settings", MINI_SETTINGS], [str(st), "--out", "inside the station archive"])


@case("output_locations", "terrain", "out_inside_the_station")
def _(sb: Sandbox) -> Spec:
    st = sb.station("A")
    return Spec(["terrain", st, "--out", st / "work", "--settings", MINI_SETTINGS],
                [str(st / "work"), "--out", "inside the station archive"])


@case("output_locations", "aim", "out_inside_the_station")
def _(sb: Sandbox) -> Spec:
    st = sb.station("A")
    return Spec(["aim", "--station", st, *AIM_T, "--out", st / "s.json"],
                [str(st / "s.json"), "--out", "inside the station archive"])


@case("output_locations", "simulate", "out_inside_the_station")
def _(sb: Sandbox) -> Spec:
    st = sb.station("A")
    return Spec(["simulate", sb.runs / "A" / "sheet.json", "--station", st, "--out", st / "sim"],
                [str(st / "sim"), "--out", "inside the station archive"])


@case("output_locations", "replay", "out_inside_the_archive")
def _(sb: Sandbox) -> Spec:
    ws = sb.ws("A")
    return Spec(["replay", ws, "--out", ws / "sub", "--jobs", "1"], [str(ws / "sub"), "--out", "inside the replay archive"])


@case("output_locations", "run", "out_inside_previous")
def _(sb: Sandbox) -> Spec:
    a = sb.ws("A")
    return Spec(["run", sb.station("B"), "--out", a / "B", "--settings", MINI_SETTINGS, "--previous", a],
                [str(a / "B"), "--out", "inside the previous workspace"])


@case("output_locations", "run", "symlink_out_of_workspace")
def _(sb: Sandbox) -> Spec:
    ws = sb.ws("A")
    outside = sb.root / "inputs" / "elsewhere"
    outside.mkdir()
    sb.link(ws / "stages" / "report" / "escape", outside)
    return Spec(["run", sb.station("A"), "--out", ws, "--settings", MINI_SETTINGS],
                [str(ws), "--out", "symlink that leads outside"])


# ------------------------------------------------------------------------------------------ messages that say where
add("where_messages", "run", "unknown_camera_left", _station_edit(
    "run", lambda d: d.__setitem__("camera_left", "nocam"), ["camera_left", "'nocam'"], file="navcam.yaml"))
add("where_messages", "status", "unknown_camera_left", _station_edit(
    "status", lambda d: d.__setitem__("camera_left", "nocam"), ["camera_left", "'nocam'"], file="navcam.yaml"))
add("where_messages", "terrain", "unknown_camera_right", _station_edit(
    "terrain", lambda d: d.__setitem__("camera_right", "mscam_x"), ["camera_right", "'mscam_x'"], file="navcam.yaml"))
add("where_messages", "terrain", "same_camera_twice", _station_edit(
    "terrain", lambda d: d.__setitem__("camera_left", "navcam_right"), ["camera_right", "both 'navcam_right'"],
    file="navcam.yaml"))
add("where_messages", "run", "navcam_yaw_beyond_limits", _station_edit(
    "run", _pair("yaw_deg", 200.0, 2), ["pairs[2] (id '002').yaw_deg", "joint limits"], file="navcam.yaml"))
add("where_messages", "run", "rover_config_missing_file", _station_edit(
    "run", lambda d: d.__setitem__("rover_config", "missing.yaml"), ["rover_config", "no such file in the station"]))
add("where_messages", "terrain", "rover_config_unknown_name", _station_edit(
    "terrain", lambda d: d.__setitem__("rover_config", "no-such-rover"), ["rover_config", "no rover config 'no-such-rover'"]))

add("where_messages", "run", "block_too_big", _targets_edit(
    "run", _t("block", {"rows": 9, "cols": 9}), ["targets[0] (id 'rock_near').block", "does not fit"]))
add("where_messages", "pick", "block_too_big", _targets_edit(
    "pick", _t("block", {"rows": 9, "cols": 9}), ["targets[0] (id 'rock_near').block", "does not fit"]))
add("where_messages", "aim", "window_off_grid", _targets_edit(
    "aim", _t("block", {"rows": 2, "cols": 3, "top_left_window": 64}, 1), ["targets[1] (id 'soil_mid').block", "runs off"]))
add("where_messages", "run", "unknown_navcam_pair", _targets_edit(
    "run", _t("navcam", {"pair": "009", "u": 10.0, "v": 10.0}, 2), ["targets[2] (id 'rock_nav').navcam.pair", "'009'"]))
add("where_messages", "pick", "unknown_navcam_pair", _targets_edit(
    "pick", _t("navcam", {"pair": "009", "u": 10.0, "v": 10.0}, 2), ["targets[2] (id 'rock_nav').navcam.pair", "'009'"]))
add("where_messages", "run", "navcam_u_outside", _targets_edit(
    "run", _t("navcam", {"pair": "000", "u": 5000.0, "v": 10.0}, 2), ["targets[2] (id 'rock_nav').navcam.u", "5000"]))
add("where_messages", "run", "empty_targets", _targets_edit("run", lambda d: d.__setitem__("targets", []),
                                                            ["targets", "empty"]))
add("where_messages", "aim", "empty_targets", _targets_edit("aim", lambda d: d.__setitem__("targets", []),
                                                            ["targets", "empty"]))
add("where_messages", "pick", "empty_targets", _targets_edit("pick", lambda d: d.__setitem__("targets", []),
                                                             ["targets", "empty"]))


@case("where_messages", "pick", "cli_unknown_navcam_pair")
def _(sb: Sandbox) -> Spec:
    return Spec(["pick", sb.ws("A"), "--navcam", "009", "10", "10"], ["--navcam", "'009'"])


@case("where_messages", "run", "station_targets_empty")
def _(sb: Sandbox) -> Spec:
    st = sb.station("A")
    f = sb.put(st / "targets.yaml", "targets: []\n")
    return Spec(run_argv(sb, st), [str(f), "targets", "empty"])


@case("where_messages", "aim", "targets_site_without_pose")
def _(sb: Sandbox) -> Spec:
    f = sb.put("targets.yaml", (sb.station("A") / "targets.yaml").read_text())
    return Spec(["aim", "--targets", f], [str(f), "targets[0] (id 'rock_near').site_ned_m", "no rover pose"])


# ------------------------------------------------------------------------------------------ impossible targets
@case("impossible_targets", "aim", "at_rover_origin")
def _(sb: Sandbox) -> Spec:
    return Spec(["aim", "--target-rover", "0", "0", "0"], ["target", "[rover_body]"], codes=(3,))


@case("impossible_targets", "aim", "targets_file_inside_body")
def _(sb: Sandbox) -> Spec:
    f = sb.yaml_file("targets.yaml", {"targets": [{"id": "in_body", "rover_m": [0.2, 0.5, -1.0], "range_m": [0.0, 10.0]}]})
    return Spec(["aim", "--targets", f], ["in_body", "[rover_body]"], codes=(3,))


@case("impossible_targets", "aim", "station_target_in_body")
def _(sb: Sandbox) -> Spec:
    return Spec(["aim", "--station", sb.station("A"), "--target-rover", "0.1", "0.3", "0.5", "--id", "deck"],
                ["deck", "[rover_body]"], codes=(3,))


# ------------------------------------------------------------------------------------------ foreign archives
def _foreign(name: str, text: str | None, needles):
    def fn(sb: Sandbox) -> Spec:
        st = sb.station("A")
        f = st / "truth" / name
        if text is None:
            f.unlink()
        else:
            sb.put(f, text)
        return Spec(["simulate", sb.runs / "A" / "sheet.json", "--station", st, "--out", sb.root / "sim"], [str(f), *needles])

    return fn


add("foreign_archives", "simulate", "pose_other_format", _foreign("pose.yaml", "position: [0, 0, 0]\nyaw: 3\n",
                                                                  ["unknown key 'position'", "position_ned_m"]))
add("foreign_archives", "simulate", "rover_true_not_a_rover", _foreign("rover_true.yaml", "targets: []\n",
                                                                       ["unknown key 'targets'"]))
add("foreign_archives", "simulate", "scene_without_terrain", _foreign("scene.yaml", "sun: {azimuth_deg: 1.0, "
                                                                      "elevation_deg: 30.0}\n", ["terrain", "required"]))
add("foreign_archives", "simulate", "targets_a_list", _foreign("targets.yaml", "- {id: a}\n", ["expected a mapping"]))
add("foreign_archives", "simulate", "mast_missing", _foreign("mast.yaml", None, ["file not found"]))
add("foreign_archives", "simulate", "scene_terrain_foreign", _foreign(
    "scene.yaml", "terrain: {dem: dem.tif, crs: EPSG:4326}\nsun: {azimuth_deg: 1.0, elevation_deg: 30.0}\n",
    ["terrain", "unknown key 'dem'"]))


@case("foreign_archives", "simulate", "no_truth")
def _(sb: Sandbox) -> Spec:
    st = sb.station("A")
    import shutil

    shutil.rmtree(st / "truth")
    return Spec(["simulate", sb.runs / "A" / "sheet.json", "--station", st, "--out", sb.root / "sim"],
                [str(st / "truth"), "not a synthetic station"])


# ------------------------------------------------------------------------------------------ options
def _opt(verb: str, argv_fn, needles, codes=(2,)):
    return lambda sb: Spec(argv_fn(sb), needles, codes)


add("cli_options", "aim", "block_malformed", _opt("aim", lambda sb: ["aim", *AIM_T, "--block", "2x"], ["--block", "ROWSxCOLS"]))
add("cli_options", "aim", "window_99", _opt("aim", lambda sb: ["aim", *AIM_T, "--window", "99"], ["window", "1..64"]))
add("cli_options", "aim", "current_nan", _opt("aim", lambda sb: ["aim", *AIM_T, "--current", "nan", "0"], ["--current"]))
add("cli_options", "aim", "joint_sigma_negative", _opt("aim", lambda sb: ["aim", *AIM_T, "--joint-sigma-deg", "-1"],
                                                       ["--joint-sigma-deg"]))
add("cli_options", "aim", "joint_sigma_20", _opt("aim", lambda sb: ["aim", *AIM_T, "--joint-sigma-deg", "20"],
                                                 ["--joint-sigma-deg", "20", "[0, 10]"]))
add("cli_options", "aim", "range_20km", _opt("aim", lambda sb: ["aim", *AIM_T, "--range-m", "1.5", "20000"],
                                             ["--range-m", "20000"]))
add("cli_options", "aim", "hpr_1e30", _opt("aim", lambda sb: ["aim", "--target-site", "1", "2", "0", "--pose-ned", "0", "0",
                                                              "0", "--hpr", "1e30", "0", "0"], ["--hpr", "heading_deg"]))
add("cli_options", "aim", "out_txt", _opt("aim", lambda sb: ["aim", *AIM_T, "--out", sb.root / "s.txt"], ["--out", ".json"]))
add("cli_options", "run", "rerun_from_unknown", _opt(
    "run", lambda sb: ["run", sb.station("A"), "--out", sb.ws("A"), "--settings", MINI_SETTINGS, "--rerun-from", "nope"],
    ["--rerun-from", "'nope'"]))
add("cli_options", "run", "previous_not_a_workspace", _opt(
    "run", lambda sb: run_argv(sb, sb.station("B"), "--previous", sb.station("A")), ["--previous", "no request.json"]))
add("cli_options", "run", "station_missing", _opt("run", lambda sb: run_argv(sb, sb.root / "nowhere"),
                                                  ["nowhere", "station folder not found"]))
add("cli_options", "terrain", "rover_file_missing", _opt(
    "terrain", lambda sb: terrain_argv(sb, sb.station("A"), "--rover", sb.root / "missing.yaml"),
    ["missing.yaml", "file not found"]))
add("cli_options", "status", "not_a_workspace", _opt("status", lambda sb: ["status", sb.station("A")],
                                                     ["WORKSPACE", "no request.json"]))
add("cli_options", "replay", "archive_without_sheet", _opt("replay", lambda sb: ["replay", sb.station("A"), "--out",
                                                                                 sb.root / "r", "--jobs", "1"],
                                                           ["ARCHIVES", "no request.json"]))
add("cli_options", "simulate", "sheet_not_json", _opt(
    "simulate", lambda sb: ["simulate", sb.put("s.yaml", "a: 1\n"), "--station", sb.station("A"), "--out", sb.root / "sim"],
    ["s.yaml", ".json"]))
add("cli_options", "pick", "two_pick_options", _opt("pick", lambda sb: ["pick", sb.ws("A"), "--site", "0", "0",
                                                                        "--navcam", "000", "1", "1"], ["pick", "give one of"]))
add("cli_options", "handoff", "from_is_to", _opt("handoff", lambda sb: ["handoff", "--from", sb.ws("A"), "--to", sb.ws("A")],
                                                 ["--previous", "own workspace"]))
add("cli_options", "handoff", "target_not_picked", _opt("handoff", lambda sb: ["handoff", "--from", sb.ws("A"), "--to",
                                                                               sb.ws("B"), "--target", "no_such_target"],
                                                      ["--target", "no pick of 'no_such_target'"]))
add("cli_options", "handoff", "from_missing", _opt("handoff", lambda sb: ["handoff", "--from", sb.root / "nope", "--to",
                                                                          sb.ws("B")], ["--from", "no such workspace"]))
add("cli_options", "rover", "unknown_name", _opt("rover", lambda sb: ["rover", "no-such-rover"], ["no-such-rover.yaml",
                                                                                                 "file not found"]))
add("cli_options", "replay", "archive_missing", _opt("replay", lambda sb: ["replay", sb.root / "nope", "--out", sb.root / "r",
                                                                           "--jobs", "1"], ["ARCHIVES", "no such workspace"]))


def by_id() -> dict[str, Case]:
    ids = [c.id for c in CASES]
    dup = {i for i in ids if ids.count(i) > 1}
    assert not dup, dup
    return {c.id: c for c in CASES}


def counts() -> dict[str, int]:
    out: dict[str, int] = {}
    for c in CASES:
        out[c.cls] = out.get(c.cls, 0) + 1
    return out


def verbs() -> set[str]:
    return {c.verb for c in CASES}


if __name__ == "__main__":  # the closing note's table
    print(json.dumps({"total": len(CASES), "classes": counts(), "verbs": sorted(verbs())}, indent=2))
