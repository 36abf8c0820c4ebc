"""A small, fast validator for the plain JSON Schema subset that Foxglove's reader accepts.

Supported: ``type`` (one of object, array, number, integer, string, boolean), ``properties``,
``required``, ``additionalProperties`` (bool), ``items``, ``minItems``, ``maxItems``,
``minimum``, ``maximum``, ``exclusiveMinimum``, ``exclusiveMaximum``, ``enum``, ``maxLength``,
``default``. No ``$ref``, ``anyOf`` or type arrays: those are rejected when a schema loads.
The same validator checks message payloads and stack configs, so both fail with a path.

``fast_type`` turns the same schema into a msgspec type, so that a message is parsed and checked
in one pass of compiled code; this module's own check stays the reference and explains rejects.
"""

from __future__ import annotations

import math
import sys
from collections.abc import Callable
from typing import Annotated, Any, Literal

import msgspec

Check = Callable[[Any, str], None]

_ALLOWED = {
    "type",
    "properties",
    "required",
    "additionalProperties",
    "items",
    "minItems",
    "maxItems",
    "minimum",
    "maximum",
    "exclusiveMinimum",
    "exclusiveMaximum",
    "enum",
    "maxLength",
    "default",
    "description",
    "title",
    "$schema",
    "$id",
    "$comment",
    "examples",
}
_TYPES = {"object", "array", "number", "integer", "string", "boolean"}


class Invalid(ValueError):
    """A value does not match its schema. ``path`` names the offending key, ``reason`` a class."""

    def __init__(self, path: str, message: str, reason: str = "schema") -> None:
        super().__init__(f"{path or '<root>'}: {message}")
        self.path = path
        self.reason = reason
        self.message = message

    def within(self, prefix: str) -> Invalid:
        """The same error seen from the parent whose path is ``prefix``."""
        rel = self.path
        path = prefix if not rel else prefix + ("" if rel.startswith("[") else ".") + rel
        return Invalid(path, self.message, self.reason)


class SchemaError(ValueError):
    """A schema uses a construct outside the supported subset."""


def _join(path: str, key: str | int) -> str:
    if isinstance(key, int):
        return f"{path}[{key}]"
    return f"{path}.{key}" if path else key


def _describe(value: Any) -> str:
    text = repr(value)
    return text if len(text) <= 40 else text[:37] + "..."


def compile_schema(schema: dict, where: str = "schema") -> Check:
    """Compile ``schema`` into ``check(value, path)`` that raises Invalid on the first mismatch."""
    if not isinstance(schema, dict):
        raise SchemaError(f"{where}: a schema must be an object")
    unknown = set(schema) - _ALLOWED
    if unknown:
        raise SchemaError(f"{where}: unsupported keyword(s) {sorted(unknown)}")
    kind = schema.get("type")
    if not isinstance(kind, str) or kind not in _TYPES:
        raise SchemaError(f"{where}: 'type' must be one of {sorted(_TYPES)}, got {kind!r}")
    checks: list[Check] = []
    if "enum" in schema:
        allowed = list(schema["enum"])

        def check_enum(value: Any, path: str) -> None:
            if value not in allowed:
                raise Invalid(path, f"expected one of {allowed}, got {_describe(value)}", "range")

        checks.append(check_enum)
    if kind == "object":
        checks.insert(0, _object(schema, where))
    elif kind == "array":
        checks.insert(0, _array(schema, where))
    elif kind in ("number", "integer"):
        checks.insert(0, _number(schema, kind))
    elif kind == "string":
        checks.insert(0, _string(schema))
    else:

        def check_bool(value: Any, path: str) -> None:
            if value is not True and value is not False:
                raise Invalid(path, f"expected a boolean, got {_describe(value)}")

        checks.insert(0, check_bool)
    if len(checks) == 1:
        return checks[0]

    def check_all(value: Any, path: str) -> None:
        for check in checks:
            check(value, path)

    return check_all


def _object(schema: dict, where: str) -> Check:
    properties = {
        name: compile_schema(sub, f"{where}.properties.{name}")
        for name, sub in schema.get("properties", {}).items()
    }
    required = tuple(schema.get("required", ()))
    closed = schema.get("additionalProperties", True) is False

    def check_object(value: Any, path: str) -> None:
        if not isinstance(value, dict):
            raise Invalid(path, f"expected an object, got {_describe(value)}")
        for name in required:
            if name not in value:
                raise Invalid(_join(path, name), "missing required key")
        for name, item in value.items():
            sub = properties.get(name)
            if sub is not None:
                try:
                    sub(item, "")
                except Invalid as error:
                    raise error.within(_join(path, name)) from None
            elif closed:
                raise Invalid(
                    _join(path, name), f"unknown key (expected one of {sorted(properties)})"
                )

    return check_object


def _array(schema: dict, where: str) -> Check:
    items = compile_schema(schema["items"], f"{where}.items") if "items" in schema else None
    lo = schema.get("minItems", 0)
    hi = schema.get("maxItems")

    def check_array(value: Any, path: str) -> None:
        if not isinstance(value, list):
            raise Invalid(path, f"expected an array, got {_describe(value)}")
        n = len(value)
        if n < lo or (hi is not None and n > hi):
            bound = f"{lo}..{hi}" if hi is not None else f">= {lo}"
            raise Invalid(path, f"expected {bound} items, got {n}", "range")
        if items is not None:
            for i, item in enumerate(value):
                try:
                    items(item, "")
                except Invalid as error:
                    raise error.within(f"{path}[{i}]") from None

    return check_array


def _number(schema: dict, kind: str) -> Check:
    lo = schema.get("minimum")
    hi = schema.get("maximum")
    xlo = schema.get("exclusiveMinimum")
    xhi = schema.get("exclusiveMaximum")
    integer = kind == "integer"

    def check_number(value: Any, path: str) -> None:
        if value is True or value is False or not isinstance(value, int | float):
            raise Invalid(
                path, f"expected {'an integer' if integer else 'a number'}, got {_describe(value)}"
            )
        if integer and not isinstance(value, int):
            raise Invalid(path, f"expected an integer, got {_describe(value)}")
        if isinstance(value, float) and not math.isfinite(value):
            raise Invalid(path, f"non-finite number {value}", "nonfinite")
        if lo is not None and value < lo:
            raise Invalid(path, f"expected >= {lo}, got {_describe(value)}", "range")
        if hi is not None and value > hi:
            raise Invalid(path, f"expected <= {hi}, got {_describe(value)}", "range")
        if xlo is not None and value <= xlo:
            raise Invalid(path, f"expected > {xlo}, got {_describe(value)}", "range")
        if xhi is not None and value >= xhi:
            raise Invalid(path, f"expected < {xhi}, got {_describe(value)}", "range")

    return check_number


def _string(schema: dict) -> Check:
    longest = schema.get("maxLength")

    def check_string(value: Any, path: str) -> None:
        if not isinstance(value, str):
            raise Invalid(path, f"expected a string, got {_describe(value)}")
        if longest is not None and len(value) > longest:
            raise Invalid(path, f"longer than {longest} characters", "range")

    return check_string


def apply_defaults(schema: dict, value: Any) -> Any:
    """Return a copy of ``value`` with the schema's ``default`` filled in for absent object keys."""
    if schema.get("type") == "object" and isinstance(value, dict):
        out = dict(value)
        for name, sub in schema.get("properties", {}).items():
            if name not in out and "default" in sub:
                out[name] = _copy(sub["default"])
            if name in out:
                out[name] = apply_defaults(sub, out[name])
        return out
    if schema.get("type") == "array" and isinstance(value, list) and "items" in schema:
        return [apply_defaults(schema["items"], item) for item in value]
    return value


def _copy(value: Any) -> Any:
    if isinstance(value, dict):
        return {k: _copy(v) for k, v in value.items()}
    if isinstance(value, list):
        return [_copy(v) for v in value]
    return value


FLOAT_MAX = sys.float_info.max
"""Bound given to unbounded numbers so that the fast check rejects NaN and inf too."""


class _Unsupported(Exception):
    """A schema the fast check cannot express exactly; its type keeps the reference check."""


def fast_type(schema: dict, name: str = "Message", strict: bool = False) -> Any | None:
    """A msgspec type accepting exactly what ``compile_schema(schema)`` accepts, or None when
    the schema uses a combination it cannot express (then only the reference check runs).
    ``strict``: every object also refuses keys its schema does not name, so that the type
    parses every value of what it accepts (it accepts a subset of the reference's)."""
    try:
        return _fast(schema, name, strict)
    except (_Unsupported, TypeError, ValueError):
        return None


def _bound(value: Any, integer: bool) -> int | float:
    if value is True or value is False or not isinstance(value, int | float):
        raise _Unsupported
    if integer and not isinstance(value, int):
        if not float(value).is_integer():
            raise _Unsupported
        return int(value)
    return value


def _fast(schema: dict, name: str, strict: bool = False) -> Any:
    kind = schema["type"]
    if "enum" in schema:
        values = tuple(schema["enum"])
        plain = {"string": str, "integer": int}.get(kind)
        others = set(schema) & {"maxLength", "minimum", "maximum"}
        if plain is None or others or not values or any(type(v) is not plain for v in values):
            raise _Unsupported
        return Literal[values]
    if kind == "object":
        return _fast_object(schema, name, strict)
    if kind == "array":
        item = _fast(schema["items"], f"{name}_item", strict) if "items" in schema else Any
        low, high = schema.get("minItems", 0), schema.get("maxItems")
        bounds = {"min_length": _bound(low, True)} if low else {}
        if high is not None:
            bounds["max_length"] = _bound(high, True)
        return Annotated[list[item], msgspec.Meta(**bounds)] if bounds else list[item]
    if kind in ("number", "integer"):
        integer = kind == "integer"
        bounds = {
            meta: _bound(schema[key], integer)
            for key, meta in (
                ("minimum", "ge"),
                ("maximum", "le"),
                ("exclusiveMinimum", "gt"),
                ("exclusiveMaximum", "lt"),
            )
            if key in schema
        }
        if integer:
            return Annotated[int, msgspec.Meta(**bounds)] if bounds else int
        if {"ge", "gt"} <= bounds.keys() or {"le", "lt"} <= bounds.keys():
            raise _Unsupported
        if "ge" not in bounds and "gt" not in bounds:
            bounds["ge"] = -FLOAT_MAX
        if "le" not in bounds and "lt" not in bounds:
            bounds["le"] = FLOAT_MAX
        return Annotated[float, msgspec.Meta(**bounds)]
    if kind == "string":
        if "maxLength" in schema:
            return Annotated[str, msgspec.Meta(max_length=_bound(schema["maxLength"], True))]
        return str
    return bool


def _fast_object(schema: dict, name: str, strict: bool = False) -> Any:
    properties = schema.get("properties", {})
    required = set(schema.get("required", ()))
    fields: list[tuple] = []
    rename: dict[str, str] = {}
    for i, key in enumerate([*properties, *sorted(required - set(properties))]):
        attr = f"f{i}"
        rename[attr] = key
        sub = _fast(properties[key], f"{name}_{i}", strict) if key in properties else Any
        fields.append((attr, sub) if key in required else (attr, sub, msgspec.UNSET))
    return msgspec.defstruct(
        name.replace(".", "_"),
        fields,
        rename=rename,
        kw_only=True,
        gc=False,  # built from parsed data, which holds no cycles: not tracked, made faster
        forbid_unknown_fields=strict or schema.get("additionalProperties", True) is False,
    )
