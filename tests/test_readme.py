"""The README cannot go stale: it stays short, every command line in it parses against the CLI as it is
(the verb exists, every option and argument is accepted), and every verb of the CLI is in its table."""

from __future__ import annotations

import re
import shlex

import typer
from typer import _click as click  # the click that typer bundles (its exceptions are its own)

from pipeline.app.cli import app
from tests.conftest import REPO

README = REPO / "README.md"


def _group() -> click.Group:
    return typer.main.get_command(app)


def command_lines() -> list[list[str]]:
    """Every ``mastaim ...`` command of the README's code blocks, as argv (comments dropped)."""
    out, block = [], False
    for line in README.read_text().splitlines():
        if line.startswith("```"):
            block = not block
            continue
        m = re.match(r"^\s*(?:\.venv/bin/)?mastaim\s+(.*)$", line) if block else None
        if m:
            out.append(shlex.split(m.group(1), comments=True))
    return out


def test_the_readme_is_short():
    n = len(README.read_text().splitlines())
    assert 0 < n <= 300, n


def test_every_readme_command_parses_against_the_cli():
    group, lines = _group(), command_lines()
    assert len(lines) >= 8, lines
    for argv in lines:
        cmd = group.get_command(click.Context(group), argv[0])
        assert cmd is not None, f"README names no such verb: {argv[0]}"
        try:
            cmd.make_context(argv[0], argv[1:])
        except click.exceptions.BadParameter as exc:  # a path that does not exist yet is not the README's fault
            assert "does not exist" in str(exc), (argv, exc)
        except click.UsageError as exc:
            raise AssertionError(f"README command does not parse: mastaim {shlex.join(argv)}: {exc}") from None


def test_every_verb_is_in_the_readme_table_and_the_table_names_only_verbs():
    text = README.read_text()
    table = [row for row in text.splitlines() if row.startswith("| `mastaim ")]
    named = {v for row in table for v in re.findall(r"`mastaim ([a-z-]+)", row)}
    verbs = set(_group().list_commands(click.Context(_group())))
    assert named and named <= verbs, named - verbs
    assert verbs <= named, f"verbs missing from the README's table: {sorted(verbs - named)}"
