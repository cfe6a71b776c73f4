"""The code key's closure: every import form reaches the module it runs, on a hand-made package (tmp_path)."""

from __future__ import annotations

from pathlib import Path

import pytest

from pipeline.run.codehash import code_key, module_closure

#: pkg/<file>: source; every module does something of its own so that an edit changes its digest
FILES = {
    "__init__.py": "",
    "plain.py": "A = 1\n",
    "aliased.py": "A = 2\n",
    "frommod.py": "VALUE = 3\n",
    "dot.py": "A = 4\n",
    "updot.py": "A = 5\n",
    "lazy.py": "X = 6\n",
    "unused.py": "A = 7\n",
    "sub/__init__.py": "NAME_IN_SUB = 8\n",
    "sub/deep.py": "C = 9\n",
    "sub/leaf.py": "D = 10\n",
}

# (the import written in the module under test, where it is written, the modules it must add beyond that module
#  and the packages above it)
FORMS = {
    "import a.b": ("pkg/root.py", "import pkg.plain\n", {"pkg.plain"}),
    "import a.b as c": ("pkg/root.py", "import pkg.aliased as al\n", {"pkg.aliased"}),
    "from a import b (a module)": ("pkg/root.py", "from pkg import frommod\n", {"pkg.frommod"}),
    "from a.b import name": ("pkg/root.py", "from pkg.frommod import VALUE\n", {"pkg.frommod"}),
    "from a import name (of a package)": ("pkg/root.py", "from pkg.sub import NAME_IN_SUB\n", {"pkg.sub"}),
    "from . import b": ("pkg/root.py", "from . import dot\n", {"pkg.dot"}),
    "from .b import c (c a module)": ("pkg/root.py", "from .sub import deep\n", {"pkg.sub", "pkg.sub.deep"}),
    "from .b.c import name": ("pkg/root.py", "from .sub.deep import C\n", {"pkg.sub", "pkg.sub.deep"}),
    "from .. import b": ("pkg/sub/leaf2.py", "from .. import updot\n", {"pkg.sub", "pkg.updot"}),
    "from ..b import c": ("pkg/sub/leaf2.py", "from ..sub import leaf\n", {"pkg.sub", "pkg.sub.leaf"}),
    "from . import b (in a package __init__)": ("pkg/sub/__init__.py", "from . import deep\n", {"pkg.sub.deep"}),
    "import inside a function": ("pkg/root.py", "def f():\n    from .lazy import X\n    return X\n", {"pkg.lazy"}),
}

ROOT_OF = {"pkg/root.py": "pkg.root", "pkg/sub/leaf2.py": "pkg.sub.leaf2", "pkg/sub/__init__.py": "pkg.sub"}


def make_package(base: Path, where: str, source: str) -> Path:
    for rel, text in FILES.items():
        f = base / "pkg" / rel
        f.parent.mkdir(parents=True, exist_ok=True)
        f.write_text(text)
    f = base / where
    f.write_text(("NAME_IN_SUB = 8\n" if where.endswith("__init__.py") else "") + "import os\nimport json as js\n" + source)
    return base / "pkg"


@pytest.mark.parametrize("form", list(FORMS))
def test_every_import_form_is_in_the_closure_and_an_edit_there_changes_the_key(form, tmp_path):
    where, source, adds = FORMS[form]
    pkg = make_package(tmp_path, where, source)
    root = ROOT_OF[where]
    closure = module_closure(root, packages={"pkg": pkg})
    parents = {".".join(root.split(".")[:k]) for k in range(1, len(root.split(".")))}
    assert set(closure) == {root} | parents | adds  # no more (os, json, pkg.unused are not in it), no less
    before = code_key(closure)
    for m in sorted(adds):  # an edit of what the import brings in makes the key of the importer change
        f = pkg.joinpath(*m.split(".")[1:])
        f = f / "__init__.py" if f.is_dir() else f.with_suffix(".py")
        f.write_text(f.read_text() + "EDITED = True\n")
        after = code_key(module_closure(root, packages={"pkg": pkg}))
        assert after != before, m
        before = after


def test_the_untouched_module_changes_no_key(tmp_path):
    pkg = make_package(tmp_path, "pkg/root.py", "from . import dot\n")
    before = code_key(module_closure("pkg.root", packages={"pkg": pkg}))
    (pkg / "unused.py").write_text("A = 70\n")
    assert code_key(module_closure("pkg.root", packages={"pkg": pkg})) == before


def test_the_project_stages_see_the_fault_points_and_the_page_its_day_targets():
    """The two real closures the ``from . import module`` mutant missed (issue 34)."""
    from stages.terrain.stereo_stage import StereoStage

    assert "pipeline.run.faults" in StereoStage().code()
    page = module_closure("pipeline.app.server.session")
    assert any(m.endswith("day_targets") for m in page), sorted(page)
