"""The schema validator (runtime/schema.py): every supported keyword, paths and reasons.

No network. Each case names the value, the expected path of the failure and its reason class.
"""

from __future__ import annotations

import math

import pytest

from runtime.schema import Invalid, SchemaError, apply_defaults, compile_schema


def fails(schema: dict, value, path: str, reason: str = "schema") -> Invalid:
    check = compile_schema(schema)
    with pytest.raises(Invalid) as info:
        check(value, "")
    assert info.value.path == path, str(info.value)
    assert info.value.reason == reason, str(info.value)
    assert str(info.value).startswith(f"{path or '<root>'}: ")
    return info.value


def passes(schema: dict, value) -> None:
    compile_schema(schema)(value, "")


@pytest.mark.parametrize(
    ("kind", "good", "bad"),
    [
        ("object", {}, []),
        ("array", [], {}),
        ("number", 1.5, "1.5"),
        ("number", 3, True),
        ("integer", 3, 3.0),
        ("integer", -2, False),
        ("string", "x", 1),
        ("boolean", False, 0),
        ("boolean", True, None),
    ],
)
def test_type(kind, good, bad):
    passes({"type": kind}, good)
    fails({"type": kind}, bad, "")


def test_properties_are_checked_with_their_path():
    schema = {
        "type": "object",
        "properties": {
            "nodes": {
                "type": "object",
                "properties": {"x": {"type": "object", "properties": {"rate": {"type": "number"}}}},
            }
        },
    }
    passes(schema, {"nodes": {"x": {"rate": 50}}})
    error = fails(schema, {"nodes": {"x": {"rate": "fast"}}}, "nodes.x.rate")
    assert "expected a number, got 'fast'" in str(error)


def test_required():
    schema = {"type": "object", "properties": {"a": {"type": "number"}}, "required": ["a"]}
    passes(schema, {"a": 1})
    fails(schema, {}, "a")
    nested = {"type": "object", "properties": {"o": schema}}
    fails(nested, {"o": {}}, "o.a")


def test_additional_properties():
    closed = {"type": "object", "properties": {"a": {"type": "number"}}}
    passes(closed, {"a": 1, "b": 2})  # open by default
    closed["additionalProperties"] = False
    error = fails(closed, {"a": 1, "b": 2}, "b")
    assert "unknown key" in str(error) and "['a']" in str(error)


def test_items_and_array_paths():
    schema = {"type": "array", "items": {"type": "array", "items": {"type": "number"}}}
    passes(schema, [[1, 2], [3.5]])
    fails(schema, [[1, 2], [3, "x"]], "[1][1]")
    obj = {"type": "object", "properties": {"w": schema}}
    fails(obj, {"w": [[0], [1, None]]}, "w[1][1]")


def test_min_and_max_items():
    schema = {"type": "array", "minItems": 2, "maxItems": 3}
    passes(schema, [1, 2])
    passes(schema, [1, 2, 3])
    assert "expected 2..3 items, got 1" in str(fails(schema, [1], "", "range"))
    fails(schema, [1, 2, 3, 4], "", "range")
    assert "expected >= 1 items" in str(fails({"type": "array", "minItems": 1}, [], "", "range"))


@pytest.mark.parametrize(
    ("keyword", "bound", "ok", "bad"),
    [
        ("minimum", 0, [0, 0.0, 5], [-1, -1e-300]),
        ("maximum", 10, [10, 9.999], [10.0001, 11]),
        ("exclusiveMinimum", 0, [1e-300, 1], [0, -0.0, -1]),
        ("exclusiveMaximum", 1, [0.9999999], [1, 1.0, 2]),
    ],
)
def test_numeric_bounds(keyword, bound, ok, bad):
    schema = {"type": "number", keyword: bound}
    for value in ok:
        passes(schema, value)
    for value in bad:
        fails(schema, value, "", "range")


@pytest.mark.parametrize("value", [math.nan, math.inf, -math.inf])
def test_non_finite_numbers_are_refused_even_without_bounds(value):
    fails({"type": "number"}, value, "", "nonfinite")
    fails({"type": "number", "minimum": 0}, value, "", "nonfinite")


def test_enum():
    schema = {"type": "string", "enum": ["transit", "positioning"]}
    passes(schema, "transit")
    error = fails(schema, "parked", "", "range")
    assert "expected one of ['transit', 'positioning']" in str(error)
    fails(schema, 3, "")  # the type is checked before the enum


def test_max_length():
    schema = {"type": "string", "maxLength": 3}
    passes(schema, "abc")
    fails(schema, "abcd", "", "range")


def test_long_values_are_shortened_in_messages():
    error = fails({"type": "number"}, "x" * 500, "")
    assert len(str(error)) < 80


@pytest.mark.parametrize(
    "schema",
    [
        {"type": "object", "properties": {"a": {"$ref": "#/defs/a"}}},
        {"anyOf": [{"type": "number"}]},
        {"type": ["number", "null"]},
        {"type": "null"},
        {"type": "number", "multipleOf": 2},
        {"type": "array", "items": {"type": "string", "pattern": "^a"}},
        "not a schema",
    ],
)
def test_unsupported_constructs_are_refused_at_load(schema):
    with pytest.raises(SchemaError):
        compile_schema(schema)


def test_unsupported_keyword_error_names_where():
    with pytest.raises(SchemaError, match=r"demo\.properties\.a: unsupported keyword"):
        compile_schema({"type": "object", "properties": {"a": {"$ref": "x"}}}, "demo")


def test_defaults_fill_absent_keys_only_and_are_copied():
    schema = {
        "type": "object",
        "properties": {
            "clock": {
                "type": "object",
                "default": {},
                "properties": {
                    "mode": {"type": "string", "default": "lockstep"},
                    "list": {"type": "array", "default": [1]},
                },
            },
            "seed": {"type": "integer", "default": 0},
        },
    }
    out = apply_defaults(schema, {"seed": 3})
    assert out == {"seed": 3, "clock": {"mode": "lockstep", "list": [1]}}
    out["clock"]["list"].append(2)
    assert schema["properties"]["clock"]["properties"]["list"]["default"] == [1]
    again = apply_defaults(schema, {"clock": {"mode": "realtime"}})
    assert again["clock"] == {"mode": "realtime", "list": [1]}
    given = {"clock": {}}
    apply_defaults(schema, given)
    assert given == {"clock": {}}, "apply_defaults must not mutate its argument"
