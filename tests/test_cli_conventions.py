"""CLI conventions (SPEC §10): --version, one meaning per option name, --json with a schema id on every verb
that reports, shell completion, plain progress lines in a log."""

import json
import shutil

from typer.testing import CliRunner

from pipeline import __version__
from pipeline.app.cli import app

runner = CliRunner()


def _run(*args):
    return runner.invoke(app, [str(a) for a in args], catch_exceptions=False)


def test_version_and_completion():
    r = _run("--version")
    assert r.exit_code == 0 and r.stdout.strip() == f"mastaim {__version__}"
    r = _run("--help")
    assert "--install-completion" in r.stdout and "--show-completion" in r.stdout


def test_every_json_output_carries_its_schema_id(mini_runs, tmp_path):
    ws = tmp_path / "A"
    shutil.copytree(mini_runs["root"] / "A", ws, ignore=shutil.ignore_patterns(".lock"))
    r = _run("status", ws, "--json")
    doc = json.loads(r.stdout)
    assert r.exit_code == 0 and doc["schema"] == "mastaim.status/1"
    assert [s["stage"] for s in doc["stages"]] == ["stereo", "cloud", "dem", "features", "pick", "displacement", "aim",
                                                    "sheet", "report"]
    r = _run("rover", "--rover", mini_runs["build"] / "A" / "rover.yaml", "--json")
    doc = json.loads(r.stdout)
    assert doc["schema"] == "mastaim.rover/1" and doc["name"] == "zhurong-mini-navcam" and len(doc["frames"]) >= 8
    r = _run("error-map", "--samples", 32, "--step-m", 1.5, "--out", tmp_path / "em", "--json")
    doc = json.loads(r.stdout)
    assert doc["schema"] == "mastaim.error_map/1" and 0.5 < doc["three_sigma_deg"]["joint"]["max"] < 1.2


def test_pick_takes_the_target_options_of_aim(mini_runs, tmp_path):
    """--target-site / --target-dom-px / --target-navcam, as aim's --target-rover / --target-site."""
    ws = tmp_path / "A"
    shutil.copytree(mini_runs["root"] / "A", ws, ignore=shutil.ignore_patterns(".lock"))
    soil = next(p for p in mini_runs["A"].sheet["commands"] if p["target_id"] == "soil_mid")
    n, e, _ = soil["target"]["site_ned_m"]
    r = _run("pick", ws, "--target-site", n, e, "--id", "again", "--json")
    doc = json.loads(r.stdout)
    assert r.exit_code == 0 and doc["schema"] == "mastaim.picks/1"
    (p,) = doc["picked"]
    assert p["id"] == "again" and abs(p["site_ned_m"][2] - soil["target"]["site_ned_m"][2]) < 0.05
    r = _run("pick", ws, "--site", n, e, "--id", "again2")  # the short name is the same option
    assert r.exit_code == 0


def test_rover_subject_positional_or_option_not_both():
    r = _run("rover", "zhurong-nominal", "--rover", "msl-curiosity")
    assert r.exit_code == 2 and "--rover" in r.stderr


# ------------------------------------------------------------------------------------------ the grammar, verb by verb
# (the convention is pipeline/app/cli/__init__.py's docstring; these checks enumerate the app's verbs, so a verb
# added without following it fails here)
import ast  # noqa: E402
import re  # noqa: E402
from pathlib import Path  # noqa: E402

import pytest  # noqa: E402
import typer  # noqa: E402
from typer.core import TyperArgument, TyperOption  # noqa: E402

import pipeline.app.cli as cli_pkg  # noqa: E402
from pipeline.app.cli.base import Command, split_commas  # noqa: E402
from pipeline.app.day import wired_stage_names  # noqa: E402

VERBS = typer.main.get_command(app).commands
#: the verbs without --json, each with the reason the convention gives
NO_JSON = {"serve": "serves until interrupted; its results are the HTTP API's JSON"}
CLI_DIR = Path(cli_pkg.__file__).parent


def _options(cmd):
    return [p for p in cmd.params if isinstance(p, TyperOption)]


def _is_path(p) -> bool:
    return "Path" in str(p.type_descriptor.annotation)


def _outputs(cmd):
    """The options naming a file or folder the verb writes: --out, and any path option whose help begins "write"."""
    return [p for p in _options(cmd) if _is_path(p) and ("--out" in p.opts or re.match(r"write", p.help or "", re.I))]


def _help(verb: str) -> str:
    r = CliRunner().invoke(app, [verb, "--help"], env={"COLUMNS": "400"}, terminal_width=400)
    assert r.exit_code == 0, r.output
    return r.stdout


def test_the_convention_names_every_verb():
    doc = cli_pkg.__doc__
    assert len(VERBS) >= 16
    for name, cmd in VERBS.items():
        assert re.search(rf"\b{re.escape(name)}\b", doc.split("The grammar")[0]), f"{name} is not in the package table"
        assert isinstance(cmd, Command), f"{name} is not registered with @verb (commas, exit codes)"
    for verb, why in NO_JSON.items():
        assert f"``{verb}`` is the one verb without it" in doc and verb in VERBS, why


@pytest.mark.parametrize("verb", sorted(VERBS))
def test_every_verb_follows_the_grammar(verb):
    cmd, text = VERBS[verb], _help(verb)
    names = {o for p in _options(cmd) for o in p.opts}
    assert ("--json" in names) != (verb in NO_JSON), f"{verb}: --json on every verb that prints a result"
    assert not re.search(r"<(float|str|int),", text), f"{verb}: a several-value option shows a type list"
    for p in [*_options(cmd), *[a for a in cmd.params if isinstance(a, TyperArgument)]]:
        if p.nargs > 1 and isinstance(p, TyperOption):  # coordinates and ranges: one syntax everywhere
            words = (p.metavar or "").split()
            assert len(words) == p.nargs and all(w.isupper() for w in words), f"{verb} {p.opts}: metavar {p.metavar}"
            assert f"{p.metavar} (or {','.join(words)})" in (p.help or ""), f"{verb} {p.opts}: help shows the syntax"
            assert p.metavar in text
    for p in _outputs(cmd):
        assert p.metavar in ("FILE", "DIR"), f"{verb} {p.opts}: an output is a FILE or a DIR"
        if p.metavar == "DIR":
            assert p.required, f"{verb} {p.opts}: a folder output is required"
        else:
            assert "--overwrite" in names or "never overwritten" in p.help, f"{verb} {p.opts}: overwrite rule"
    for p in _options(cmd):
        if "--rerun-from" in p.opts:
            listed = p.help.split(": ", 1)[1].split(" (")[0].split(", ")
            assert listed == wired_stage_names()[: len(listed)] and len(listed) >= 3, f"{verb}: {p.help}"
            assert ", ".join(listed) in text


def test_coordinates_comma_separated_are_the_same_values():
    a = _run("aim", "--target-site", 14.0, 1.0, 0.3, "--pose-ned", 10, 0, 0, "--hpr", 20, 1, -1, "--json")
    b = _run("aim", "--target-site", "14,1,0.3", "--pose-ned=10,0,0", "--hpr", "20,1,-1", "--json")
    assert a.exit_code == b.exit_code == 0, b.output
    assert json.loads(a.stdout)["commands"] == json.loads(b.stdout)["commands"]
    params = typer.main.get_command(app).commands["pick"].params
    assert split_commas(params, ["--site", "1,2", "--dom-px", "3", "4", "--id", "a,b"]) == \
        ["--site", "1", "2", "--dom-px", "3", "4", "--id", "a,b"]  # only several-value options; a wrong count stays
    assert split_commas(params, ["--site", "1,2,3"]) == ["--site", "1,2,3"]


def _file_output_cases(tmp_path):
    """Every verb with a FILE output: argv writing over an existing file (the verb must refuse it)."""
    f = tmp_path / "exists.json"
    y = tmp_path / "exists.yaml"
    return {"aim": (["aim", "--target-rover", -0.3, 0.8, 4.0, "--out", f], f),
            "rover": (["rover", "zhurong-nominal", "--urdf", tmp_path / "r.urdf"], tmp_path / "r.urdf"),
            "calibrate": (["calibrate", tmp_path, "--out", y], y)}


def test_no_verb_overwrites_an_existing_file_silently(tmp_path):
    cases = _file_output_cases(tmp_path)
    with_file_out = {v for v, cmd in VERBS.items() if any(p.metavar == "FILE" for p in _outputs(cmd))}
    assert with_file_out == set(cases), "a verb writing a FILE needs its case here"
    for verb, (argv, target) in cases.items():
        target.write_text("kept\n")
        r = _run(*argv)
        assert r.exit_code == 2 and "exists" in r.stderr and target.read_text() == "kept\n", (verb, r.output)
        names = {o for p in _options(VERBS[verb]) for o in p.opts}
        if "--overwrite" in names:
            r = _run(*argv, "--overwrite")
            assert r.exit_code == 0 and target.read_text() != "kept\n", (verb, r.output)


def test_handoff_to_a_station_not_run_says_how(mini_runs, tmp_path):
    r = _run("handoff", "--from", mini_runs["root"] / "A", "--to", tmp_path / "B")
    assert r.exit_code == 2 and "run it first" in r.stderr
    assert f"mastaim run STATION_ARCHIVE --out {tmp_path / 'B'} --previous {mini_runs['root'] / 'A'}" in r.stderr


def test_an_unknown_rover_lists_the_known_configs():
    r = _run("rover", "zhurong-nominl")
    line = r.stderr.strip()
    assert r.exit_code == 2 and len(line.splitlines()) == 1
    assert "zhurong-nominl" in line and "msl-curiosity" in line and "zhurong-nominal" in line


def test_every_command_function_is_thin():
    """Each verb's function (def through its last line) is at most 25 lines: parse, one call, render."""
    found = {}
    for f in sorted(CLI_DIR.glob("*.py")):
        for node in ast.walk(ast.parse(f.read_text())):
            if isinstance(node, ast.FunctionDef) and any(
                    isinstance(d, ast.Call) and getattr(d.func, "id", "") == "verb" for d in node.decorator_list):
                d = node.decorator_list[0]
                name = d.args[0].value if d.args else node.name
                found[name] = (f.name, node.end_lineno - node.lineno + 1)
    assert set(found) == set(VERBS)
    fat = {k: v for k, v in found.items() if v[1] > 25}
    assert not fat, fat


def test_a_refused_pick_prints_its_refusal_not_an_empty_table(mini_runs, tmp_path):
    ws = tmp_path / "A"
    shutil.copytree(mini_runs["root"] / "A", ws, ignore=shutil.ignore_patterns(".lock"))
    r = _run("pick", ws, "--dom-px", 0, 0, "--id", "corner")
    assert r.exit_code == 3 and "refused" in r.stderr and "corner" in r.stderr
    assert "picked ->" not in r.stdout
    r = _run("pick", ws, "--site", *mini_runs["A"].sheet["commands"][0]["target"]["site_ned_m"][:2], "--id", "again")
    assert r.exit_code == 0 and "picked ->" in r.stdout


#: option names whose meaning differs between verbs, each with the reason (the rest: one meaning per name)
NAME_EXCEPTIONS = {
    "--out": "what each verb writes",
    "--rerun-from": "the stages of the verb's part of the day",
    "--block": "aim: every target given; run: the targets without their own block",
    "--force": "sample: rebuild the cache (the day's verbs: accept thin DEM support)",
    "--frames": "simulate: a flag, write them; calibrate: the folders to read",
    "--name": "calibrate: the new config's name; spice: a frame's SPICE name",
    "--station": "simulate needs a synthetic one (with truth/)",
    "--id": "import-pair: the station archive's id (the other verbs: the single target's)",
}


def test_one_meaning_per_option_name():
    """The same option name on two verbs has the same help up to its default (a parenthesis or a colon)."""
    meaning = {}
    for verb, cmd in VERBS.items():
        for p in _options(cmd):
            if p.name == "help" or p.opts[0] in NAME_EXCEPTIONS:
                continue
            core = re.split(r" \(|: ", p.help or "")[0]
            meaning.setdefault(p.opts[0], {})[verb] = core
    split = {o: v for o, v in meaning.items() if len(set(v.values())) > 1}
    assert not split, split


def test_one_request_rebuild_for_handoff_replay_and_the_page(mini_runs, tmp_path):
    """day.rebased_request keeps everything recorded (the --block too) but what is changed; no other module
    rebuilds a request field by field from a recorded one."""
    from pipeline.app.day import rebased_request, recorded_request

    rec = recorded_request(mini_runs["root"] / "A").model_copy(update={"block": (1, 1), "until": "dem"})
    req = rebased_request(rec, until="report", handoff=["x"])
    assert req.block == (1, 1) and req.until == "report" and req.handoff == ["x"]
    assert req.model_dump(exclude={"until", "handoff"}) == rec.model_dump(exclude={"until", "handoff"})
    with pytest.raises(TypeError):
        rebased_request(rec, blok=(1, 1))
    root = Path(__file__).resolve().parents[1]
    for f in [*(root / "pipeline").rglob("*.py"), *(root / "stages").rglob("*.py")]:
        for node in ast.walk(ast.parse(f.read_text())):
            if isinstance(node, ast.Call) and getattr(node.func, "id", "") == "make_request" and node.args:
                assert not isinstance(node.args[0], ast.Attribute), f"{f}:{node.lineno}: use day.rebased_request"
