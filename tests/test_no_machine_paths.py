"""No file of the project names a path of one machine: ../shared is found beside the checkout (REPO.parent)."""

from __future__ import annotations

import re
import subprocess
import sys

from tests.conftest import REPO

#: an absolute path into a home, root's home or this machine's /work (not a URL, not a relative path)
MACHINE_PATH = re.compile(r"(?<![\w.:/~-])/(?:work|root|home|Users)/[\w.-]")
SCANNED = ("benchmarks", "tests", "pipeline", "stages", "configs", ".ci", "Makefile", "pyproject.toml")
TEXT = {".py", ".yaml", ".yml", ".toml", ".cfg", ".ini", ".sh", ".json", ".md", ".txt", ""}


def machine_paths() -> list[str]:
    files = subprocess.run(["git", "ls-files", "--", *SCANNED], cwd=REPO, capture_output=True, text=True,
                           check=True).stdout.split()
    hits = []
    for rel in files:
        f = REPO / rel
        if f.suffix not in TEXT or not f.is_file() or f.stat().st_size > 2_000_000:
            continue
        for i, line in enumerate(f.read_text(errors="replace").splitlines(), 1):
            if MACHINE_PATH.search(line) and rel != "tests/test_no_machine_paths.py":
                hits.append(f"{rel}:{i}: {line.strip()[:100]}")
    return hits


def test_the_pattern_finds_machine_paths_and_nothing_else():
    assert all(MACHINE_PATH.search(s) for s in ('Path("/work/shared/real")', "x = '/root/.cache'", " /home/u/a"))
    assert not any(MACHINE_PATH.search(s) for s in ("REPO.parent / 'shared'", "https://h.org/home/x", "../work/a",
                                                     "a/work/b", "~/work/x", "/tmp/x"))


def test_no_project_file_names_a_machine_path():
    hits = machine_paths()
    assert not hits, "\n".join(hits)


def test_the_real_cameras_bench_says_in_one_line_when_shared_is_missing(tmp_path, monkeypatch):
    sys.path.insert(0, str(REPO))
    from benchmarks import bench_real_cameras as bench

    assert bench.LABELS == REPO.parent / "shared" / "real" / "msl_navcam"
    monkeypatch.setattr(bench, "LABELS", tmp_path / "shared" / "real" / "msl_navcam")
    import contextlib
    import io

    err = io.StringIO()
    with contextlib.redirect_stderr(err):
        assert bench.main() == 2
    assert err.getvalue().count("\n") == 1 and str(tmp_path / "shared") in err.getvalue()
