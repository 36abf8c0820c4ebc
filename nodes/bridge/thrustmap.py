"""Thrust maps: thrust [N] <-> thruster setpoint (ESC pulse width [µs] or shaft speed [rpm]).

A map is a table of rows ``[thrust N, pwm µs, rpm]`` sorted by thrust, every column
non-decreasing. The rows with zero thrust are the edges of the dead band: setpoints between
them give no thrust, so a non-zero thrust command jumps over the band and zero maps to
``neutral`` (the middle of the band). Forward (thrust > 0) and reverse (< 0) are separate
branches, so the curve may be asymmetric, as a propeller's is; ``max_forward`` and
``max_reverse`` [N] limit each side (default: the table's ends). Thrust commands with
``|F| < dead_band`` [N] are treated as zero.

``scale`` multiplies the table's thrust: a bench thruster standing in for a larger one in HIL
(a T200's 50 N scaled to a Sirene-class 1500 N thruster). Everything in and out of the map is in
the scaled (plant) newtons; the table itself stays in the thruster's own.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np
import yaml

COLUMNS = ("thrust", "pwm", "rpm")
"""The table's columns: thrust [N], ESC pulse width [µs], shaft speed [rev/min]."""

MAP_SCHEMA: dict = {
    "type": "object",
    "default": {},
    "description": "thrust map of one thruster (see nodes/bridge/thrustmap.py)",
    "properties": {
        "map": {
            "type": "string",
            "default": "t200",
            "description": "shipped map name (configs/thrustmaps/NAME.yaml) or a YAML file path",
        },
        "table": {
            "type": "array",
            "description": "inline rows [thrust N, pwm us, rpm]; overrides map",
            "items": {
                "type": "array",
                "items": {"type": "number"},
                "minItems": 3,
                "maxItems": 3,
            },
        },
        "scale": {
            "type": "number",
            "exclusiveMinimum": 0,
            "default": 1.0,
            "description": "plant thrust per table thrust",
        },
        "dead_band": {
            "type": "number",
            "minimum": 0,
            "default": 0.0,
            "description": "thrust commands below this magnitude are zero [N, scaled]",
        },
        "max_forward": {"type": "number", "exclusiveMinimum": 0, "description": "[N, scaled]"},
        "max_reverse": {"type": "number", "exclusiveMinimum": 0, "description": "[N, scaled]"},
        "reversed": {
            "type": "boolean",
            "default": False,
            "description": "propeller or wiring reversed: negate the setpoint",
        },
    },
}


def shipped_map(name: str) -> Path:
    """The path of a thrust map shipped in configs/thrustmaps/."""
    return Path(str(resources.files("configs"))) / "thrustmaps" / f"{name}.yaml"


def load_table(section: Mapping[str, Any]) -> tuple[str, list[list[float]], dict[str, float]]:
    """(name, rows, neutral) of a map section: the inline ``table`` or the ``map`` file."""
    if section.get("table") is not None:
        rows = section["table"]
        return "inline", [list(map(float, row)) for row in rows], {}
    name = section.get("map", "t200")
    path = Path(name) if ("/" in name or name.endswith(".yaml")) else shipped_map(name)
    try:
        data = yaml.safe_load(path.read_text())
    except OSError as error:
        raise ValueError(f"thrust map {name!r}: {path}: {error.strerror}") from None
    if not isinstance(data, dict) or not isinstance(data.get("table"), list):
        raise ValueError(f"thrust map {name!r}: {path}: expected a mapping with a 'table' list")
    neutral = {k: float(v) for k, v in (data.get("neutral") or {}).items()}
    return str(data.get("name", name)), [list(map(float, row)) for row in data["table"]], neutral


@dataclass(frozen=True)
class ThrustMap:
    """One thruster's map; build it with ``ThrustMap.from_config`` or ``from_rows``."""

    name: str
    table: np.ndarray  # rows [thrust N (table units), pwm us, rpm]
    neutral: tuple[float, float, float]  # (0, pwm, rpm) at zero thrust
    scale: float = 1.0
    dead_band: float = 0.0
    max_forward: float = 0.0  # [N, scaled]
    max_reverse: float = 0.0  # [N, scaled], a positive number
    reversed: bool = False

    @classmethod
    def from_rows(
        cls,
        rows: Sequence[Sequence[float]],
        name: str = "inline",
        neutral: Mapping[str, float] | None = None,
        scale: float = 1.0,
        dead_band: float = 0.0,
        max_forward: float | None = None,
        max_reverse: float | None = None,
        reversed: bool = False,
    ) -> ThrustMap:
        """Check the rows (sorted, monotonic, a zero-thrust band, both directions) and build."""
        table = np.asarray(rows, dtype=float)
        if table.ndim != 2 or table.shape[1] != 3 or len(table) < 3:
            raise ValueError(f"thrust map {name}: expected at least 3 rows [thrust, pwm, rpm]")
        if not np.all(np.isfinite(table)):
            raise ValueError(f"thrust map {name}: non-finite entry")
        for j, column in enumerate(COLUMNS):
            if np.any(np.diff(table[:, j]) < 0):
                raise ValueError(f"thrust map {name}: column {column} must not decrease")
        zero = np.flatnonzero(table[:, 0] == 0.0)
        if not 1 <= len(zero) <= 2 or (len(zero) == 2 and zero[1] != zero[0] + 1):
            raise ValueError(f"thrust map {name}: expected one or two rows of zero thrust")
        if table[0, 0] >= 0 or table[-1, 0] <= 0:
            raise ValueError(f"thrust map {name}: needs both reverse and forward thrust")
        for j, column in ((1, "pwm"), (2, "rpm")):
            if np.any(np.diff(table[: zero[0] + 1, j]) <= 0) or np.any(
                np.diff(table[zero[-1] :, j]) <= 0
            ):
                raise ValueError(f"thrust map {name}: column {column} must increase with thrust")
        lo, hi = table[zero[0]], table[zero[-1]]
        neutral = dict(neutral or {})
        middle = (0.0, neutral.get("pwm", 0.5 * (lo[1] + hi[1])), neutral.get("rpm", 0.0))
        for j, column in ((1, "pwm"), (2, "rpm")):
            if not lo[j] <= middle[j] <= hi[j]:
                raise ValueError(f"thrust map {name}: neutral {column} outside the dead band")
        top = float(table[-1, 0]) * scale
        bottom = -float(table[0, 0]) * scale
        max_forward = top if max_forward is None else min(max_forward, top)
        max_reverse = bottom if max_reverse is None else min(max_reverse, bottom)
        return cls(name, table, middle, scale, dead_band, max_forward, max_reverse, reversed)

    @classmethod
    def from_config(cls, section: Mapping[str, Any]) -> ThrustMap:
        """A map from its config section (``MAP_SCHEMA``, defaults applied)."""
        name, rows, neutral = load_table(section)
        return cls.from_rows(
            rows,
            name,
            neutral,
            scale=float(section.get("scale", 1.0)),
            dead_band=float(section.get("dead_band", 0.0)),
            max_forward=section.get("max_forward"),
            max_reverse=section.get("max_reverse"),
            reversed=bool(section.get("reversed", False)),
        )

    def _branches(self) -> tuple[np.ndarray, np.ndarray]:
        zero = np.flatnonzero(self.table[:, 0] == 0.0)
        return self.table[: zero[0] + 1], self.table[zero[-1] :]

    def limit(self, thrust: float) -> tuple[float, bool]:
        """``thrust`` [N] clipped to the propeller's [-max_reverse, max_forward] (mirrored when
        ``reversed``), and whether it was clipped."""
        sign = -1.0 if self.reversed else 1.0
        propeller = sign * thrust
        if propeller > self.max_forward:
            return sign * self.max_forward, True
        if propeller < -self.max_reverse:
            return -sign * self.max_reverse, True
        return thrust, False

    def plant_limits(self) -> tuple[float, float]:
        """(lowest, highest) plant thrust [N], mirrored when the thruster is reversed."""
        if self.reversed:
            return -self.max_forward, self.max_reverse
        return -self.max_reverse, self.max_forward

    def setpoint(self, thrust: float, unit: str = "pwm") -> int:
        """The setpoint (``pwm`` µs or ``rpm``, rounded) that gives ``thrust`` [N, scaled]."""
        j = COLUMNS.index(unit)
        thrust, _ = self.limit(thrust)
        if self.reversed:
            thrust = -thrust
        if abs(thrust) < self.dead_band or thrust == 0.0:
            return round(self.neutral[j])
        reverse, forward = self._branches()
        rows = forward if thrust > 0 else reverse
        return round(float(np.interp(thrust / self.scale, rows[:, 0], rows[:, j])))

    def thrust(self, value: float, unit: str = "pwm") -> float:
        """The thrust [N, scaled] that setpoint or measurement ``value`` (``pwm`` or ``rpm``)
        gives: the inverse map; zero inside the dead band, clamped at the table's ends."""
        j = COLUMNS.index(unit)
        reverse, forward = self._branches()
        if value >= forward[0, j]:
            thrust = float(np.interp(value, forward[:, j], forward[:, 0]))
        elif value <= reverse[-1, j]:
            thrust = float(np.interp(value, reverse[:, j], reverse[:, 0]))
        else:
            thrust = 0.0
        thrust *= self.scale
        return -thrust if self.reversed else thrust

    def neutral_setpoint(self, unit: str = "pwm") -> int:
        """The setpoint of zero thrust (the middle of the dead band)."""
        return round(self.neutral[COLUMNS.index(unit)])
