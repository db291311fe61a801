"""The position-keeping JSON decoder under the plan importer: same values as json.loads, the
line:column of every value, and the strictness json.loads lacks (duplicates, NaN, depth)."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from autopilot.mission.jsonpos import MAX_DEPTH, JsonError, loads

PLANS = Path(__file__).parent / "data" / "plans"


@pytest.mark.parametrize("path", sorted(PLANS.glob("*.plan")), ids=lambda p: p.name)
def test_same_values_as_json_loads(path):
    text = path.read_text()
    try:
        expected = json.loads(text)
    except ValueError:
        with pytest.raises(JsonError):
            loads(text)
        return
    if path.name == "duplicate_key.plan":  # json.loads keeps the last one silently
        with pytest.raises(JsonError, match="duplicate key 'hoverSpeed'"):
            loads(text)
        return
    assert loads(text)[0] == expected


def test_positions_of_nested_values():
    text = '{\n  "a": [1, {"b": "x\\u00e9y"}],\n  "c": null\n}'
    value, pos = loads(text)
    assert value == {"a": [1, {"b": "xéy"}], "c": None}
    assert pos[()] == (1, 1)
    assert pos[("a",)] == (2, 8)
    assert pos[("a", 1, "b")] == (2, 18)
    assert pos[("c",)] == (3, 8)


@pytest.mark.parametrize(
    "text, message, where",
    [
        ('{"a": NaN}', "non-finite number NaN is not allowed", (1, 7)),
        ('{"a": -Infinity}', "non-finite number -Infinity is not allowed", (1, 7)),
        ('{"a": 1e999}', "number 1e999 is out of range", (1, 7)),
        ('{"a": 1,}', "expected a key in double quotes", (1, 9)),
        ("[1, 2", "expected ',' or ']'", (1, 6)),
        ('{"a": ', "unexpected end of file; expected a value", (1, 7)),
        ('{"a": 1} x', "extra data after the JSON value", (1, 10)),
        ('{"a": "b\n"}', "Invalid control character at", (1, 9)),
        ("[" * (MAX_DEPTH + 2), f"nested deeper than {MAX_DEPTH} levels", (1, MAX_DEPTH + 2)),
    ],
)
def test_errors_are_located(text, message, where):
    with pytest.raises(JsonError) as info:
        loads(text)
    assert info.value.message.startswith(message)
    assert (info.value.line, info.value.column) == where


JSON = st.recursive(
    st.none() | st.booleans() | st.integers() | st.floats(allow_nan=False, allow_infinity=False)
    | st.text(),
    lambda inner: st.lists(inner, max_size=4) | st.dictionaries(st.text(), inner, max_size=4),
    max_leaves=20,
)  # fmt: skip


@settings(max_examples=200, deadline=None)
@given(JSON, st.booleans())
def test_agrees_with_json_on_generated_documents(doc, indent):
    text = json.dumps(doc, indent=2 if indent else None)
    value, pos = loads(text)
    assert value == json.loads(text)
    assert pos[()] == (1, 1)
