"""Every YAML/JSON file the program reads goes through the one strict loader (pipeline/files/strict_io.py):
a grep of pipeline/ and stages/ for other parsers, with the few reads of the program's own caches and records
listed with their reason."""

from __future__ import annotations

import re

from tests.conftest import REPO

PARSERS = re.compile(r"\b(yaml\.(safe_)?load|yaml\.full_load|json\.load|json\.loads)\(")
# (file, the text on the line): reads that are not of an input file
ALLOWED = {
    ("pipeline/files/strict_io.py", ""): "the strict loader itself",
    ("pipeline/app/day.py", "json.loads(request.model_dump_json())"): "a validated model's own dump, not a file",
    ("pipeline/tools/simulator/scenario.py", "json.loads(terrain.params.model_dump_json())"): "a model's own dump",
    ("pipeline/products/sheet.py", "SCHEMA_PATH"): "the package's own JSON Schema",
    ("pipeline/formats/pds3.py", "json.loads(cf.read_text())"): "the parsed-label cache (keyed by the label's sha256; "
                                                              "a damaged entry is re-parsed)",
    ("pipeline/run/codehash.py", "json.loads(f.read_text"): "the code-key cache beside the bytecode (keyed by sha256)",
    ("pipeline/run/lock.py", "json.loads(raw)"): "the lock file's holder line, shown in a message only",
    ("pipeline/app/server/session.py", "json.loads(raw)"): "the lock file's holder line, shown in a message only",
    ("pipeline/inputs/catalogue.py", "json.loads(r["): "JSON columns of the catalogue's own SQLite rows",
}
# reads still to move to the strict loader, by the work that owns the file now (empty when done)
PENDING = {
}


def stray_reads() -> list[tuple[str, str]]:
    out = []
    for f in sorted([*(REPO / "pipeline").rglob("*.py"), *(REPO / "stages").rglob("*.py")]):
        rel = str(f.relative_to(REPO))
        for line in f.read_text().splitlines():
            if PARSERS.search(line) and not line.lstrip().startswith("#"):
                if any(rel == a and text in line for a, text in ALLOWED) or any(rel == a and t in line for a, t in PENDING):
                    continue
                out.append((rel, line.strip()))
    return out


def test_no_yaml_or_json_file_is_read_past_the_strict_loader():
    assert not stray_reads(), "\n".join(f"{f}: {line}" for f, line in stray_reads())


def test_the_grep_finds_a_stray_read(tmp_path, monkeypatch):
    """The check itself: a module that parses a file with yaml.safe_load is reported."""
    import tests.test_strict_loading as me

    fake = tmp_path / "pipeline" / "x.py"
    fake.parent.mkdir(parents=True)
    fake.write_text("import yaml\nd = yaml.safe_load(open('a.yaml').read())\n")
    (tmp_path / "stages").mkdir()
    monkeypatch.setattr(me, "REPO", tmp_path)
    assert me.stray_reads() == [("pipeline/x.py", "d = yaml.safe_load(open('a.yaml').read())")]
