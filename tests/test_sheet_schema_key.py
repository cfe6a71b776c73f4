"""The sheet stage's key covers the sheet's JSON schema file (a data file its code reads): a copy of the code
with the schema edited finds the sheet (and the report after it) stale, nothing before it."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys

from tests.conftest import REPO

SCRIPT = r"""
import json, sys
from pathlib import Path
from pipeline.app.day import day_status
from pipeline.products.sheet import SCHEMA_PATH

out = {}
_, states = day_status(sys.argv[1])
out["before"] = {s.name: s.status for s in states}
SCHEMA_PATH.write_text(SCHEMA_PATH.read_text() + "\n")  # still the same JSON: only its bytes differ
_, states = day_status(sys.argv[1])
out["after"] = {s.name: s.status for s in states}
out["schema"] = str(SCHEMA_PATH)
print(json.dumps(out))
"""


def test_editing_the_sheet_schema_makes_the_sheet_stale(mini_runs, tmp_path):
    code = tmp_path / "code"
    for d in ("pipeline", "stages", "configs"):
        shutil.copytree(REPO / d, code / d, ignore=shutil.ignore_patterns("__pycache__"))
    env = {**os.environ, "PYTHONPATH": str(code)}
    r = subprocess.run([sys.executable, "-c", SCRIPT, str(mini_runs["root"] / "A")], cwd=code, env=env,
                       capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    res = json.loads(r.stdout.strip().splitlines()[-1])
    assert res["schema"].startswith(str(code))  # the copy's schema was edited, never the repository's
    assert {n for n, s in res["before"].items() if s not in ("fresh", "skipped")} == set()
    assert {n for n, s in res["after"].items() if s not in ("fresh", "skipped")} == {"sheet", "report"}, res["after"]
