"""Where a stage's products lie is said once, in pipeline/products/artifacts.py (and the workspace's folder
layout in pipeline/run/workspace.py): the app, the page and the tools ask them, never spell `stages/<name>/`."""

from __future__ import annotations

import re

from tests.conftest import REPO

SPELLED = re.compile(r"""(stages/(stereo|cloud|dem|features|pick|displacement|aim|sheet|report)\b|["']stages["']\s*/)""")
ALLOWED = {("pipeline/app/replay.py", "dest / \"stages\" / st.name"): "a replay copies a workspace's folders as they are"}


def spelled_paths(root=REPO) -> list[tuple[str, str]]:
    """(file, line) of every code line of pipeline/app and pipeline/tools that spells a stage's folder."""
    out = []
    for f in sorted([*(root / "pipeline" / "app").rglob("*.py"), *(root / "pipeline" / "tools").rglob("*.py")]):
        rel = str(f.relative_to(root))
        for line in f.read_text().splitlines():
            if SPELLED.search(line.split("#", 1)[0]) and not any(rel == a and t in line for a, t in ALLOWED):
                out.append((rel, line.strip()))
    return out


def test_the_app_and_the_tools_ask_products_where_a_stage_writes():
    assert not spelled_paths(), "\n".join(f"{f}: {line}" for f, line in spelled_paths())


def test_the_check_finds_a_spelled_path(tmp_path):
    f = tmp_path / "pipeline" / "app" / "x.py"
    f.parent.mkdir(parents=True)
    (tmp_path / "pipeline" / "tools").mkdir()
    f.write_text('p = ws / "stages" / "dem" / "dem.tif"\nq = f"{ws}/stages/report/report.md"\n')
    assert [line for _, line in spelled_paths(tmp_path)] == ['p = ws / "stages" / "dem" / "dem.tif"',
                                                              'q = f"{ws}/stages/report/report.md"']
