"""Code versions computed from the code itself: a module and every project module it imports.

A stage's code key is the hash of the module that defines it and of every
``pipeline.*`` / ``stages.*`` module reachable from it through ``import``
statements (module level or inside functions), found by parsing the sources,
never from a hand-kept list.  Each module is hashed by its syntax tree with
docstrings removed, so a comment, a docstring or a reformatting changes no key,
while any change to what the code does changes the key of every stage that
uses that module.
"""

from __future__ import annotations

import ast
import hashlib
import importlib.util
from functools import lru_cache
from pathlib import Path

PROJECT_PACKAGES = ("pipeline", "stages")


def _is_project(name: str) -> bool:
    return name.split(".")[0] in PROJECT_PACKAGES


@lru_cache(maxsize=None)
def _package_root(top: str) -> Path | None:
    spec = importlib.util.find_spec(top)  # imports only the (light) top-level package
    if spec is None or not spec.submodule_search_locations:
        return None
    return Path(list(spec.submodule_search_locations)[0])


@lru_cache(maxsize=None)
def _source_file(module: str) -> Path | None:
    """The .py file of a project module (a package's __init__.py), found without importing it."""
    parts = module.split(".")
    if parts[0] not in PROJECT_PACKAGES:
        return None
    root = _package_root(parts[0])
    if root is None:
        return None
    base = root.joinpath(*parts[1:])
    for cand in (base / "__init__.py", base.with_suffix(".py")) if len(parts) > 1 else (root / "__init__.py",):
        if cand.is_file():
            return cand
    return None


def _resolve(module: str, is_package: bool, node: ast.ImportFrom) -> str:
    if node.level == 0:
        return node.module or ""
    parts = module.split(".")
    base = parts if is_package else parts[:-1]
    base = base[: len(base) - (node.level - 1)]
    return ".".join(base + ([node.module] if node.module else []))


def _strip_docstrings(tree: ast.AST) -> ast.AST:
    for node in ast.walk(tree):
        if isinstance(node, (ast.Module, ast.ClassDef, ast.FunctionDef, ast.AsyncFunctionDef)):
            body = node.body
            if body and isinstance(body[0], ast.Expr) and isinstance(getattr(body[0], "value", None), ast.Constant) \
                    and isinstance(body[0].value.value, str):
                node.body = body[1:] or [ast.Pass()]
    return tree


@lru_cache(maxsize=None)
def _parse(path: Path, mtime_ns: int) -> tuple[str, tuple[tuple[str, tuple[str, ...]], ...]]:
    """(digest of the docstring-free syntax tree, imports as (module, names)) of one source file."""
    tree = ast.parse(path.read_text(encoding="utf-8"), filename=str(path))
    imports = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            imports += [(a.name, ()) for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            imports.append((node, tuple(a.name for a in node.names)))
    digest = hashlib.sha256(ast.dump(_strip_docstrings(tree), annotate_fields=False).encode()).hexdigest()
    return digest, tuple(imports)


def _module_info(module: str):
    path = _source_file(module)
    if path is None:
        return None
    digest, raw = _parse(path, path.stat().st_mtime_ns)
    is_package = path.name == "__init__.py"
    deps: set[str] = set()
    for target, names in raw:
        if isinstance(target, ast.ImportFrom):
            base = _resolve(module, is_package, target)
            cands = [base] + [f"{base}.{n}" for n in names if n != "*"]
        else:
            cands = [target]
        for c in cands:
            if not c or not _is_project(c):
                continue
            # importing a.b.c also runs a and a.b
            parts = c.split(".")
            for k in range(1, len(parts) + 1):
                sub = ".".join(parts[:k])
                if _source_file(sub) is not None:
                    deps.add(sub)
    deps.discard(module)
    return digest, deps


def module_closure(root: str) -> dict[str, str]:
    """{module: digest} for ``root`` and every project module it imports, transitively."""
    out: dict[str, str] = {}
    todo = [root]
    while todo:
        m = todo.pop()
        if m in out:
            continue
        info = _module_info(m)
        if info is None:
            continue
        out[m] = info[0]
        todo.extend(sorted(info[1] - set(out)))
    return dict(sorted(out.items()))


def code_key(modules: dict[str, str]) -> str:
    return hashlib.sha256("\n".join(f"{m}={d}" for m, d in sorted(modules.items())).encode()).hexdigest()
