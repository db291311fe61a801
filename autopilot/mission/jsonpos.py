"""A strict JSON decoder that remembers where every value starts (pure).

``loads(text)`` returns ``(value, positions)``: ``value`` is what :func:`json.loads` gives
(dict, list, str, int, float, bool, None), and ``positions`` maps the path of every
value -- a tuple of keys and indices from the root, e.g. ``("mission", "items", 3,
"command")`` -- to its ``(line, column)`` (1-based, columns in characters). Used by
:mod:`autopilot.mission.qgc` to locate each problem of a ``.plan`` at the offending item.

Strict like :func:`json.loads` with ``parse_constant`` refusing NaN/Infinity: no
comments, no trailing commas, no non-finite numbers; duplicate keys are refused (the
standard decoder silently keeps the last one). Nesting deeper than :data:`MAX_DEPTH` is
refused. Errors raise :class:`JsonError` with the line and column.

Strings are decoded by :func:`json.decoder.scanstring` (the standard library's own
string scanner), numbers follow the JSON grammar.
"""

from __future__ import annotations

import bisect
import json.decoder
import math
import re
from typing import Any

MAX_DEPTH = 64

Path = tuple[str | int, ...]

_NUMBER = re.compile(r"-?(?:0|[1-9]\d*)(\.\d+)?([eE][-+]?\d+)?")
_WS = re.compile(r"[ \t\n\r]*")


class JsonError(ValueError):
    """Malformed JSON at ``line``:``column`` (1-based)."""

    def __init__(self, message: str, line: int, column: int):
        super().__init__(f"{message} (line {line}, column {column})")
        self.message = message
        self.line = line
        self.column = column


class _Parser:
    def __init__(self, text: str):
        self.s = text
        self.positions: dict[Path, tuple[int, int]] = {}
        self._line_starts = [0] + [m.end() for m in re.finditer("\n", text)]

    def where(self, i: int) -> tuple[int, int]:
        k = bisect.bisect_right(self._line_starts, i) - 1
        return k + 1, i - self._line_starts[k] + 1

    def fail(self, msg: str, i: int) -> JsonError:
        return JsonError(msg, *self.where(i))

    def ws(self, i: int) -> int:
        return _WS.match(self.s, i).end()  # type: ignore[union-attr]

    def value(self, i: int, path: Path, depth: int) -> tuple[Any, int]:
        i = self.ws(i)
        if depth > MAX_DEPTH:
            raise self.fail(f"nested deeper than {MAX_DEPTH} levels", i)
        self.positions[path] = self.where(i)
        s = self.s
        c = s[i : i + 1]
        if c == "{":
            return self.obj(i + 1, path, depth)
        if c == "[":
            return self.arr(i + 1, path, depth)
        if c == '"':
            return self.string(i + 1)
        for word, val in (("true", True), ("false", False), ("null", None)):
            if s.startswith(word, i):
                return val, i + len(word)
        m = _NUMBER.match(s, i)
        if m:
            txt = m.group(0)
            if m.group(1) or m.group(2):
                v = float(txt)
                if not math.isfinite(v):
                    raise self.fail(f"number {txt} is out of range", i)
                return v, m.end()
            return int(txt), m.end()
        for word in ("NaN", "Infinity", "-Infinity"):
            if s.startswith(word, i):
                raise self.fail(f"non-finite number {word} is not allowed", i)
        if not c:
            raise self.fail("unexpected end of file; expected a value", i)
        raise self.fail(f"unexpected character {c!r}; expected a value", i)

    def string(self, i: int) -> tuple[str, int]:
        try:
            return json.decoder.scanstring(self.s, i, True)
        except json.JSONDecodeError as exc:
            raise self.fail(exc.msg, exc.pos) from exc

    def obj(self, i: int, path: Path, depth: int) -> tuple[dict, int]:
        out: dict[str, Any] = {}
        i = self.ws(i)
        if self.s[i : i + 1] == "}":
            return out, i + 1
        while True:
            i = self.ws(i)
            if self.s[i : i + 1] != '"':
                raise self.fail("expected a key in double quotes", i)
            key_at = i
            key, i = self.string(i + 1)
            if key in out:
                raise self.fail(f"duplicate key {key!r}", key_at)
            i = self.ws(i)
            if self.s[i : i + 1] != ":":
                raise self.fail("expected ':' after the key", i)
            out[key], i = self.value(i + 1, (*path, key), depth + 1)
            i = self.ws(i)
            c = self.s[i : i + 1]
            if c == ",":
                i += 1
                continue
            if c == "}":
                return out, i + 1
            raise self.fail("expected ',' or '}'", i)

    def arr(self, i: int, path: Path, depth: int) -> tuple[list, int]:
        out: list[Any] = []
        i = self.ws(i)
        if self.s[i : i + 1] == "]":
            return out, i + 1
        while True:
            v, i = self.value(i, (*path, len(out)), depth + 1)
            out.append(v)
            i = self.ws(i)
            c = self.s[i : i + 1]
            if c == ",":
                i += 1
                continue
            if c == "]":
                return out, i + 1
            raise self.fail("expected ',' or ']'", i)


def loads(text: str) -> tuple[Any, dict[Path, tuple[int, int]]]:
    """Parse ``text``; returns (value, positions). Raises :class:`JsonError`."""
    p = _Parser(text)
    value, i = p.value(0, (), 0)
    i = p.ws(i)
    if i != len(text):
        raise p.fail("extra data after the JSON value", i)
    return value, p.positions
