"""The stack files that ship with auv-hil (configs/), and the stack a command names.

Every command that takes a stack (``hil sim``, ``hil up``, ``hil campaign``'s base, the
bridge's tools) finds it here, by path or by shipped name, so a name means the same file to
each of them.
"""

from __future__ import annotations

from importlib import resources
from pathlib import Path

from runtime.config import ConfigError

DEFAULT_SCENARIOS = ("waypoints_current", "demo")
"""``hil up`` with no argument runs the first of these that ships in configs/."""


def shipped_configs() -> dict[str, Path]:
    """Stack files that ship with auv-hil, by name (file stem)."""
    root = Path(str(resources.files("configs")))
    return {p.stem: p for p in sorted(root.glob("*.yaml"))}


def find_config(name: str | None) -> Path:
    """A path, or the name of a shipped config; None means the default scenario."""
    shipped = shipped_configs()
    if name is None:
        for default in DEFAULT_SCENARIOS:
            if default in shipped:
                return shipped[default]
        raise ConfigError("no default scenario ships with this installation")
    path = Path(name)
    if path.exists():
        return path
    if name in shipped:
        return shipped[name]
    raise ConfigError(
        f"{name}: no such file, and no shipped config of that name (shipped: {', '.join(shipped)})"
    )
