"""The bad-input corpus through the CLI: exit 2 or 3, one line naming the file and field (or the option),
no traceback, no sheet, the workspace and the archive byte-identical, nothing written outside --out.

Every case runs in its own process (``forkrun``: forked after the imports, so a case costs its own work
only), in a sandbox folder that is its working directory.  The whole sandbox (station copies, workspace
copies, input files, the place ``--out`` names) is fingerprinted before and after: for a bad input it must
not change at all (only a workspace lock may appear when a write fails mid-run, and then every earlier file
is still there, unchanged).
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from tests.bad_inputs.cases import CASES, by_id, counts, verbs
from tests.bad_inputs.sandbox import Sandbox, fingerprint
from tests.conftest import REPO

CHUNK = 25
_IDS = [c.id for c in CASES]
_RESULTS: dict[str, dict] = {}
_PREPARED: dict[str, tuple] = {}


def _chunk_of(case_id: str) -> list[str]:
    i = _IDS.index(case_id)
    return _IDS[i - i % CHUNK: i - i % CHUNK + CHUNK]


def _run_chunk(ids: list[str], root: Path, build: Path, runs: Path) -> None:
    cases = by_id()
    todo = []
    for cid in ids:
        sb = Sandbox(root / cid, build, runs)
        spec = cases[cid].make(sb)
        spec.argv = [str(a) for a in spec.argv]
        _PREPARED[cid] = (sb, spec, fingerprint(sb.root))
        todo.append({"id": cid, "argv": spec.argv, "cwd": str(sb.root), "fsize_limit": spec.fsize_limit})
    cf, rf = root / f"cases-{ids[0]}.json", root / f"results-{ids[0]}.json"
    cf.write_text(json.dumps(todo))
    env = {**os.environ, "PYTHONPATH": str(REPO), "COLUMNS": "400"}
    r = subprocess.run([sys.executable, "-m", "tests.bad_inputs.forkrun", str(cf), str(rf)], cwd=REPO, env=env,
                       capture_output=True, text=True, timeout=1800)
    assert r.returncode == 0, r.stderr[-3000:]
    for res in json.loads(rf.read_text()):
        _RESULTS[res["id"]] = res


@pytest.fixture(scope="module")
def corpus_root(tmp_path_factory):
    return tmp_path_factory.mktemp("bad_inputs")


def test_the_corpus_covers_every_class_and_verb():
    c = counts()
    assert len(CASES) >= 80
    assert set(c) == {"size_alias_depth", "duplicate_keys", "types_ranges", "ids_paths", "output_locations",
                      "where_messages", "impossible_targets", "foreign_archives", "cli_options"}
    assert min(c.values()) >= 3
    assert verbs() >= {"aim", "rover", "terrain", "pick", "run", "handoff", "status", "simulate", "replay"}


@pytest.mark.parametrize("case_id", _IDS)
def test_bad_input(case_id, corpus_root, mini_build, mini_runs):
    if case_id not in _RESULTS:
        _run_chunk([c for c in _chunk_of(case_id) if c not in _RESULTS], corpus_root, mini_build, mini_runs["root"])
    sb, spec, before = _PREPARED[case_id]
    res = _RESULTS[case_id]
    out, errs = res["stdout"], res["stderr"]
    assert res["code"] in spec.codes, (res["code"], errs[-2000:], out[-500:])
    assert "Traceback" not in errs + out, errs
    lines = [ln for ln in errs.splitlines() if ln.strip()]
    if res["code"] == 2:
        error_lines = [ln for ln in lines if ln.startswith("error: ")]
        assert len(error_lines) == 1, lines
        if not spec.stages_may_run:
            assert lines == error_lines, lines  # one line, nothing else
        else:
            assert lines[-1] == error_lines[0], lines
        line = error_lines[0]
        assert len(line) < 700, line
        for n in spec.needles:
            assert n in line, (n, line)
        assert not out.strip(), out  # no sheet, no table on stdout
    else:  # exit 3: a refusal naming the target and the check, no sheet file anywhere
        assert any(all(n in ln for n in spec.needles) for ln in lines), lines
    after = fingerprint(sb.root)
    new = set(after) - set(before)
    assert new <= set(spec.allow_new), sorted(new)[:10]
    changed = {k: (before[k], after.get(k)) for k in before if after.get(k) != before[k]}
    assert not changed, list(changed.items())[:5]
    for c in spec.canaries:
        assert not Path(c).exists(), c
