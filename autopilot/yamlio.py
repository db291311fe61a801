"""Strict YAML -> frozen dataclass loading with file:line:column errors.

Used for every YAML file of the project (airframe, gains, scenarios, missions), so
that each error names the file, line, column and key path, and says what was
expected. Only PyYAML's safe composer is used; aliases, duplicate keys, tabs,
non-UTF-8 input and oversized files are refused before any value is built.

Dataclass fields may carry ``metadata`` constraints, checked here:
``gt``, ``ge``, ``lt``, ``le`` (numbers), ``choices`` (a collection), ``min_len``.
A ``__post_init__`` that raises ``ValueError`` is reported at the mapping's position.
"""

from __future__ import annotations

import dataclasses
import difflib
import math
import types
import typing
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal, get_args, get_origin, get_type_hints

import yaml

MAX_YAML_BYTES = 1 << 20
#: deepest nesting (block indentation levels + flow brackets + "- " on one line) accepted
MAX_YAML_DEPTH = 32


@dataclass(frozen=True, slots=True)
class ConfigIssue:
    """One validation problem, located in a file."""

    file: str
    line: int
    column: int
    key_path: str
    message: str

    def __str__(self) -> str:
        where = f"{self.file}:{self.line}:{self.column}"
        return f"{where}: {self.key_path or '<root>'}: {self.message}"


class ConfigError(ValueError):
    """Raised with every :class:`ConfigIssue` found; ``str()`` lists them one per line.

    ``unreadable`` is True when the file could not be read or parsed at all (as opposed
    to being readable but invalid).
    """

    def __init__(self, issues: list[ConfigIssue], unreadable: bool = False):
        self.issues = list(issues)
        self.unreadable = unreadable
        super().__init__("\n".join(str(i) for i in self.issues))


def _issue(file: str, node: yaml.Node | None, key_path: str, msg: str) -> ConfigIssue:
    if node is None or node.start_mark is None:
        return ConfigIssue(file, 1, 1, key_path, msg)
    mark = node.start_mark
    if str(mark.name).startswith(_OVERRIDE_PREFIX):  # a value given on the command line
        file = str(mark.name)
    return ConfigIssue(file, mark.line + 1, mark.column + 1, key_path, msg)


_OVERRIDE_PREFIX = "--set "


class _NamedSafeLoader(yaml.SafeLoader):
    """SafeLoader whose marks carry a stream name (used for ``--set`` values)."""

    def __init__(self, stream: str, name: str):
        super().__init__(stream)
        self.name = name


# --------------------------------------------------------------------------- reading
def read_yaml_text(path: str | Path) -> str:
    """Read a YAML file as UTF-8 text, refusing oversized or non-UTF-8 input."""
    p = Path(path)
    name = str(path)
    try:
        data = p.read_bytes()
    except OSError as exc:
        raise ConfigError([ConfigIssue(name, 1, 1, "", f"cannot read file: {exc}")], True) from exc
    if len(data) > MAX_YAML_BYTES:
        raise ConfigError(
            [ConfigIssue(name, 1, 1, "", f"file is {len(data)} bytes; the limit is 1 MiB")], True
        )
    try:
        return data.decode("utf-8")
    except UnicodeDecodeError as exc:
        line = data[: exc.start].count(b"\n") + 1
        raise ConfigError(
            [ConfigIssue(name, line, 1, "", f"not valid UTF-8 (byte offset {exc.start})")], True
        ) from exc


def _nesting_problem(text: str, file: str, max_depth: int) -> ConfigIssue | None:
    """One linear pass over the text, BEFORE PyYAML sees it: PyYAML composes recursively
    (a RecursionError at ~1,000 levels) and its scanner is quadratic in flow depth (70 s
    for 20,000 levels). Counts block indentation levels, flow brackets outside quotes and
    comments, and "- " sequence starts on one line; the first place deeper than
    ``max_depth`` is reported. Conservative: a quoted scalar spanning lines may be
    over-counted, never a real nesting under-counted."""
    indents: list[int] = []
    flow = 0
    for lineno, line in enumerate(text.splitlines(), start=1):
        stripped = line.lstrip(" ")
        if not stripped or stripped.startswith("#"):
            continue
        col = len(line) - len(stripped)
        if flow == 0:
            while indents and indents[-1] >= col:
                indents.pop()
            indents.append(col)
        dashes = 0
        rest = stripped
        while rest.startswith("- ") or rest == "-":
            dashes += 1
            rest = rest[2:].lstrip(" ")
        depth = len(indents) + dashes + flow
        quote = ""
        for i, ch in enumerate(rest):
            if quote:
                if ch == quote:
                    quote = ""
                continue
            if ch in "'\"" and (i == 0 or rest[i - 1] in " [{,:"):
                quote = ch
            elif ch == "#" and (i == 0 or rest[i - 1] == " "):
                break
            elif ch in "[{":
                flow += 1
                depth = max(depth, len(indents) + dashes + flow)
            elif ch in "]}":
                flow = max(0, flow - 1)
            if depth > max_depth:
                return ConfigIssue(
                    file, lineno, col + 1, "", f"nesting deeper than {max_depth} levels"
                )
        if depth > max_depth:
            return ConfigIssue(file, lineno, col + 1, "", f"nesting deeper than {max_depth} levels")
    return None


def compose_yaml(text: str, file: str, max_depth: int = MAX_YAML_DEPTH) -> yaml.Node | None:
    """Compose YAML text into a node tree with positions (safe loader, no aliases).

    Size (:data:`MAX_YAML_BYTES`) and nesting depth (``max_depth``) are checked before
    PyYAML parses anything, so a hostile file fails fast with a located message.
    """
    if len(text) > MAX_YAML_BYTES:
        raise ConfigError(
            [ConfigIssue(file, 1, 1, "", f"{len(text)} characters; the limit is 1 MiB")], True
        )
    issue = _nesting_problem(text, file, max_depth)
    if issue is not None:
        raise ConfigError([issue], True)
    for lineno, line in enumerate(text.splitlines(), start=1):
        indent = line[: len(line) - len(line.lstrip(" \t"))]
        if "\t" in indent:
            col = indent.index("\t") + 1
            raise ConfigError(
                [ConfigIssue(file, lineno, col, "", "tab character in indentation; use spaces")],
                True,
            )
    try:
        for event in yaml.parse(text, Loader=yaml.SafeLoader):
            if isinstance(event, yaml.AliasEvent):
                m = event.start_mark
                msg = f"YAML alias '*{event.anchor}' is not allowed (aliases can blow up size)"
                raise ConfigError([ConfigIssue(file, m.line + 1, m.column + 1, "", msg)], True)
        loader = _NamedSafeLoader(text, file)
        try:
            node = loader.get_single_node()
        finally:
            loader.dispose()
    except yaml.MarkedYAMLError as exc:
        mark = exc.problem_mark or exc.context_mark
        line = mark.line + 1 if mark else 1
        col = mark.column + 1 if mark else 1
        msg = f"YAML syntax error: {exc.problem or exc.context}"
        raise ConfigError([ConfigIssue(file, line, col, "", msg)], True) from exc
    except yaml.YAMLError as exc:
        raise ConfigError([ConfigIssue(file, 1, 1, "", f"YAML error: {exc}")], True) from exc
    if node is not None:
        _reject_duplicates(node, file, "")
    return node


def _reject_duplicates(node: yaml.Node, file: str, key_path: str) -> None:
    stack: list[tuple[yaml.Node, str]] = [(node, key_path)]
    while stack:
        n, kp = stack.pop()
        if isinstance(n, yaml.MappingNode):
            keys: dict[str, yaml.Node] = {}
            for k, v in n.value:
                if k.tag == "tag:yaml.org,2002:merge":
                    raise ConfigError(
                        [_issue(file, k, kp, "YAML merge keys are not allowed")], True
                    )
                kv = str(k.value)
                if kv in keys:
                    first = keys[kv].start_mark.line + 1
                    raise ConfigError(
                        [_issue(file, k, _join(kp, kv), f"duplicate key (first at line {first})")],
                        True,
                    )
                keys[kv] = k
                stack.append((v, _join(kp, kv)))
        elif isinstance(n, yaml.SequenceNode):
            for i, v in enumerate(n.value):
                stack.append((v, f"{kp}[{i}]"))


def load_yaml_node(path: str | Path) -> yaml.Node | None:
    """Read and compose a YAML file (see :func:`read_yaml_text`, :func:`compose_yaml`)."""
    return compose_yaml(read_yaml_text(path), str(path))


def _join(prefix: str, key: str) -> str:
    return f"{prefix}.{key}" if prefix else key


# --------------------------------------------------------------------------- scalars
_CONSTRUCTOR = yaml.SafeLoader("")


def scalar_value(node: yaml.ScalarNode) -> Any:
    """Python value of a scalar node, as the safe loader would build it."""
    return _CONSTRUCTOR.construct_object(node, deep=True)


def mapping_items(node: yaml.MappingNode) -> list[tuple[str, yaml.Node, yaml.Node]]:
    """(key, key_node, value_node) triples of a mapping node."""
    return [(str(k.value), k, v) for k, v in node.value]


# --------------------------------------------------------------------------- dataclasses
class _Builder:
    def __init__(self, file: str):
        self.file = file
        self.issues: list[ConfigIssue] = []

    def err(self, node: yaml.Node | None, key_path: str, msg: str) -> None:
        self.issues.append(_issue(self.file, node, key_path, msg))

    def build(self, tp: Any, node: yaml.Node | None, key_path: str, meta: Any = None) -> Any:
        origin = get_origin(tp)
        if origin in (typing.Union, types.UnionType):
            args = [a for a in get_args(tp) if a is not type(None)]
            if node is None or (isinstance(node, yaml.ScalarNode) and node.tag.endswith(":null")):
                return None
            return self.build(args[0], node, key_path, meta)
        if dataclasses.is_dataclass(tp):
            return self.build_dataclass(tp, node, key_path)
        if origin is tuple or origin is list:
            args = get_args(tp)
            if not isinstance(node, yaml.SequenceNode):
                self.err(node, key_path, f"expected a list, got {_kind(node)}")
                return _MISSING
            if origin is tuple and args and args[-1] is not Ellipsis:
                if len(node.value) != len(args):
                    self.err(
                        node, key_path, f"expected a list of {len(args)}, got {len(node.value)}"
                    )
                    return _MISSING
                items = [
                    self.build(a, v, f"{key_path}[{i}]")
                    for i, (a, v) in enumerate(zip(args, node.value, strict=True))
                ]
            else:
                elem = args[0] if args else Any
                items = [self.build(elem, v, f"{key_path}[{i}]") for i, v in enumerate(node.value)]
            if any(i is _MISSING for i in items):
                return _MISSING
            if meta and "min_len" in meta and len(items) < meta["min_len"]:
                self.err(node, key_path, f"expected at least {meta['min_len']} entries")
            return tuple(items) if origin is tuple else list(items)
        if origin is dict:
            _, vt = get_args(tp)
            if not isinstance(node, yaml.MappingNode):
                self.err(node, key_path, f"expected a mapping, got {_kind(node)}")
                return _MISSING
            out = {}
            for k, _kn, vn in mapping_items(node):
                v = self.build(vt, vn, _join(key_path, k))
                if v is not _MISSING:
                    out[k] = v
            return out
        if origin is Literal:
            choices = get_args(tp)
            v = self._scalar(node, key_path)
            if v is _MISSING:
                return v
            if v not in choices:
                self.err(
                    node, key_path, f"expected one of {', '.join(map(repr, choices))}, got {v!r}"
                )
                return _MISSING
            return v
        v = self._scalar(node, key_path)
        if v is _MISSING:
            return v
        if tp is float:
            if isinstance(v, bool) or not isinstance(v, int | float):
                self.err(node, key_path, f"expected a number, got {_desc(v)}")
                return _MISSING
            v = float(v)
            if not math.isfinite(v):
                self.err(node, key_path, f"expected a finite number, got {v}")
                return _MISSING
        elif tp is int:
            if isinstance(v, bool) or not isinstance(v, int):
                self.err(node, key_path, f"expected an integer, got {_desc(v)}")
                return _MISSING
        elif tp is bool:
            if not isinstance(v, bool):
                self.err(node, key_path, f"expected true or false, got {_desc(v)}")
                return _MISSING
        elif tp is str:
            if not isinstance(v, str):
                self.err(node, key_path, f"expected a string, got {_desc(v)}")
                return _MISSING
        if meta:
            self._check_meta(v, meta, node, key_path)
        return v

    def _check_meta(self, v: Any, meta: Any, node: yaml.Node, key_path: str) -> None:
        for k, op, words in (
            ("gt", lambda a, b: a > b, "greater than"),
            ("ge", lambda a, b: a >= b, "at least"),
            ("lt", lambda a, b: a < b, "less than"),
            ("le", lambda a, b: a <= b, "at most"),
        ):
            if k in meta and isinstance(v, int | float) and not op(v, meta[k]):
                self.err(node, key_path, f"expected a value {words} {meta[k]}, got {v}")
        if "choices" in meta and v not in meta["choices"]:
            opts = ", ".join(map(repr, meta["choices"]))
            self.err(node, key_path, f"expected one of {opts}, got {v!r}")

    def _scalar(self, node: yaml.Node | None, key_path: str) -> Any:
        if not isinstance(node, yaml.ScalarNode):
            self.err(node, key_path, f"expected a single value, got {_kind(node)}")
            return _MISSING
        return scalar_value(node)

    def build_dataclass(self, cls: Any, node: yaml.Node | None, key_path: str) -> Any:
        if not isinstance(node, yaml.MappingNode):
            self.err(node, key_path, f"expected a mapping for {cls.__name__}, got {_kind(node)}")
            return _MISSING
        hints = get_type_hints(cls)
        fields = {f.name: f for f in dataclasses.fields(cls) if f.init}
        given = {}
        present: set[str] = set()
        ok = True
        for key, kn, vn in mapping_items(node):
            present.add(key)
            if key not in fields:
                hint = difflib.get_close_matches(key, list(fields), n=1)
                extra = f"; did you mean '{hint[0]}'?" if hint else ""
                allowed = ", ".join(fields)
                self.err(kn, _join(key_path, key), f"unknown key{extra} (allowed: {allowed})")
                ok = False
                continue
            f = fields[key]
            v = self.build(hints[f.name], vn, _join(key_path, key), f.metadata or None)
            if v is _MISSING:
                ok = False
            else:
                given[key] = v
        for name, f in fields.items():
            if name in present:
                continue
            has_default = (
                f.default is not dataclasses.MISSING or f.default_factory is not dataclasses.MISSING
            )
            if not has_default:
                self.err(node, _join(key_path, name), "missing required key")
                ok = False
        if not ok:
            return _MISSING
        n_before = len(self.issues)
        try:
            obj = cls(**given)
        except (ValueError, TypeError) as exc:
            self.err(node, key_path, str(exc))
            return _MISSING
        return obj if len(self.issues) == n_before else _MISSING


_MISSING = object()


def _kind(node: yaml.Node | None) -> str:
    if node is None:
        return "nothing"
    if isinstance(node, yaml.MappingNode):
        return "a mapping"
    if isinstance(node, yaml.SequenceNode):
        return "a list"
    return _desc(scalar_value(node))


def _desc(v: Any) -> str:
    if v is None:
        return "null"
    if isinstance(v, bool):
        return f"boolean {v}"
    if isinstance(v, int | float):
        return f"number {v}"
    return f"{type(v).__name__} {v!r}"


def build_dataclass(cls: type, node: yaml.Node | None, file: str, key_path: str = "") -> Any:
    """Build ``cls`` from a composed node; raise :class:`ConfigError` listing every issue."""
    b = _Builder(file)
    obj = b.build_dataclass(cls, node, key_path)
    if b.issues or obj is _MISSING:
        raise ConfigError(b.issues or [_issue(file, node, key_path, "invalid")])
    return obj


def load_dataclass(cls: type, path: str | Path, key_path: str = "") -> Any:
    """Read ``path`` and build ``cls`` from its root mapping (see :func:`build_dataclass`)."""
    node = load_yaml_node(path)
    return build_dataclass(cls, node, str(path), key_path)


def apply_overrides(node: yaml.Node | None, overrides: list[str], file: str) -> yaml.Node | None:
    """Apply ``key.path=value`` overrides (value parsed as YAML) to a composed tree.

    Only existing mapping paths are replaced or added one level below an existing
    mapping, so that the normal validation still names unknown keys.
    """
    for ov in overrides:
        if "=" not in ov:
            raise ConfigError([ConfigIssue(file, 1, 1, ov, "override must be key.path=value")])
        path, raw = ov.split("=", 1)
        value_node = compose_yaml(raw, f"{_OVERRIDE_PREFIX}{ov}")
        if value_node is None:
            value_node = yaml.ScalarNode("tag:yaml.org,2002:null", "null")
        parts = path.strip().split(".")
        cur = node
        for i, part in enumerate(parts):
            if not isinstance(cur, yaml.MappingNode):
                raise ConfigError([ConfigIssue(file, 1, 1, path, "override path is not a mapping")])
            found = None
            for k, v in cur.value:
                if str(k.value) == part:
                    found = (k, v)
                    break
            if i == len(parts) - 1:
                if found:
                    cur.value[cur.value.index(found)] = (found[0], value_node)
                else:
                    key = yaml.ScalarNode("tag:yaml.org,2002:str", part)
                    cur.value.append((key, value_node))
            else:
                if found is None:
                    raise ConfigError(
                        [ConfigIssue(file, 1, 1, path, f"no key '{part}' to override")]
                    )
                cur = found[1]
    return node
