"""The one strict loading path for every YAML/JSON input (SPEC §3, §8, §10): ``load_model(path, Model)``.

Every file the program reads (rover configs, station.yaml, navcam.yaml,
targets files, settings, scenarios, request.json, command sheets, truth/
files) goes through :func:`read_data` and, when it has a pydantic model,
:func:`load_model`.  The file is treated as hostile:

- it must be a regular file (a symlink to ``/dev/zero``, a FIFO or a folder is
  refused before reading) of at most ``max_bytes`` bytes (checked on the open
  descriptor, then enforced while reading);
- YAML is read with the YAML 1.2 core schema (``true``/``false`` only, ``1e30``
  is a float, no timestamps, no ``yes``/``no``/``on``/``off`` booleans, no
  sexagesimal or octal-by-leading-zero integers), nesting depth is capped
  before the document is composed, alias expansion (the "billion laughs") is
  capped on the composed node graph, recursive aliases are refused, keys must
  be strings and may appear once per mapping;
- JSON nesting depth is capped before parsing, duplicate keys and the
  non-standard ``NaN``/``Infinity`` constants are refused;
- the data is validated in pydantic's *strict* mode through JSON (a boolean is
  not a number, a string is not a number, ``2048.0`` is not an integer, lists
  become tuples where the model says so), and every error becomes one
  :class:`~pipeline.errors.BadInput` line naming the file, the field (with the
  id of the list item when it has one) and the value, truncated when huge;
- the sha256 of exactly the bytes that were parsed is returned with the model.
"""

from __future__ import annotations

import hashlib
import json
import os
import re
import stat
from pathlib import Path
from typing import Any, Generic, NamedTuple, TypeVar

import yaml
from pydantic import BaseModel, ValidationError
from yaml.nodes import MappingNode, ScalarNode, SequenceNode

from pipeline.errors import BadInput

#: Default cap of an input file's size (bytes); configs and station files are a few kB.
MAX_BYTES = 2 * 1024 * 1024
#: Default cap of nested mappings/lists.
MAX_DEPTH = 32
#: Cap of the number of nodes of a YAML document after alias expansion.
MAX_NODES = 200_000
#: Longest value echoed in a message (characters of its repr).
VALUE_CHARS = 80
#: Unit suffixes a numeric key must carry (SPEC §2).
UNIT_SUFFIXES = ("_m", "_deg", "_px", "_nm", "_s", "_ms", "_rad", "_m2", "_bits", "_degc")

M = TypeVar("M", bound=BaseModel)


class Loaded(NamedTuple, Generic[M]):
    """A validated document and the sha256 (hex) of the bytes it was parsed from."""

    model: M
    sha256: str


def clip(text: str, n: int = 160) -> str:
    """``text`` cut to ``n`` characters."""
    return text if len(text) <= n else f"{text[: n - 20]}... ({len(text)} chars)"


def short(value: Any, n: int = VALUE_CHARS) -> str:
    """``repr(value)`` cut to ``n`` characters (huge values are never echoed whole)."""
    try:
        r = repr(value)
    except RecursionError:  # pragma: no cover - recursive structures are refused before this
        r = f"<{type(value).__name__}>"
    return r if len(r) <= n else f"{r[: n - 20]}... ({len(r)} chars)"


# ------------------------------------------------------------------------------------------ bytes
def read_bytes(path: str | Path, max_bytes: int = MAX_BYTES) -> bytes:
    """The bytes of a regular file of at most ``max_bytes``; anything else raises :class:`BadInput`."""
    path = Path(path)
    flags = os.O_RDONLY | os.O_NONBLOCK | getattr(os, "O_CLOEXEC", 0)
    try:
        fd = os.open(path, flags)
    except FileNotFoundError:
        raise BadInput("file not found", file=str(path)) from None
    except OSError as exc:
        raise BadInput(f"cannot open: {exc.strerror}", file=str(path)) from None
    try:
        st = os.fstat(fd)
        if stat.S_ISDIR(st.st_mode):
            raise BadInput("is a folder; expected a file", file=str(path))
        if not stat.S_ISREG(st.st_mode):
            kind = ("a character device" if stat.S_ISCHR(st.st_mode) else "a block device" if stat.S_ISBLK(st.st_mode)
                    else "a pipe" if stat.S_ISFIFO(st.st_mode) else "a socket" if stat.S_ISSOCK(st.st_mode) else "special")
            raise BadInput(f"is {kind}, not a regular file; expected a file", file=str(path))
        if st.st_size > max_bytes:
            raise BadInput(f"is {st.st_size} bytes; the limit for this file is {max_bytes} bytes", file=str(path))
        chunks, total = [], 0
        while True:
            b = os.read(fd, min(1 << 20, max_bytes + 1 - total))
            if not b:
                break
            chunks.append(b)
            total += len(b)
            if total > max_bytes:
                raise BadInput(f"grew beyond the limit of {max_bytes} bytes while being read", file=str(path))
        return b"".join(chunks)
    except OSError as exc:
        raise BadInput(f"cannot read: {exc.strerror}", file=str(path)) from None
    finally:
        os.close(fd)


def _text(data: bytes, path: Path) -> str:
    try:
        return data.decode("utf-8-sig")
    except UnicodeDecodeError as exc:
        raise BadInput(f"is not UTF-8 text (byte {exc.start}: {data[exc.start:exc.start + 1]!r})", file=str(path)) from None


# ------------------------------------------------------------------------------------------ YAML
_BASE_LOADER = getattr(yaml, "CSafeLoader", yaml.SafeLoader)
#: YAML 1.2 core integers, except that a numeral with a leading zero (``007``, ``009``) stays text: ids like
#: navcam pair ``009`` are written unquoted by YAML 1.1 dumpers (PyYAML), which read them as strings.
_INT = re.compile(r"^(?:[-+]?(?:0|[1-9][0-9]*)|0o[0-7]+|0x[0-9a-fA-F]+)$")
_FLOAT = re.compile(r"^(?:[-+]?(?:\.[0-9]+|(?:0|[1-9][0-9]*)\.[0-9]*|(?:0|[1-9][0-9]*))(?:[eE][-+]?[0-9]+)?"
                    r"|[-+]?\.(?:inf|Inf|INF)|\.(?:nan|NaN|NAN))$")


class _Loader(_BASE_LOADER):
    """PyYAML's safe loader with the YAML 1.2 core schema's implicit types (no timestamps, no yes/no)."""

    yaml_implicit_resolvers: dict = {}


_Loader.add_implicit_resolver("tag:yaml.org,2002:bool", re.compile(r"^(?:true|True|TRUE|false|False|FALSE)$"),
                              list("tTfF"))
_Loader.add_implicit_resolver("tag:yaml.org,2002:int", _INT, list("-+0123456789"))
_Loader.add_implicit_resolver("tag:yaml.org,2002:float", _FLOAT, list("-+0123456789."))
_Loader.add_implicit_resolver("tag:yaml.org,2002:null", re.compile(r"^(?:~|null|Null|NULL|)$"), ["~", "n", "N", ""])
_Loader.add_implicit_resolver("tag:yaml.org,2002:merge", re.compile(r"^(?:<<)$"), ["<"])


def _construct_int(loader, node):
    v = loader.construct_scalar(node)
    if v.startswith("0o"):
        return int(v[2:], 8)
    if v.startswith("0x"):
        return int(v[2:], 16)
    return int(v, 10)


def _construct_float(loader, node):
    v = loader.construct_scalar(node).lower()
    if v.endswith(".inf"):
        return float("-inf") if v.startswith("-") else float("inf")
    if v == ".nan":
        return float("nan")
    return float(v)


def _construct_bool(loader, node):
    return loader.construct_scalar(node).lower() == "true"


_Loader.add_constructor("tag:yaml.org,2002:int", _construct_int)
_Loader.add_constructor("tag:yaml.org,2002:float", _construct_float)
_Loader.add_constructor("tag:yaml.org,2002:bool", _construct_bool)
for _tag in ("tag:yaml.org,2002:timestamp", "tag:yaml.org,2002:binary", "tag:yaml.org,2002:set",
             "tag:yaml.org,2002:omap", "tag:yaml.org,2002:pairs"):
    _Loader.yaml_constructors.pop(_tag, None)  # the catch-all below refuses them: only JSON-like data


def _refuse_tag(loader, node):
    raise yaml.constructor.ConstructorError(None, None, f"the tag {node.tag!r} is not allowed (plain data only)",
                                            node.start_mark)


_Loader.add_constructor(None, _refuse_tag)
_MERGE = "tag:yaml.org,2002:merge"
_STR = "tag:yaml.org,2002:str"


def _line(node) -> str:
    return f"line {node.start_mark.line + 1}"


def _path_str(path: list) -> str:
    out = ""
    for p in path:
        out += f"[{p}]" if isinstance(p, int) else (f".{p}" if out else str(p))
    return out


def _check_depth(text: str, path: Path, max_depth: int) -> int:
    """Nesting depth and alias count from the event stream (no recursion, nothing composed)."""
    loader = _Loader(text)
    depth = aliases = 0
    try:
        while loader.check_event():
            ev = loader.get_event()
            if isinstance(ev, (yaml.SequenceStartEvent, yaml.MappingStartEvent)):
                depth += 1
                if depth > max_depth:
                    raise BadInput(f"nesting deeper than {max_depth} levels at line {ev.start_mark.line + 1}; "
                                   "expected a flat document", file=str(path))
            elif isinstance(ev, (yaml.SequenceEndEvent, yaml.MappingEndEvent)):
                depth -= 1
            elif isinstance(ev, yaml.AliasEvent):
                aliases += 1
    finally:
        loader.dispose()
    return aliases


def _check_graph(root, path: Path, max_nodes: int, has_aliases: bool) -> None:
    """Keys (strings, once per mapping) and, with aliases, the expanded size and recursion of the node graph."""
    sizes: dict[int, int] = {}
    on_stack: set[int] = set()

    def walk(node, where: list) -> int:
        nid = id(node)
        if nid in sizes:
            return sizes[nid]
        if nid in on_stack:
            raise BadInput(f"recursive alias at {_line(node)}", file=str(path), field=_path_str(where) or None)
        on_stack.add(nid)
        n = 1
        if isinstance(node, SequenceNode):
            for i, child in enumerate(node.value):
                n += walk(child, where + [i])
        elif isinstance(node, MappingNode):
            seen: dict[str, Any] = {}
            for k, v in node.value:
                if k.tag == _MERGE:
                    n += walk(v, where)
                    continue
                if not isinstance(k, ScalarNode) or k.tag != _STR:
                    val = k.value if isinstance(k, ScalarNode) else f"a {type(k).__name__[:-4].lower()}"
                    raise BadInput(f"key {short(val)} at {_line(k)} is not a plain string; keys are names",
                                   file=str(path), field=_path_str(where) or None)
                if k.value in seen:
                    raise BadInput(f"duplicate key {short(k.value)} (lines {seen[k.value].start_mark.line + 1} and "
                                   f"{k.start_mark.line + 1}); "
                                   "a key may appear once", file=str(path), field=_path_str(where + [k.value]))
                seen[k.value] = k
                n += walk(v, where + [k.value])
        on_stack.discard(nid)
        if has_aliases:
            sizes[nid] = n
            if n > max_nodes:
                raise BadInput(f"expands to more than {max_nodes} values through aliases; expected a plain document",
                               file=str(path), field=_path_str(where) or None)
        return n

    walk(root, [])


def parse_yaml(text: str, path: Path, *, max_depth: int = MAX_DEPTH, max_nodes: int = MAX_NODES) -> Any:
    """Parse YAML text with every cap; errors raise :class:`BadInput` naming ``path``."""
    try:
        aliases = _check_depth(text, path, max_depth)
        loader = _Loader(text)
        try:
            node = loader.get_single_node()
            if node is None:
                return None
            _check_graph(node, path, max_nodes, aliases > 0)
            return loader.construct_document(node)
        finally:
            loader.dispose()
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None) or getattr(exc, "context_mark", None)
        where = f" at line {mark.line + 1}, column {mark.column + 1}" if mark else ""
        problem = getattr(exc, "problem", None) or str(exc).splitlines()[0]
        if "nesting depth" in str(problem):
            problem = f"nesting deeper than the parser's limit (this file may nest {max_depth} levels)"
        raise BadInput(f"not valid YAML{where}: {clip(str(problem))}", file=str(path)) from None
    except RecursionError:  # pragma: no cover - depth is capped before composing
        raise BadInput(f"nesting deeper than {max_depth} levels", file=str(path)) from None


# ------------------------------------------------------------------------------------------ JSON
_JSON_STRING = re.compile(r'"(?:[^"\\]|\\.)*"', re.S)


class _DuplicateKey(ValueError):
    pass


def _pairs(pairs):
    out = {}
    for k, v in pairs:
        if k in out:
            raise _DuplicateKey(k)
        out[k] = v
    return out


def _no_constant(name):
    raise ValueError(f"{name} is not a JSON number")


def parse_json(text: str, path: Path, *, max_depth: int = MAX_DEPTH) -> Any:
    """Parse JSON text: depth capped before parsing, duplicate keys and NaN/Infinity refused."""
    depth = 0
    for ch in re.findall(r"[\[\]{}]", _JSON_STRING.sub("", text)):
        depth += 1 if ch in "[{" else -1
        if depth > max_depth:
            raise BadInput(f"nesting deeper than {max_depth} levels; expected a flat document", file=str(path))
    try:
        return json.loads(text, object_pairs_hook=_pairs, parse_constant=_no_constant)
    except _DuplicateKey as exc:
        raise BadInput("duplicate key; a key may appear once", file=str(path), field=str(exc.args[0])[:VALUE_CHARS]) from None
    except json.JSONDecodeError as exc:
        raise BadInput(f"not valid JSON at line {exc.lineno}, column {exc.colno}: {exc.msg}", file=str(path)) from None
    except (ValueError, RecursionError) as exc:
        raise BadInput(f"not valid JSON: {clip(str(exc))}", file=str(path)) from None


# ------------------------------------------------------------------------------------------ documents
def read_data(path: str | Path, *, max_bytes: int = MAX_BYTES, max_depth: int = MAX_DEPTH,
              max_nodes: int = MAX_NODES) -> tuple[Any, str]:
    """(data, sha256) of a YAML or JSON file (JSON when the name ends in ``.json``), every cap applied."""
    path = Path(path)
    data = read_bytes(path, max_bytes)
    text = _text(data, path)
    if path.suffix.lower() == ".json":
        value = parse_json(text, path, max_depth=max_depth)
    else:
        value = parse_yaml(text, path, max_depth=max_depth, max_nodes=max_nodes)
    return value, hashlib.sha256(data).hexdigest()


def _item_label(raw: Any, loc: tuple) -> tuple[str, Any]:
    """The key path of a pydantic error, with ``(id 'x')`` after list items that carry an id, and the
    value that holds the last element of the path."""
    out, cur, parent = "", raw, None
    for part in loc:
        parent = cur
        if isinstance(part, str) and part.startswith("function-"):
            continue
        if isinstance(part, int):
            out += f"[{part}]"
            try:
                cur = cur[part]
            except (IndexError, KeyError, TypeError):
                cur = None
            if isinstance(cur, dict) and isinstance(cur.get("id"), str):
                out += f" (id {short(cur['id'], 40)})"
        else:
            out += f".{part}" if out else str(part)
            cur = cur.get(part) if isinstance(cur, dict) else None
    return out, parent


def validation_error_to_bad_input(exc: ValidationError, file: str | Path | None, model_fields=None,
                                  raw: Any = None) -> BadInput:
    """The first pydantic error as one :class:`BadInput` line: file, key path, reason, value (truncated)."""
    errors = exc.errors(include_url=False)
    # an unknown key explains a missing one (a typo, a unit left out, another format): report it first
    err = next((e for e in errors if e["type"] == "extra_forbidden"), errors[0])
    loc, parent = _item_label(raw, err["loc"])
    value = err.get("input")
    if err["type"] == "missing" and err["loc"] and isinstance(err["loc"][-1], int) and isinstance(parent, list):
        k = err["loc"][-1]
        loc = loc[: loc.rindex("[")]
        return BadInput(f"too few values: {len(parent)} given, value {k + 1} is missing (got {short(parent)})",
                        file=str(file) if file is not None else None, field=loc or None)
    if err["type"] == "extra_forbid" or err["type"] == "extra_forbidden":
        key = str(err["loc"][-1])
        hint = ""
        if not key.endswith(UNIT_SUFFIXES) and model_fields:
            matches = sorted(f for f in model_fields if f.startswith(key + "_"))
            if matches:
                hint = f"; keys carry their unit, did you mean {matches[0]!r}?"
        msg = f"unknown key {short(key, 60)}{hint}"
    else:
        msg = err["msg"]
        for prefix in ("Value error, ", "Assertion failed, "):
            if msg.startswith(prefix):
                msg = msg[len(prefix):]
        if err["type"] not in ("value_error", "assertion_error", "missing") and not isinstance(value, (dict, list)):
            msg += f" (got {short(value)})"
        elif isinstance(value, (dict, list)) and err["type"] not in ("value_error", "assertion_error", "missing"):
            msg += f" (got a {'mapping' if isinstance(value, dict) else 'list'})"
    return BadInput(clip(msg, 400), file=str(file) if file is not None else None,
                    field=loc or None)


def validate_model(raw: Any, model: type[M], file: str | Path | None = None, *, what: str = "a mapping",
                   model_fields=None) -> M:
    """Validate plain data (from YAML/JSON) against ``model`` in strict mode; errors name the file and field."""
    if not isinstance(raw, dict):
        got = "nothing (the file is empty)" if raw is None else f"a {type(raw).__name__}: {short(raw, 40)}"
        raise BadInput(f"expected {what} at the top level, got {got}", file=str(file) if file is not None else None)
    try:
        text = json.dumps(raw, allow_nan=True)
    except (TypeError, ValueError) as exc:  # pragma: no cover - the loaders only give JSON-like data
        raise BadInput(f"not plain data: {short(str(exc))}", file=str(file) if file is not None else None) from None
    try:
        return model.model_validate_json(text, strict=True)
    except ValidationError as exc:
        raise validation_error_to_bad_input(exc, file, model_fields or _fields_of(model), raw) from None


def _fields_of(model: type[BaseModel]) -> set[str]:
    """Every field name of ``model`` and of the models nested in it (for the unit-suffix hint)."""
    seen: set[type] = set()
    names: set[str] = set()

    def visit(m):
        if m in seen:
            return
        seen.add(m)
        for name, f in m.model_fields.items():
            names.add(name)
            for t in _types_in(f.annotation):
                if isinstance(t, type) and issubclass(t, BaseModel):
                    visit(t)

    visit(model)
    return names


def _types_in(t) -> list:
    args = getattr(t, "__args__", None) or ()
    out = [t]
    for a in args:
        out += _types_in(a)
    meta = getattr(t, "__origin__", None)
    if meta is not None:
        out.append(meta)
    return out


def load_model(path: str | Path, model: type[M], *, max_bytes: int = MAX_BYTES, max_depth: int = MAX_DEPTH,
               max_nodes: int = MAX_NODES, allow_empty: bool = False, what: str = "a mapping") -> Loaded[M]:
    """Read, parse and strictly validate ``path`` as ``model``; returns ``(model, sha256 of the file)``.

    ``allow_empty``: an empty document means all defaults (settings files).
    Every problem raises :class:`BadInput` (exit 2) naming the file and the field.
    """
    raw, digest = read_data(path, max_bytes=max_bytes, max_depth=max_depth, max_nodes=max_nodes)
    if raw is None and allow_empty:
        raw = {}
    return Loaded(validate_model(raw, model, path, what=what), digest)
