"""The README cannot go stale: every command in it runs, as written, on a fresh clone.

- **Runs**: every ``mastaim`` line of its code blocks and every runnable ``mastaim ...`` of its prose (inline
  code without placeholders), in the README's order, with ``.venv/bin/mastaim`` and the paths as written, in a
  copy of the checkout as a fresh clone has it (every file git tracks or would track, none it ignores: no
  sample build, no workspace; the checkout's ``.venv`` linked in, the copy's own code imported).  The one
  setting: ``MASTAIM_SAMPLE=mini`` (documented in the README), so that ``mastaim sample`` builds the tests'
  two small stations into the copy's ``sample_data/build`` and the guided day takes a minute instead of the
  full sample's many; every later line is the README's.  ``serve`` is started (on a free port, ``--port 0``,
  the one argument added: parallel runs must not collide on 8765), its page and ``/openapi.json`` fetched,
  then stopped.  A line must exit 0 unless its comment says ``(exit N ...)`` (the refusals of station A's
  day exit 3): no exit code is ignored.  Afterwards the paths the README names in the day's workspaces exist.
- **Parses**: the same lines, and every synopsis (a command with placeholders such as ``DIR``, and the rows
  of the command table): the verb exists, each option it names belongs to that verb, every value of a
  runnable line has its type (a path that does not exist yet is no reason to stop checking the rest).
- **Make**: ``make demo``, ``make test`` and ``make bench`` are not re-run inside the suite (``make test`` *is*
  the suite; ``make demo`` and ``make bench`` run the full sample for minutes): the targets must exist, and
  ``make -n demo`` must expand to the ``mastaim demo --out DIR`` whose folder the README names.
"""

from __future__ import annotations

import contextlib
import os
import re
import shlex
import shutil
import signal
import subprocess
import sys
import time
import urllib.request
from dataclasses import dataclass
from pathlib import Path

import pytest
import typer
from typer import _click as click  # the click that typer bundles (its exceptions are its own)

from pipeline.app.cli import app
from tests.conftest import REPO

README = REPO / "README.md"
#: the environment of the README's run (the README's guided day documents it)
README_ENV = {"MASTAIM_SAMPLE": "mini"}
#: README paths under ``WS/`` that a finished day does not hold, and why
NOT_AFTER_A_DAY = {"WS/.lock": "held only while a run writes the workspace",
                   "WS/day_targets.yaml": "written when a target is saved on the page"}
_CMD = re.compile(r"^((?:[A-Z_][A-Z0-9_]*=\S+\s+)*)((?:\.venv/bin/)?mastaim)\s+(.*)$")
_PLACEHOLDER = re.compile(r"^\[?[A-Z][A-Z0-9_]*(?:\.\.\.)?\]?$")  # DIR, WS..., [--previous WS]'s WS]
_OPTION = re.compile(r"(?<![\w-])--[a-z][a-z0-9-]*")


@dataclass
class Line:
    """One command of the README: where it stands, its environment prefix, argv (after ``mastaim``), the exit
    its comment expects, and whether it runs (``False``: a synopsis, e.g. ``mastaim import-pair LEFT RIGHT``)."""

    lineno: int
    env: dict
    argv: list[str]
    expect: int
    runs: bool
    text: str

    def __str__(self):
        return f"README.md:{self.lineno}: {self.text}"


def _spans(line: str) -> list[str]:
    return re.findall(r"`([^`]+)`", line)


def readme_commands() -> list[Line]:
    """Every ``mastaim`` command of the README in its order: code-block lines, then inline code in the prose
    (also when it wraps to the next line; not the command table's rows, which are synopses: see
    :func:`table_rows`)."""
    out, block, prose = [], False, []
    for n, raw in enumerate(README.read_text().splitlines(), 1):
        fence = raw.startswith("```")
        block = block != fence
        prose.append("" if block or fence or raw.startswith("|") else raw)
        if block and not fence:
            m = _CMD.match(raw.strip())
            if m:
                comment = raw.split("#", 1)[1] if "#" in raw else ""
                e = re.search(r"\(exit (\d)\b", comment)
                out.append(_line(n, m, int(e.group(1)) if e else 0, raw.strip()))
    text = "\n".join(prose)
    for span in re.finditer(r"`([^`]+)`", text):
        m = _CMD.match(" ".join(span.group(1).split()))
        if m and len(shlex.split(m.group(3))) > 1:  # `mastaim pick` alone names the verb, runs nothing
            out.append(_line(text.count("\n", 0, span.start()) + 1, m, 0, " ".join(span.group(1).split())))
    return sorted(out, key=lambda ln: ln.lineno)


def _line(n: int, m: re.Match, expect: int, text: str) -> Line:
    env = dict(kv.split("=", 1) for kv in m.group(1).split())
    argv = shlex.split(m.group(3), comments=True)
    runs = not any(_PLACEHOLDER.match(a) for a in argv[1:])
    return Line(n, env, argv, expect, runs, text)


def table_rows() -> list[tuple[int, str, list[str]]]:
    """The command table: (line, verb, the options the row names for it)."""
    rows = []
    for n, raw in enumerate(README.read_text().splitlines(), 1):
        if not raw.startswith("| `mastaim "):
            continue
        first = None
        for span in _spans(raw):
            m = re.match(r"^mastaim ([a-z-]+)", span)
            verb = m.group(1) if m else first
            first = first or verb
            rows.append((n, verb, _OPTION.findall(span)))
    return rows


# ------------------------------------------------------------------------------------------------ parsing
def _group() -> click.Group:
    return typer.main.get_command(app)


def _verb(name: str) -> click.Command:
    group = _group()
    cmd = group.get_command(click.Context(group), name)
    assert cmd is not None, f"README names no such verb: {name}"
    return cmd


@contextlib.contextmanager
def _paths_need_not_exist(cmd: click.Command):
    """Parse as if every path existed: the values after a path still get their types checked."""
    infos = [getattr(getattr(p, "type_descriptor", None), "parameter_info", None) for p in cmd.params]
    changed = [i for i in infos if getattr(i, "exists", False)]  # typer's path options and arguments
    for i in changed:
        i.exists = False
    try:
        yield
    finally:
        for i in changed:
            i.exists = True


def _option_names(cmd: click.Command) -> set[str]:
    return {o for p in cmd.params for o in (*p.opts, *p.secondary_opts)}


def test_the_readme_is_short():
    n = len(README.read_text().splitlines())
    assert 0 < n <= 300, n


def test_every_readme_command_parses_against_the_cli():
    lines = readme_commands()
    assert sum(ln.runs for ln in lines) >= 10 and any(not ln.runs for ln in lines), lines
    for ln in lines:
        cmd = _verb(ln.argv[0])
        unknown = set(_OPTION.findall(" ".join(ln.argv[1:]))) - _option_names(cmd)
        assert not unknown, f"{ln}: no such option of {ln.argv[0]}: {sorted(unknown)}"
        if not ln.runs:
            continue
        with _paths_need_not_exist(cmd):
            try:
                cmd.make_context(ln.argv[0], ln.argv[1:])
            except click.exceptions.UsageError as exc:
                raise AssertionError(f"{ln} does not parse: {exc.format_message()}") from None


def test_the_command_tables_options_belong_to_their_verbs():
    rows = table_rows()
    assert len(rows) >= 15, rows
    for n, verb, opts in rows:
        unknown = set(opts) - _option_names(_verb(verb))
        assert not unknown, f"README.md:{n}: `mastaim {verb}` has no option {sorted(unknown)}"


@pytest.mark.parametrize("old, new, error", [
    ("--previous ws/A", "--prev ws/A", "no such option of run.*--prev"),
    # a value after paths that do not exist yet (ws/A, my-rover.yaml) is still type-checked
    ("--rover my-rover.yaml --out replay", "--rover my-rover.yaml --out replay --jobs two",
     "replay.*--jobs two.*does not parse.*--jobs")])
def test_a_broken_readme_command_is_caught(monkeypatch, tmp_path, old, new, error):
    """The parse check is not blind: the README with one option renamed, or one value mistyped, fails it."""
    text = README.read_text()
    assert old in text
    broken = tmp_path / "README.md"
    broken.write_text(text.replace(old, new, 1))
    monkeypatch.setattr(sys.modules[__name__], "README", broken)
    with pytest.raises(AssertionError, match=error):
        test_every_readme_command_parses_against_the_cli()


def test_every_verb_is_in_the_readme_table_and_the_table_names_only_verbs():
    text = README.read_text()
    table = [row for row in text.splitlines() if row.startswith("| `mastaim ")]
    named = {v for row in table for v in re.findall(r"`mastaim ([a-z-]+)", row)}
    verbs = set(_group().list_commands(click.Context(_group())))
    assert named and named <= verbs, named - verbs
    assert verbs <= named, f"verbs missing from the README's table: {sorted(verbs - named)}"


# ------------------------------------------------------------------------------------------------ make
def _make_n(target: str) -> str:
    r = subprocess.run(["make", "-n", target], cwd=REPO, capture_output=True, text=True, timeout=60)
    assert r.returncode == 0, f"make -n {target}: {r.stderr[-400:]}"
    return r.stdout


@pytest.mark.skipif(shutil.which("make") is None, reason="make is not installed")
def test_the_make_targets_the_readme_names_exist_and_make_demo_runs_the_demo_verb():
    text = README.read_text()
    targets = set(re.findall(r"(?m)^make ([a-z-]+)", text)) | set(re.findall(r"`make ([a-z-]+)", text))
    assert {"demo", "test", "bench"} <= targets, targets
    for t in sorted(targets):
        _make_n(t)
    demo = [ln for ln in _make_n("demo").splitlines() if re.search(r"(^|\s)\.venv/bin/mastaim demo\b", ln)]
    assert len(demo) == 1, _make_n("demo")
    argv = shlex.split(demo[0].split(".venv/bin/mastaim", 1)[1])
    _verb(argv[0]).make_context(argv[0], argv[1:])
    out = argv[argv.index("--out") + 1]
    assert f"`{out.rstrip('/')}/`" in text, f"the README does not say that make demo writes into {out}/"
    assert "pytest" in _make_n("test") and "benchmarks/run_all.py" in _make_n("bench")


# ------------------------------------------------------------------------------------------------ running
def _fresh_clone(dest: Path) -> Path:
    """The checkout's files as a clone of it would hold them once committed (tracked and untracked, not
    ignored: no builds, no workspaces, no bytecode), and its .venv linked in."""
    r = subprocess.run(["git", "ls-files", "-z", "--cached", "--others", "--exclude-standard"], cwd=REPO,
                       capture_output=True, timeout=60)
    if r.returncode != 0:
        pytest.skip(f"not a git checkout: {r.stderr.decode()[-200:]}")
    for rel in filter(None, r.stdout.decode().split("\0")):
        src = REPO / rel
        if src.is_file() and not src.is_symlink():
            (dest / rel).parent.mkdir(parents=True, exist_ok=True)
            shutil.copy2(src, dest / rel)
    (dest / ".venv").symlink_to(REPO / ".venv")
    return dest


def _serve(ln: Line, cwd: Path, env: dict) -> None:
    """Start the page as the README says (on a free port), fetch it and its API description, stop it."""
    p = subprocess.Popen([str(cwd / ".venv/bin/mastaim"), *ln.argv, "--port", "0"], cwd=cwd, env=env, text=True,
                         stdout=subprocess.PIPE, stderr=subprocess.STDOUT, start_new_session=True)
    seen = []
    try:
        deadline = time.monotonic() + 120
        url = None
        while url is None and time.monotonic() < deadline:
            out = p.stdout.readline()
            if not out and p.poll() is not None:
                break
            seen.append(out)
            m = re.search(r"serving on (http://\S+/)", out)
            url = m.group(1) if m else None
        assert url, f"{ln}: the page did not start: {''.join(seen)[-800:]}"
        with urllib.request.urlopen(url, timeout=30) as r:
            page = r.read().decode()
        assert r.status == 200 and "<html" in page.lower(), f"{ln}: {url} -> {r.status}"
        with urllib.request.urlopen(url + "openapi.json", timeout=30) as r:
            assert r.status == 200 and b'"paths"' in r.read(), f"{ln}: {url}openapi.json -> {r.status}"
    finally:
        if p.poll() is None:
            os.killpg(p.pid, signal.SIGINT)  # Ctrl-C, as the page says
            try:
                p.wait(timeout=30)
            except subprocess.TimeoutExpired:
                os.killpg(p.pid, signal.SIGKILL)
                p.wait()
    rest = p.stdout.read() if p.stdout and not p.stdout.closed else ""
    assert p.returncode == 0, f"{ln}: Ctrl-C stopped it with exit {p.returncode}: {(''.join(seen) + rest)[-800:]}"


def _run(ln: Line, cwd: Path, env: dict) -> float:
    t0 = time.perf_counter()
    if ln.argv[0] == "serve":
        _serve(ln, cwd, env)
    else:
        r = subprocess.run([str(cwd / ".venv/bin/mastaim"), *ln.argv], cwd=cwd, env={**env, **ln.env},
                           capture_output=True, text=True, timeout=900)
        assert r.returncode == ln.expect, (
            f"{ln}\n  exited {r.returncode}, the README expects {ln.expect}\n"
            f"  stderr: {r.stderr[-1500:]}\n  stdout: {r.stdout[-1500:]}")
    return time.perf_counter() - t0


@pytest.fixture(scope="module")
def readme_day(tmp_path_factory):
    """Every runnable README command, in order, on a fresh clone (the first failure stops the day: later
    lines use its products)."""
    if not (REPO / ".venv" / "bin" / "mastaim").exists():
        pytest.skip("no .venv/bin/mastaim in the checkout (make setup makes it)")
    clone = _fresh_clone(tmp_path_factory.mktemp("readme") / "mastaim")
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONDONTWRITEBYTECODE", "MASTAIM_SAMPLE")}
    env.update(README_ENV, PYTHONPATH=str(clone))  # the clone's code, not the checkout's
    lines = [ln for ln in readme_commands() if ln.runs]
    return clone, [(ln, _run(ln, clone, env)) for ln in lines]


@pytest.mark.slow
def test_every_readme_command_runs_on_a_fresh_clone(readme_day):
    clone, done = readme_day
    verbs = [ln.argv[0] for ln, _ in done]
    for v in ("sample", "run", "status", "serve", "simulate", "spice", "calibrate", "replay", "rover"):
        assert v in verbs, (v, verbs)
    assert (clone / "sample_data" / "build" / "A" / "station.yaml").exists()


@pytest.mark.slow
def test_the_paths_the_readme_names_exist_after_its_day(readme_day):
    """The outputs the README names: under the day's ``--out`` folders (``ws/A/sheet.txt``), and what "What a
    workspace holds" lists (``WS/...``, ``stages/dem/``, ``dem.tif``: in station A's workspace, or the
    checkout's own files such as the sheet's schema)."""
    clone, _ = readme_day
    text = README.read_text()
    outs = {ln.argv[ln.argv.index("--out") + 1] for ln in readme_commands() if ln.runs and "--out" in ln.argv}
    named = {s for s in re.findall(r"`([^`\s]+)`", text) if any(s == o or s.startswith(o + "/") for o in outs)}
    missing = sorted(p for p in named if not (clone / p).exists())
    section = text.split("## What a workspace holds", 1)[1].split("\n## ", 1)[0]
    listed = {s for s in re.findall(r"`([^`\s<>]+)`", section.replace("\n", " "))
              if re.fullmatch(r"[\w./-]+(\.(json|txt|sqlite|tif|ply|md|yaml|png)|/)", s) and s not in NOT_AFTER_A_DAY}
    ws = clone / "ws" / "A"
    for s in sorted(listed):
        rel = s.removeprefix("WS/")
        if not ((ws / rel).exists() or (clone / rel).exists() or ("/" not in rel and any(ws.rglob(rel)))):
            missing.append(f"WS/{rel}")
    assert len(named) >= 3 and len(listed) >= 8, (named, listed)
    assert not missing, f"the README names these paths, its day did not write them: {missing}"
