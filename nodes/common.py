"""Config fragments and conversions shared by the AUV nodes (no Zenoh here either)."""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import fields
from typing import Any

from nodes.math.model import SireneParams


def number(
    description: str,
    default: float | None = None,
    minimum: float | None = None,
    exclusive_minimum: float | None = None,
    maximum: float | None = None,
) -> dict:
    """A JSON-Schema number with an optional default and bounds."""
    out: dict[str, Any] = {"type": "number", "description": description}
    if default is not None:
        out["default"] = default
    if minimum is not None:
        out["minimum"] = minimum
    if exclusive_minimum is not None:
        out["exclusiveMinimum"] = exclusive_minimum
    if maximum is not None:
        out["maximum"] = maximum
    return out


def rate(default: float) -> dict:
    """The ``rate`` key of a node [Hz]."""
    return number("step rate [Hz]", default, exclusive_minimum=0)


VEHICLE_PARAMS_SCHEMA = {
    "type": "object",
    "default": {},
    "description": "Sirene-class hydrodynamic parameters (SI); see nodes/math/model.py",
    "properties": {f.name: number(f.name) for f in fields(SireneParams)},
}

STATE_SCHEMA = {
    "type": "object",
    "default": {},
    "properties": {
        name: number(f"initial {name} (SI)", 0.0) for name in ("x", "y", "psi", "u_r", "v_r", "r")
    },
}

STACK_SCHEMA = {
    "vehicle": {
        "type": "object",
        "properties": {"initial": STATE_SCHEMA, "params": VEHICLE_PARAMS_SCHEMA},
    },
    "environment": {
        "type": "object",
        "properties": {
            "current": {
                "type": "object",
                "default": {},
                "properties": {
                    "speed": number("V_c [m/s]", 0.0, minimum=0),
                    "direction": number("phi_c [rad]", 0.0),
                },
            }
        },
    },
}
"""Top-level sections the AUV nodes read: the vehicle's initial state and model, the current."""


def vehicle_params(stack: Mapping[str, Any]) -> SireneParams:
    """The true model of the vehicle from ``vehicle.params`` (defaults: DESIGN.md set)."""
    return SireneParams.from_dict(dict(stack.get("vehicle", {}).get("params", {})))


def current(stack: Mapping[str, Any]) -> tuple[float, float, float, float]:
    """(V_c, phi_c, v_cx, v_cy) of the constant current in ``environment.current``."""
    section = stack.get("environment", {}).get("current", {})
    speed = float(section.get("speed", 0.0))
    direction = float(section.get("direction", 0.0))
    return speed, direction, speed * math.cos(direction), speed * math.sin(direction)


def wrap(angle: float) -> float:
    """Angle in [-pi, pi] [rad]."""
    return math.remainder(angle, math.tau)


def unwrap(angle: float, previous: float) -> float:
    """``angle`` moved by whole turns to lie within pi of ``previous`` (a continuous signal)."""
    return previous + math.remainder(angle - previous, math.tau)


REASON_MAX = 1000
"""Longest ``reason`` on bridge/status and mission/status (their schemas' maxLength): room for
every sentence the nodes write in full."""


def clip_words(text: str, limit: int = REASON_MAX) -> str:
    """``text`` within ``limit`` characters, cut at a word boundary (never mid-word) if at all."""
    if len(text) <= limit:
        return text
    return text[: limit - 4].rsplit(" ", 1)[0] + " ..."
