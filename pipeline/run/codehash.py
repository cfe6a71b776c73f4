"""Code versions computed from the code itself: a module and every project module it imports.

A stage's code key is the hash of the module that defines it and of every
``pipeline.*`` / ``stages.*`` module reachable from it through ``import``
statements (module level or inside functions), found by parsing the sources,
never from a hand-kept list.  Each module is hashed by its syntax tree with
docstrings removed, so a comment, a docstring or a reformatting changes no key,
while any change to what the code does changes the key of every stage that
uses that module.

Parsing a stage's whole closure again in every new process is the slow part;
so, like Python's own bytecode, each module's result is
kept where its bytecode is kept (``__pycache__/NAME.<cache tag>.codekey.json``
or under ``PYTHONPYCACHEPREFIX``; not written when ``sys.dont_write_bytecode`` is set), under the sha256 of the
source it came from and of this module: an entry is used only for those exact
bytes, parsed by this exact code.
"""

from __future__ import annotations

import ast
import contextlib
import hashlib
import importlib.util
import json
import os
import sys
from functools import lru_cache
from pathlib import Path

PROJECT_PACKAGES = ("pipeline", "stages")
# a cached result holds for the source bytes it came from, parsed by this very module (its own sha256)
_PARSER = hashlib.sha256(Path(__file__).read_bytes()).hexdigest()

#: The packages whose modules count, as ((top-level name, its folder), ...); None: the project's, found by import.
Roots = tuple[tuple[str, Path], ...] | None


def _is_project(name: str, roots: Roots = None) -> bool:
    tops = PROJECT_PACKAGES if roots is None else tuple(t for t, _ in roots)
    return name.split(".")[0] in tops


@lru_cache(maxsize=None)
def _package_root(top: str, roots: Roots = None) -> Path | None:
    if roots is not None:
        return dict(roots).get(top)
    spec = importlib.util.find_spec(top)  # imports only the (light) top-level package
    if spec is None or not spec.submodule_search_locations:
        return None
    return Path(list(spec.submodule_search_locations)[0])


@lru_cache(maxsize=None)
def _source_file(module: str, roots: Roots = None) -> Path | None:
    """The .py file of a project module (a package's __init__.py), found without importing it."""
    parts = module.split(".")
    if not _is_project(module, roots):
        return None
    root = _package_root(parts[0], roots)
    if root is None:
        return None
    base = root.joinpath(*parts[1:])
    for cand in (base / "__init__.py", base.with_suffix(".py")) if len(parts) > 1 else (root / "__init__.py",):
        if cand.is_file():
            return cand
    return None


def _resolve(module: str, is_package: bool, level: int, name: str | None) -> str:
    """The absolute module of ``from <level dots><name> import ...`` written in ``module``."""
    if level == 0:
        return name or ""
    parts = module.split(".")
    base = parts if is_package else parts[:-1]
    base = base[: len(base) - (level - 1)]
    return ".".join(base + ([name] if name else []))


def _strip_docstrings(tree: ast.AST) -> ast.AST:
    for node in ast.walk(tree):
        if isinstance(node, (ast.Module, ast.ClassDef, ast.FunctionDef, ast.AsyncFunctionDef)):
            body = node.body
            if body and isinstance(body[0], ast.Expr) and isinstance(getattr(body[0], "value", None), ast.Constant) \
                    and isinstance(body[0].value.value, str):
                node.body = body[1:] or [ast.Pass()]
    return tree


Parsed = tuple[str, tuple[tuple[str, int, tuple[str, ...]], ...]]


def _cache_file(path: Path) -> Path | None:
    """Where Python keeps the module's bytecode (``__pycache__``, or under ``PYTHONPYCACHEPREFIX``), with
    ``.codekey.json`` for ``.pyc``; None where this Python keeps no bytecode (no cache tag)."""
    try:
        pyc = Path(importlib.util.cache_from_source(str(path)))
    except NotImplementedError:
        return None
    return pyc.with_name(pyc.name.removesuffix(".pyc") + ".codekey.json")


def _read_cache(path: Path, source_sha256: str) -> Parsed | None:
    f = _cache_file(path)
    if f is None:
        return None
    try:
        c = json.loads(f.read_text(encoding="utf-8"))
        if c["parser"] == _PARSER and c["source_sha256"] == source_sha256:
            return c["digest"], tuple((m, int(lv), tuple(n)) for m, lv, n in c["imports"])
    except (OSError, ValueError, KeyError, TypeError):
        pass
    return None


def _write_cache(path: Path, source_sha256: str, parsed: Parsed) -> None:
    """Atomically (processes of a test suite share the folder); silently not at all where it cannot be written."""
    f = _cache_file(path)
    if sys.dont_write_bytecode or f is None:
        return
    tmp = f.with_name(f"{f.name}.{os.getpid()}.tmp")
    try:
        f.parent.mkdir(parents=True, exist_ok=True)
        tmp.write_text(json.dumps({"parser": _PARSER, "source_sha256": source_sha256, "digest": parsed[0],
                                   "imports": parsed[1]}), encoding="utf-8")
        os.replace(tmp, f)
    except OSError:
        with contextlib.suppress(OSError):  # a read-only tree: as Python's own bytecode, silently nothing
            tmp.unlink()


def _parse_source(source: bytes, filename: str) -> Parsed:
    tree = ast.parse(source, filename=filename)
    imports = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            imports += [(a.name, -1, ()) for a in node.names]  # level -1: a plain ``import a.b``
        elif isinstance(node, ast.ImportFrom):
            imports.append((node.module or "", node.level, tuple(a.name for a in node.names)))
    digest = hashlib.sha256(ast.dump(_strip_docstrings(tree), annotate_fields=False).encode()).hexdigest()
    return digest, tuple(imports)


_PARSED: dict[tuple[Path, str], Parsed] = {}  # this process's results, per (file, source sha256)


def _parse(path: Path) -> Parsed:
    """(digest of the docstring-free syntax tree, imports as (module, level, names)) of one source file;
    level -1 marks ``import module``, 0.. the dots of ``from ... import names``."""
    source = path.read_bytes()
    key = (path, hashlib.sha256(source).hexdigest())
    if key not in _PARSED:
        got = _read_cache(path, key[1])
        if got is None:
            got = _parse_source(source, str(path))
            _write_cache(path, key[1], got)
        _PARSED[key] = got
    return _PARSED[key]


def _module_info(module: str, roots: Roots = None):
    path = _source_file(module, roots)
    if path is None:
        return None
    digest, raw = _parse(path)
    is_package = path.name == "__init__.py"
    deps: set[str] = set()
    for name, level, names in raw:
        if level >= 0:
            base = _resolve(module, is_package, level, name)
            cands = [base] + [f"{base}.{n}" for n in names if n != "*"]
        else:
            cands = [name]
        for c in cands:
            if not c or not _is_project(c, roots):
                continue
            # importing a.b.c also runs a and a.b
            parts = c.split(".")
            for k in range(1, len(parts) + 1):
                sub = ".".join(parts[:k])
                if _source_file(sub, roots) is not None:
                    deps.add(sub)
    deps.discard(module)
    return digest, deps


def module_closure(root: str, packages: dict[str, Path] | None = None) -> dict[str, str]:
    """{module: digest} for ``root`` and every project module it imports, transitively.

    ``packages``: {top-level package: its folder} whose modules count (default: the project's ``pipeline`` and
    ``stages``, found by import); every import form counts: ``import a.b [as c]``, ``from a import b`` (b a module
    or a name in a), ``from . import b``, ``from .. import b``, ``from .b import c``."""
    roots: Roots = None if packages is None else tuple(sorted((k, Path(v)) for k, v in packages.items()))
    out: dict[str, str] = {}
    parts = root.split(".")
    todo = [".".join(parts[:k]) for k in range(1, len(parts))] + [root]  # importing a.b.c also runs a and a.b
    while todo:
        m = todo.pop()
        if m in out:
            continue
        info = _module_info(m, roots)
        if info is None:
            continue
        out[m] = info[0]
        todo.extend(sorted(info[1] - set(out)))
    return dict(sorted(out.items()))


def code_key(modules: dict[str, str]) -> str:
    return hashlib.sha256("\n".join(f"{m}={d}" for m, d in sorted(modules.items())).encode()).hexdigest()
