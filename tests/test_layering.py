"""The layers of the code, as contracts per package (the folder tree is the architecture).

``pipeline.app`` (the CLI, the day's wiring, the page) sits on ``stages`` (the day's stages, one package each) and
``pipeline.tools`` (offline tools); both sit on the core, whose subpackages are ordered below.  Every import a module
makes when it runs counts, at module level or inside a function; ``if TYPE_CHECKING:`` blocks do not (annotations).
"""

from __future__ import annotations

import ast
import functools
from pathlib import Path

from tests.conftest import REPO

CORE = ["errors", "files", "run", "geometry", "cameras", "stereo", "inputs", "rover", "formats", "pointing", "products",
        "traverse"]
# what each core package may import (besides itself and the version string of ``pipeline``)
CORE_ALLOWED = {
    "errors": set(),
    "files": {"errors"},
    "run": {"errors", "files"},
    "geometry": {"errors"},
    "cameras": {"errors", "geometry"},
    "stereo": {"errors", "geometry", "cameras"},
    "inputs": {"errors", "files", "geometry"},
    "rover": {"errors", "files", "run", "geometry", "cameras", "inputs"},
    "formats": {"errors", "files", "geometry", "rover"},
    "pointing": {"errors", "geometry", "cameras", "inputs", "rover"},
    "products": set(CORE) - {"products", "traverse"},
    "traverse": set(CORE) - {"traverse"},  # the whole core (below products, and products)
}


def unit_of(module: str) -> str | None:
    """The unit a module belongs to: a core package, ``stages.X``, ``tools.X``, ``app``, ``pipeline`` (the
    package's own ``__init__``) or None outside the project."""
    p = module.split(".")
    if p[0] == "stages":
        return "stages" if len(p) == 1 else f"stages.{p[1]}"
    if p[0] != "pipeline":
        return None
    if len(p) == 1:
        return "pipeline"
    if p[1] == "tools":
        return "tools" if len(p) == 2 else f"tools.{p[2]}"
    return p[1]


def module_of(path: Path) -> str:
    parts = list(path.relative_to(REPO).with_suffix("").parts)
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def _type_checking(node: ast.If) -> bool:
    t = node.test
    return (isinstance(t, ast.Name) and t.id == "TYPE_CHECKING") or \
        (isinstance(t, ast.Attribute) and t.attr == "TYPE_CHECKING")


def runtime_imports(path: Path) -> set[str]:
    """Every module ``path`` imports when it runs (``from a import b`` counts as a and, if it is one, a.b)."""
    module = module_of(path)
    is_pkg = path.name == "__init__.py"
    out: set[str] = set()

    def visit(node):
        for child in ast.iter_child_nodes(node):
            if isinstance(child, ast.If) and _type_checking(child):
                for sub in child.orelse:
                    visit(sub)
                continue
            if isinstance(child, ast.Import):
                out.update(a.name for a in child.names)
            elif isinstance(child, ast.ImportFrom):
                if child.level:
                    base = module.split(".") if is_pkg else module.split(".")[:-1]
                    base = base[: len(base) - (child.level - 1)]
                    target = ".".join(base + ([child.module] if child.module else []))
                else:
                    target = child.module or ""
                subs = {f"{target}.{a.name}" for a in child.names}
                named = subs & known_modules()
                out.update(named or {target})  # ``from pkg import module`` imports that module (and pkg, its parent)
                if len(named) < len(subs):
                    out.add(target)
            visit(child)

    visit(ast.parse(path.read_text()))
    return out


def known_modules() -> set[str]:
    return set(project_modules())


def project_files() -> list[Path]:
    return sorted([*(REPO / "pipeline").rglob("*.py"), *(REPO / "stages").rglob("*.py")])


@functools.lru_cache(maxsize=None)
def _modules() -> tuple:
    return tuple((module_of(f), f) for f in project_files())


def project_modules() -> dict[str, Path]:
    return dict(_modules())


def allowed(src: str, dst: str) -> bool:
    """May unit ``src`` import unit ``dst``?"""
    if dst in (src, "pipeline") or dst is None:
        return True
    if src in CORE:
        return dst in CORE_ALLOWED[src]
    if src.startswith("stages.") or src.startswith("tools."):
        return dst in CORE  # never another stage or tool, never the app
    if src == "app":
        return True
    return src in ("pipeline", "stages", "tools") and False


def test_every_import_follows_the_layer_contracts():
    mods = project_modules()
    bad = []
    for mod, f in mods.items():
        src = unit_of(mod)
        for target in runtime_imports(f):
            dst = unit_of(target)
            if dst is None or (target not in mods and dst != unit_of(target.rpartition(".")[0] or target)):
                continue
            if target not in mods and target.rpartition(".")[0] not in mods:
                continue
            if not allowed(src, dst):
                bad.append(f"{f.relative_to(REPO)} ({src}) imports {target} ({dst})")
    assert not bad, "\n".join(sorted(set(bad)))


def test_the_contracts_catch_an_upward_import(tmp_path):
    """The rule itself, on hand-made cases: a core package importing a stage, a stage another stage, a tool the app."""
    assert not allowed("geometry", "cameras") and allowed("cameras", "geometry")
    assert not allowed("files", "run") and allowed("run", "files")
    assert not allowed("stages.aim", "stages.pick") and allowed("stages.aim", "pointing")
    assert not allowed("tools.simulator", "app") and not allowed("tools.simulator", "stages.terrain")
    assert not allowed("products", "stages.aim") and allowed("app", "stages.aim")
    assert not allowed("products", "traverse") and allowed("traverse", "products")


def test_no_import_cycle_between_modules():
    """The project's modules form a DAG (runtime imports, lazy ones included; a package's ``__init__`` counts as
    imported by its submodules only where they import it by name)."""
    mods = project_modules()
    graph = {m: {t for t in runtime_imports(f) if t in mods and t != m} for m, f in mods.items()}
    state: dict[str, int] = {}
    cycles = []

    def dfs(m, stack):
        state[m] = 1
        stack.append(m)
        for t in sorted(graph[m]):
            if state.get(t) == 1:
                cycles.append(" -> ".join(stack[stack.index(t):] + [t]))
            elif t not in state:
                dfs(t, stack)
        stack.pop()
        state[m] = 2

    for m in sorted(graph):
        if m not in state:
            dfs(m, [])
    assert not cycles, "\n".join(cycles)


def test_every_package_says_what_belongs_there_and_what_it_may_import():
    missing = []
    for init in sorted([*(REPO / "pipeline").rglob("__init__.py"), *(REPO / "stages").rglob("__init__.py")]):
        doc = ast.get_docstring(ast.parse(init.read_text())) or ""
        if "static" in init.parts:
            continue
        if len(doc) < 40 or "import" not in doc.lower():
            missing.append(str(init.relative_to(REPO)))
    assert not missing, "packages without a docstring that states their contents and imports: " + ", ".join(missing)


def test_every_core_package_has_a_contract():
    on_disk = {p.name for p in (REPO / "pipeline").iterdir() if (p / "__init__.py").is_file()} - {"app", "tools"}
    on_disk |= {p.stem for p in (REPO / "pipeline").glob("*.py") if p.stem != "__init__"}
    assert on_disk == set(CORE), on_disk ^ set(CORE)
