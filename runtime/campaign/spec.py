"""Campaign files: the base stack, the axes and how to combine them, the seeds, the check spec.

Every run is the base stack with ``set`` and its axis values as ``--set`` overrides and its seed
as ``--seed``; each one is loaded here, before anything runs, so a bad key fails with its path
exactly as ``hil sim --set`` does.
"""

from __future__ import annotations

import copy
import hashlib
import itertools
import json
import math
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from runtime import config as config_mod
from runtime.check import _merge, load_spec, shipped_specs
from runtime.config import ConfigError, read_yaml

COMBINE = ("grid", "random", "list")

DEFAULT_FIGURES = {"messages": "run.messages"}
"""Figure columns when a campaign names none: dotted paths into ``hil check --json`` figures."""


@dataclass(frozen=True)
class Run:
    """One run of a campaign: its id, axis values, seed and the warnings its config gives."""

    id: str
    values: dict[str, Any]
    seed: int
    warnings: tuple[str, ...] = ()

    def overrides(self, fixed: Mapping[str, Any]) -> dict[str, Any]:
        """Every ``--set`` of this run: the campaign's fixed ones, then its axis values."""
        return {**fixed, **self.values}


@dataclass
class Campaign:
    """A loaded campaign file: base stack, fixed overrides, axes, runs and report settings."""

    name: str
    source: Path
    base: Path
    fixed: dict[str, Any]
    axes: dict[str, list[Any] | dict[str, Any]]
    runs: list[Run]
    check: dict[str, Any]
    figures: dict[str, str]
    duration: float
    time_limit: float
    epoch_ns: int
    heatmap: tuple[str, str] | None = None
    distribution: str | None = None
    worst: int = 5
    worst_by: str | None = None
    description: str = ""


def run_id(base: str, values: Mapping[str, Any], fixed: Mapping[str, Any], seed: int) -> str:
    """A run's id: a hash of the base stack's name, every override and the seed."""
    text = json.dumps(
        {"base": base, "set": {**fixed, **values}, "seed": seed}, sort_keys=True, default=str
    )
    return hashlib.sha256(text.encode()).hexdigest()[:12]


def _axis_values(where: str, axis: Any) -> list[Any]:
    """The grid values of one axis: a list, or {from, to, step} / {from, to, count}."""
    if isinstance(axis, list):
        if not axis:
            raise ConfigError(f"{where}: an axis needs at least one value")
        return list(axis)
    if not isinstance(axis, Mapping) or "from" not in axis or "to" not in axis:
        raise ConfigError(f"{where}: expected a list of values or {{from, to, step | count}}")
    lo, hi = axis["from"], axis["to"]
    if not all(isinstance(v, int | float) and not isinstance(v, bool) for v in (lo, hi)):
        raise ConfigError(f"{where}: from and to must be numbers")
    if "count" in axis:
        count = axis["count"]
        if not isinstance(count, int) or count < 1:
            raise ConfigError(f"{where}.count: expected a positive integer, got {count!r}")
        return [float(v) for v in np.linspace(lo, hi, count)]
    step = axis.get("step")
    if not isinstance(step, int | float) or step <= 0:
        raise ConfigError(f"{where}.step: expected a positive number, got {step!r}")
    n = math.floor((hi - lo) / step + 1e-9) + 1
    return [round(lo + i * step, 12) for i in range(n)]


def _sample(where: str, axis: Any, rng: np.random.Generator) -> Any:
    """One random value of an axis: uniform over {from, to}, or one of a list."""
    if isinstance(axis, Mapping) and "from" in axis and "to" in axis and "count" not in axis:
        return float(rng.uniform(axis["from"], axis["to"]))
    values = _axis_values(where, axis)
    return values[int(rng.integers(len(values)))]


def _combinations(raw: Mapping[str, Any], axes: Mapping[str, Any]) -> list[dict[str, Any]]:
    combine = raw.get("combine", "grid")
    kind = next(iter(combine)) if isinstance(combine, Mapping) else combine
    if kind not in COMBINE:
        raise ConfigError(f"combine: expected one of {', '.join(COMBINE)}, got {combine!r}")
    names = list(axes)
    if kind == "grid":
        grids = [_axis_values(f"axes.{n}", axes[n]) for n in names]
        return [dict(zip(names, point, strict=True)) for point in itertools.product(*grids)]
    if kind == "random":
        options = combine["random"] if isinstance(combine, Mapping) else {}
        n, seed = (options or {}).get("n"), (options or {}).get("seed", 0)
        if not isinstance(n, int) or n < 1:
            raise ConfigError(f"combine.random.n: expected a positive integer, got {n!r}")
        rng = np.random.default_rng(seed)
        return [{a: _sample(f"axes.{a}", axes[a], rng) for a in names} for _ in range(n)]
    points = raw.get("points")
    if not isinstance(points, list) or not points:
        raise ConfigError("points: combine: list needs a list of {axis: value} mappings")
    for i, point in enumerate(points):
        if not isinstance(point, Mapping) or set(point) - set(names):
            raise ConfigError(f"points[{i}]: expected values of the axes {names}, got {point!r}")
    return [dict(p) for p in points]


def _check_spec(raw: Any, source: Path) -> dict[str, Any]:
    """The ``hil check`` spec every run is held to: a spec file, or one written inline."""
    if raw is None:
        return load_spec(shipped_specs() / "default.yaml")
    if isinstance(raw, str):
        path = (source.parent / raw).resolve()
        if not path.exists():
            path = shipped_specs() / f"{raw}.yaml"
        if not path.exists():
            raise ConfigError(f"check: {raw}: no such spec file, nor a shipped spec of that name")
        return load_spec(path)
    if not isinstance(raw, Mapping):
        raise ConfigError("check: expected a spec file name or a spec mapping")
    spec = copy.deepcopy(dict(raw))
    base = spec.pop("extends", None)
    if base is None:
        return spec
    return _merge(_check_spec(base, source), spec)


def _number(raw: Mapping[str, Any], key: str, default: float | None) -> float:
    value = raw.get(key, default)
    if not isinstance(value, int | float) or isinstance(value, bool) or value <= 0:
        raise ConfigError(f"{key}: expected a positive number, got {value!r}")
    return float(value)


def load(path: Path, find_config: Any) -> Campaign:
    """Read and check a campaign file; ``find_config`` resolves the base stack's name."""
    path = Path(path)
    raw = read_yaml(path)
    if not isinstance(raw, dict):
        raise ConfigError(f"{path}: a campaign file must be a mapping")
    known = {
        "name", "description", "base", "set", "axes", "combine", "points", "seeds", "check",
        "figures", "duration", "time_limit", "epoch_ns", "report",
    }  # fmt: skip
    for key in raw:
        if key not in known:
            raise ConfigError(f"{key}: unknown campaign key (known: {', '.join(sorted(known))})")
    if "base" not in raw:
        raise ConfigError("base: a campaign needs a base stack (a file or shipped config name)")
    base_name = str(raw["base"])
    local = path.parent / base_name
    base = local.resolve() if local.exists() else Path(find_config(base_name)).resolve()
    fixed = dict(raw.get("set") or {})
    axes = raw.get("axes") or {}
    if not isinstance(axes, Mapping) or not axes:
        raise ConfigError("axes: expected a mapping of config key -> values")
    seeds = raw.get("seeds", [0])
    if isinstance(seeds, int):
        seeds = list(range(seeds))
    if not isinstance(seeds, list) or not all(isinstance(s, int) and s >= 0 for s in seeds):
        raise ConfigError(f"seeds: expected a list of non-negative integers, got {seeds!r}")
    try:
        base_stack = config_mod.load(base, fixed)
    except ConfigError as error:
        raise ConfigError(f"set: {error}") from None
    duration = _number(raw, "duration", base_stack.config["clock"].get("duration"))
    fixed = {"clock.duration": duration, **fixed}
    runs: list[Run] = []
    seen: set[str] = set()
    for values in _combinations(raw, axes):
        try:
            stack = config_mod.load(base, {**fixed, **values})
        except ConfigError as error:
            raise ConfigError(f"axes: {error}") from None
        for seed in seeds:
            rid = run_id(base_stack.name, values, fixed, seed)
            if rid not in seen:
                seen.add(rid)
                runs.append(Run(rid, values, seed, tuple(stack.warnings)))
    report = raw.get("report") or {}
    heatmap = report.get("heatmap") or list(axes)[:2]
    if len(heatmap) != 2 or any(a not in axes for a in heatmap):
        heatmap = None
    figures = dict(raw.get("figures") or DEFAULT_FIGURES)
    return Campaign(
        name=str(raw.get("name", path.stem)),
        source=path.resolve(),
        base=base,
        fixed=fixed,
        axes=dict(axes),
        runs=runs,
        check=_check_spec(raw.get("check"), path),
        figures=figures,
        duration=duration,
        time_limit=_number(raw, "time_limit", max(60.0, duration)),
        epoch_ns=int(raw.get("epoch_ns", 0)),
        heatmap=tuple(heatmap) if heatmap else None,
        distribution=report.get("distribution"),
        worst=int(report.get("worst", 5)),
        worst_by=report.get("worst_by", report.get("distribution")),
        description=str(raw.get("description", "")),
    )
