"""The stack a command names: a path, a shipped scenario's name, or the default scenario.

Every command that takes a stack (``hil sim``, ``hil up``, ``hil campaign``'s base, the
bridge's tools) finds it here, by path or by shipped name, with the lookup that ``extends:``
uses too (``config.find_stack``), so a name means the same file to each of them.
"""

from __future__ import annotations

from pathlib import Path

from runtime.config import ConfigError, find_stack, shipped_configs

DEFAULT_SCENARIOS = ("waypoints_current", "demo")
"""``hil up`` with no argument runs the first of these that ships in configs/."""


def find_config(name: str | None) -> Path:
    """A path, or the name of a shipped config; None means the default scenario."""
    if name is None:
        shipped = shipped_configs()
        for default in DEFAULT_SCENARIOS:
            if default in shipped:
                return shipped[default]
        raise ConfigError("no default scenario ships with this installation")
    return find_stack(name)
