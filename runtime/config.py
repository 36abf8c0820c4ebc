"""Stack files: load the YAML, check every key with its path, and resolve the node graph.

A bad config fails here, before any process starts, with an error such as
``nodes.sensors.position.rate: expected > 0, got -1``.
"""

from __future__ import annotations

import copy
import math
import re
from collections.abc import Mapping
from dataclasses import dataclass, field
from functools import reduce
from importlib import resources
from pathlib import Path
from typing import Any

import yaml

from runtime import keys
from runtime.node import Node, NodeSpec, Port, period_ns, resolve_type
from runtime.schema import Invalid, apply_defaults, compile_schema

_WARP = re.compile(r"^warp=([0-9]*\.?[0-9]+)$")

RUNTIME_SCHEMA: dict = {
    "type": "object",
    "properties": {
        "name": {"type": "string", "maxLength": 80},
        "seed": {"type": "integer", "minimum": 0, "default": 0},
        "description": {"type": "string"},
        "clock": {
            "type": "object",
            "default": {},
            "properties": {
                "mode": {"type": "string", "default": "lockstep"},
                "duration": {"type": "number", "exclusiveMinimum": 0},
                "epoch_ns": {"type": "integer", "minimum": 0},
                "start_timeout": {"type": "number", "exclusiveMinimum": 0, "default": 30.0},
                "step_timeout": {"type": "number", "exclusiveMinimum": 0, "default": 10.0},
                "stats_period": {"type": "number", "exclusiveMinimum": 0, "default": 1.0},
                "slot": {"type": "number", "minimum": 0, "default": 0.002},
                "priority": {"type": "integer", "minimum": 0, "maximum": 99, "default": 0},
                "spin": {"type": "number", "minimum": 0, "maximum": 0.01, "default": 0.0003},
                "stagger": {"type": "number", "minimum": 0, "default": 0.0005},
            },
        },
        "vehicle": {
            "type": "object",
            "default": {},
            "properties": {"id": {"type": "string", "default": "sirene"}},
        },
        "zenoh": {
            "type": "object",
            "default": {},
            "properties": {
                "listen": {
                    "type": "array",
                    "items": {"type": "string"},
                    "default": ["tcp/127.0.0.1:7447"],
                },
                "connect": {"type": "array", "items": {"type": "string"}, "default": []},
                "multicast_scouting": {"type": "boolean", "default": False},
                "lease_ms": {"type": "integer", "minimum": 100, "default": 1000},
                "config": {"type": "object", "additionalProperties": True, "default": {}},
                "router": {"type": "object", "additionalProperties": True, "default": {}},
                "credentials": {"type": "string"},
                "identity": {"type": "string", "maxLength": 80},
            },
        },
        "record": {
            "type": "object",
            "default": {},
            "properties": {
                "enabled": {"type": "boolean", "default": True},
                "dir": {"type": "string", "default": "runs"},
                "chunk_size": {"type": "integer", "minimum": 1024, "default": 262144},
                "flush_period": {"type": "number", "exclusiveMinimum": 0, "default": 1.0},
                "stall_s": {
                    "type": "number",
                    "exclusiveMinimum": 0,
                    "default": 5.0,
                    "description": "a write that takes longer is reported as a stall [s]",
                },
                "split": {
                    "type": "object",
                    "default": {},
                    "description": "close one file and open the next at a size or a duration",
                    "properties": {
                        "size": {
                            "type": "string",
                            "description": "bytes per file: 512MB, 2GiB, 1048576",
                        },
                        "duration": {
                            "type": "number",
                            "exclusiveMinimum": 0,
                            "description": "run time per file [s]",
                        },
                    },
                },
            },
        },
        "schemas": {"type": "array", "items": {"type": "string"}, "default": []},
        "check": {
            "type": "object",
            "default": {},
            "description": "the hil check spec the stack's runs are held to",
            "properties": {
                "spec": {
                    "type": "string",
                    "description": "a shipped spec name or a path relative to the stack file",
                },
                "reason": {
                    "type": "string",
                    "description": "why that spec (filled in at load, need not be set)",
                },
            },
        },
        "nodes": {"type": "object", "additionalProperties": True},
        "processes": {
            "type": "object",
            "default": {},
            "additionalProperties": True,
            "description": "process name -> the nodes it hosts (unlisted nodes: one each)",
        },
    },
    "required": ["name", "nodes"],
}

ON_FAILURE = {
    "type": "object",
    "default": {},
    "description": "what the orchestrator does when the node dies: ``abort`` (the default, "
    "same as restart: 0) or restart up to ``restart`` times, waiting ``backoff`` seconds "
    "before the first restart and ``factor`` times longer before each next one",
    "properties": {
        "restart": {"type": "integer", "minimum": 0, "maximum": 1000, "default": 0},
        "backoff": {"type": "number", "minimum": 0, "maximum": 3600, "default": 1.0},
        "factor": {"type": "number", "minimum": 1, "maximum": 100, "default": 2.0},
        "backoff_max": {"type": "number", "exclusiveMinimum": 0, "default": 30.0},
    },
}

_NODE_COMMON = {
    "type": {"type": "string"},
    "rate": {"type": "number", "exclusiveMinimum": 0},
    "enabled": {"type": "boolean", "default": True},
    "on_failure": ON_FAILURE,
}


RESERVED_NAMES = frozenset({"recorder"})
MIN_TICK_NS = 1_000_000
"""The smallest base tick a stack may have: every node period is a multiple of it."""


class ConfigError(ValueError):
    """A stack file is not valid; the message starts with the path of the offending key."""


def closed(schema: dict) -> dict:
    """A copy of ``schema`` in which every object with properties rejects unknown keys."""
    out = copy.deepcopy(schema)

    def walk(node: dict) -> None:
        if node.get("type") == "object" and "properties" in node:
            node.setdefault("additionalProperties", False)
            for sub in node["properties"].values():
                walk(sub)
        if node.get("type") == "array" and isinstance(node.get("items"), dict):
            walk(node["items"])

    walk(out)
    return out


class _UniqueKeyLoader(getattr(yaml, "CSafeLoader", yaml.SafeLoader)):  # type: ignore[misc]
    """A YAML loader that refuses duplicate keys instead of keeping the last one; on libyaml's
    parser where PyYAML has it (several times faster than the pure-Python one)."""


def _mapping(loader: _UniqueKeyLoader, node: yaml.MappingNode) -> dict:
    seen: dict = {}
    path = loader.__dict__.setdefault("key_path", [])  # keys of the mappings being built
    for key_node, value_node in node.value:
        key = loader.construct_object(key_node, deep=True)
        if key in seen:
            line = key_node.start_mark.line + 1
            where = ".".join(str(k) for k in [*path, key])
            raise ConfigError(f"{where}: duplicate key {key!r} (line {line})")
        path.append(key)
        try:
            seen[key] = loader.construct_object(value_node, deep=True)
        finally:
            path.pop()
    return seen


_UniqueKeyLoader.add_constructor(yaml.resolver.BaseResolver.DEFAULT_MAPPING_TAG, _mapping)


def parse_clock(mode: str) -> tuple[str, float]:
    """``lockstep`` | ``realtime`` | ``warp=N`` -> (mode, warp factor)."""
    if mode in ("lockstep", "inprocess"):
        return mode, 0.0
    if mode == "realtime":
        return "realtime", 1.0
    match = _WARP.match(mode)
    if match and float(match.group(1)) > 0:
        return "realtime", float(match.group(1))
    raise ConfigError(f"clock.mode: expected lockstep, realtime or warp=N (N > 0), got {mode!r}")


@dataclass
class Stack:
    """A validated stack: the resolved config (defaults filled in) and its node graph."""

    config: dict
    source: Path | None
    classes: dict[str, type[Node]]
    nodes: dict[str, Node] = field(default_factory=dict)
    warnings: list[str] = field(default_factory=list)

    @property
    def name(self) -> str:
        return self.config["name"]

    @property
    def vehicle(self) -> str:
        return self.config["vehicle"]["id"]

    @property
    def seed(self) -> int:
        return self.config["seed"]

    def schema_dirs(self) -> list[Path]:
        """Extra schema folders, relative to the stack file."""
        base = self.source.parent if self.source else Path.cwd()
        return [(base / p).resolve() for p in self.config["schemas"]]

    def spec(self, name: str) -> NodeSpec:
        """The NodeSpec of node ``name``."""
        return NodeSpec(name, self.config["nodes"][name], self.config, self.seed)

    def build(self, name: str) -> Node:
        """A fresh instance of node ``name`` (for an executor: never shared between runs)."""
        return self.classes[name](self.spec(name))

    def topics(self) -> dict[str, Port]:
        """Every output port of the stack by topic."""
        return {topic: port for node in self.nodes.values() for topic, port in node.outputs.items()}

    def processes(self) -> dict[str, list[str]]:
        """Process name -> the nodes it hosts, every node in exactly one (resolved at load)."""
        return self.config["processes"]

    def process_of(self) -> dict[str, str]:
        """Node name -> the name of the process that hosts it."""
        return {node: name for name, members in self.processes().items() for node in members}

    def publisher_of(self) -> dict[str, str]:
        """Topic -> name of the node that publishes it."""
        return {topic: node.name for node in self.nodes.values() for topic in node.outputs}

    def base_period_ns(self) -> int:
        """The lockstep tick: the greatest common divisor of every node's period [ns]."""
        return reduce(math.gcd, (node.period_ns for node in self.nodes.values()))

    def graph(self) -> dict:
        """The node graph as plain data, for metadata and for other processes."""
        return {
            name: {
                "type": self.config["nodes"][name].get("type", name),
                "rate": node.rate,
                "inputs": {t: p.type for t, p in node.inputs.items()},
                "outputs": {t: {"type": p.type, "rate": p.rate} for t, p in node.outputs.items()},
            }
            for name, node in self.nodes.items()
        }


def read_yaml(path: Path) -> Any:
    """The YAML document in ``path`` (duplicate keys refused); a ConfigError that names the file
    when it cannot be read or parsed. Stack, spec and campaign files are all read here."""
    try:
        text = path.read_text()
    except OSError as error:
        raise ConfigError(f"{path}: {error.strerror}") from None
    try:
        return yaml.load(text, Loader=_UniqueKeyLoader)
    except yaml.YAMLError as error:
        raise ConfigError(f"{path}: not valid YAML: {error}") from None
    except ConfigError as error:
        raise ConfigError(f"{path}: {error}") from None


def shipped_configs() -> dict[str, Path]:
    """Stack files that ship with auv-hil, by name (file stem)."""
    root = Path(str(resources.files("configs")))
    return {p.stem: p for p in sorted(root.glob("*.yaml"))}


def shipped_specs() -> Path:
    """The folder of the shipped ``hil check`` specs (``configs/specs``)."""
    return Path(str(resources.files("configs"))) / "specs"


def find_stack(name: str, folder: Path | None = None) -> Path:
    """A stack file ``name`` (relative to ``folder``, default the working directory), or the
    name of a shipped scenario: the one lookup of the commands and of ``extends:``."""
    path = Path(name) if folder is None else folder / name
    if path.exists():
        return path
    shipped = shipped_configs()
    if name in shipped:
        return shipped[name]
    raise ConfigError(
        f"{name}: no such file, and no shipped config of that name (shipped: {', '.join(shipped)})"
    )


def find_spec(name: str, folder: Path | None = None) -> Path:
    """A spec file ``name`` (relative to ``folder``, default the working directory), or the
    name of a shipped spec (``configs/specs/<name>.yaml``)."""
    path = Path(name) if folder is None else folder / name
    if path.is_file():
        return path.resolve()
    shipped = shipped_specs() / f"{name}.yaml"
    if "/" not in name and shipped.is_file():
        return shipped
    names = ", ".join(p.stem for p in sorted(shipped_specs().glob("*.yaml")))
    raise ConfigError(
        f"{name}: no such spec file, and no shipped spec of that name (shipped: {names})"
    )


def spec_ref(path: Path) -> str:
    """How a stack records its spec: a shipped spec by name (so that the run can be checked on
    another installation), any other by its absolute path."""
    path = Path(path)
    return path.stem if path.parent == shipped_specs() else str(path.resolve())


def load(path: str | Path, overrides: Mapping[str, Any] | None = None) -> Stack:
    """Load and check the stack file at ``path`` (optionally with dotted-key overrides). An
    error names the offending key and the file it came from (or ``--set``)."""
    path = Path(path)
    raw = read_yaml(path)
    chain: list[tuple[Path, Any]] = [(path, copy.deepcopy(raw))]
    if isinstance(raw, dict) and "extends" in raw:
        raw = _extend(raw, path, seen=(path.resolve(),), chain=chain)
    if isinstance(raw, dict):
        chosen = _chosen_spec(chain)
        if chosen is not None:
            raw["check"] = {**(raw.get("check") or {}), **chosen}
    try:
        return from_dict(raw, path, overrides)
    except ConfigError as error:
        raise ConfigError(_name_the_file(str(error), chain, overrides or {})) from None


def _extend(
    raw: dict, path: Path, seen: tuple[Path, ...], chain: list[tuple[Path, Any]] | None = None
) -> dict:
    """Resolve ``extends: other`` (a file relative to ``path``, or a shipped scenario's name):
    the other file, merged with this one's keys by ``merge_stacks``. Lets a scenario's noiseless
    twin, or a user's stack, state only what differs. ``chain`` collects every file read."""
    base_name = raw.pop("extends")
    if not isinstance(base_name, str):
        raise ConfigError(f"{path}: extends: expected a file name, got {base_name!r}")
    try:
        found = find_stack(base_name, path.parent)
    except ConfigError as error:
        raise ConfigError(f"{path}: extends: {error}") from None
    base_path = found.resolve()
    if base_path in seen:
        raise ConfigError(f"{path}: extends: {base_name} includes itself")
    base = read_yaml(base_path)
    if not isinstance(base, dict):
        raise ConfigError(f"{base_path}: a stack file must be a mapping")
    if chain is not None:
        chain.append((base_path, copy.deepcopy(base)))
    if "extends" in base:
        base = _extend(base, base_path, (*seen, base_path), chain)
    try:
        return merge_stacks(base, raw)
    except ConfigError as error:
        raise ConfigError(f"{error} (in {path})") from None


def node_type(name: str, section: Any) -> str:
    """The type of node ``name`` given its section: its ``type``, else its name."""
    return section.get("type", name) if isinstance(section, Mapping) else name


def merge_stacks(base: dict, top: Mapping[str, Any]) -> dict:
    """``top`` over ``base``: mappings merge and everything else replaces, except that a node
    section whose ``type`` differs from the base's replaces the base's section whole (none of
    the old type's keys survive). A ``null`` node section over a base's node is refused: it
    would give the node its defaults, where a user means to remove it (``enabled: false``)."""
    nodes = top.get("nodes")
    if not (isinstance(nodes, Mapping) and isinstance(base.get("nodes"), dict)):
        return _deep_merge(base, top)
    out = _deep_merge(base, {k: v for k, v in top.items() if k != "nodes"})
    merged = dict(out["nodes"])
    for name, section in nodes.items():
        old = merged.get(name)
        if name in merged and section is None:
            raise ConfigError(
                f"nodes.{name}: null would give {node_type(name, old)} its defaults; to remove "
                f"the node write {{enabled: false}}, to replace it give its type"
            )
        if isinstance(section, Mapping) and isinstance(old, dict):
            if node_type(name, section) != node_type(name, old):
                merged[name] = copy.deepcopy(dict(section))
            else:
                merged[name] = _deep_merge(old, section)
        else:
            merged[name] = copy.deepcopy(section)
    out["nodes"] = merged
    return out


def _deep_merge(base: dict, top: Mapping[str, Any]) -> dict:
    out = copy.deepcopy(base)
    for key, value in top.items():
        if isinstance(value, Mapping) and isinstance(out.get(key), dict):
            out[key] = _deep_merge(out[key], value)
        else:
            out[key] = copy.deepcopy(value)
    return out


def _chosen_spec(chain: list[tuple[Path, Any]]) -> dict[str, str] | None:
    """The spec a stack is held to, from the first file of its ``extends`` chain (itself first)
    that names one in ``check.spec`` or is a shipped scenario (whose spec is
    ``configs/specs/<name>.yaml``, or the default one); None when no file decides (the check
    then takes the spec named after the run, or the default)."""
    top = chain[0][0]
    shipped = {p.resolve() for p in shipped_configs().values()}
    for path, raw in chain:
        through = "" if path is top else f", which {top} extends"
        section = raw.get("check") if isinstance(raw, dict) else None
        spec = section.get("spec") if isinstance(section, Mapping) else None
        if isinstance(spec, str):
            try:
                found = find_spec(spec, path.parent)
            except ConfigError as error:
                raise ConfigError(f"check.spec: {error} (in {path})") from None
            reason = section.get("reason") or f"check.spec of {path}{through}"
            return {"spec": spec_ref(found), "reason": str(reason)}
        if path.resolve() in shipped:
            own = shipped_specs() / f"{path.stem}.yaml"
            ref = path.stem if own.is_file() else "default"
            return {"spec": ref, "reason": f"the spec of the shipped scenario {path.stem}{through}"}
    return None


def _paths(data: Any, prefix: str = "") -> set[str]:
    """Every dotted key path of a nested mapping, its inner mappings' paths included."""
    out: set[str] = set()
    if isinstance(data, Mapping):
        for key, value in data.items():
            here = f"{prefix}{key}"
            out.add(here)
            out |= _paths(value, here + ".")
    return out


def _name_the_file(message: str, chain: list[tuple[Path, Any]], overrides: Mapping) -> str:
    """``message`` (which starts with a key path) with the file that key came from: the file
    of the chain, or ``--set``, that holds the longest part of the path (the nearer one on a
    tie: it is the one that won the merge)."""
    where = message.split(": ", 1)[0]
    sources: list[tuple[str, set[str]]] = [("--set", set())]
    for dotted in overrides:
        parts = str(dotted).split(".")
        sources[0][1].update(".".join(parts[: i + 1]) for i in range(len(parts)))
    sources += [(str(path), _paths(raw)) for path, raw in chain]
    best, depth = str(chain[0][0]), 0
    for source, paths in sources:
        for p in paths:
            if (where == p or where.startswith(p + ".")) and p.count(".") + 1 > depth:
                best, depth = source, p.count(".") + 1
    return f"{message} (from --set)" if best == "--set" else f"{message} (in {best})"


def set_dotted(config: dict, dotted: str, value: Any) -> None:
    """Set ``a.b.c`` in a nested dict, creating objects on the way."""
    *parents, last = dotted.split(".")
    node = config
    for part in parents:
        node = node.setdefault(part, {})
        if not isinstance(node, dict):
            raise ConfigError(f"{dotted}: {part} is not an object")
    node[last] = value


def _types_first(overrides: Mapping[str, Any]) -> list[tuple[str, Any]]:
    """The overrides with every ``nodes.<name>.type`` first: a new type's section starts empty,
    and the other overrides of that node then fill it, whatever order they were given in."""
    items = list(overrides.items())
    return sorted(items, key=lambda item: not _is_type_key(item[0]))


def _is_type_key(dotted: str) -> bool:
    parts = dotted.split(".")
    return len(parts) == 3 and parts[0] == "nodes" and parts[2] == "type"


def _override(raw: dict, dotted: str, value: Any) -> None:
    """One ``--set``: by ``set_dotted``, with the stack file's rules: a node ``type`` other than
    the node's replaces its section (as ``merge_stacks`` does); a ``null`` node is refused;
    ``check.spec`` is looked up at once (relative to the working directory)."""
    nodes = raw.get("nodes")
    parts = dotted.split(".")
    if isinstance(nodes, dict) and parts[0] == "nodes" and len(parts) >= 2 and parts[1] in nodes:
        name, old = parts[1], nodes[parts[1]]
        if len(parts) == 2 and value is None:
            raise ConfigError(
                f"{dotted}: null would give {node_type(name, old)} its defaults; to remove the "
                f"node set nodes.{name}.enabled=false, to replace it give its type"
            )
        if _is_type_key(dotted) and isinstance(old, dict) and value != node_type(name, old):
            nodes[name] = {}
    if dotted == "check.spec" and isinstance(value, str):
        try:
            value = spec_ref(find_spec(value))
        except ConfigError as error:
            raise ConfigError(f"check.spec: {error}") from None
        set_dotted(raw, "check.reason", "set by --set check.spec")
    set_dotted(raw, dotted, value)


def from_dict(
    raw: Any, source: Path | None = None, overrides: Mapping[str, Any] | None = None
) -> Stack:
    """Check a stack given as data, build every node once to read its declarations."""
    if not isinstance(raw, dict):
        raise ConfigError("<root>: a stack file must be a mapping")
    raw = copy.deepcopy(raw)
    for dotted, value in _types_first(overrides or {}):
        _override(raw, dotted, value)
    if not isinstance(raw.get("nodes"), dict) or not raw["nodes"]:
        raise ConfigError("nodes: expected a mapping of at least one node")
    classes: dict[str, type[Node]] = {}
    for name, section in raw["nodes"].items():
        where = f"nodes.{name}"
        _check_name("node name", name, where)
        if section is None:
            section = raw["nodes"][name] = {}
        if not isinstance(section, dict):
            raise ConfigError(f"{where}: expected a mapping, got {section!r}")
        if section.get("on_failure") == "abort":
            section["on_failure"] = {"restart": 0}
        type_name = section.get("type", name)
        if not isinstance(type_name, str):
            raise ConfigError(f"{where}.type: expected a string, got {type_name!r}")
        try:
            classes[name] = resolve_type(type_name)
        except (LookupError, ImportError) as error:
            raise ConfigError(f"{where}.type: {error}") from None
    schema = closed(_stack_schema(classes))
    try:
        config = apply_defaults(schema, raw)
        compile_schema(schema, "stack")(config, "")
    except Invalid as error:
        raise ConfigError(str(error)) from None
    config["processes"] = _resolve_processes(config["processes"], config["nodes"])
    config["nodes"] = {n: s for n, s in config["nodes"].items() if s.get("enabled", True)}
    parse_clock(config["clock"]["mode"])
    classes = {name: cls for name, cls in classes.items() if name in config["nodes"]}
    try:
        keys.check_name("vehicle.id", config["vehicle"]["id"])
    except ValueError as error:
        raise ConfigError(f"vehicle.id: {error}") from None
    stack = Stack(config, source.resolve() if source else None, classes)
    _resolve_graph(stack)
    return stack


def _check_name(kind: str, name: str, where: str) -> None:
    """A node or process name must be one legal key chunk and not one the runtime uses."""
    try:
        keys.check_name(kind, name)
    except ValueError as error:
        raise ConfigError(f"{where}: {error}") from None
    if name in RESERVED_NAMES:
        raise ConfigError(f"{where}: the name {name!r} is reserved by the runtime")


def _resolve_processes(groups: Any, nodes: Mapping[str, Mapping]) -> dict[str, list[str]]:
    """Every enabled node's process: the ``processes`` groups (disabled nodes left out, empty
    groups dropped), then one process per unlisted node, named after it."""
    if not isinstance(groups, dict):
        raise ConfigError(f"processes: expected a mapping of process name -> nodes, got {groups!r}")
    host: dict[str, str] = {}
    out: dict[str, list[str]] = {}
    for process, members in groups.items():
        where = f"processes.{process}"
        _check_name("process name", process, where)
        if not isinstance(members, list) or not all(isinstance(m, str) for m in members):
            raise ConfigError(f"{where}: expected a list of node names, got {members!r}")
        for member in members:
            if member not in nodes:
                raise ConfigError(f"{where}: no node {member!r} (have {sorted(nodes)})")
            if member in host:
                raise ConfigError(f"{where}: {member} is already hosted by {host[member]}")
            host[member] = process
        enabled = [n for n, sec in nodes.items() if n in members and sec.get("enabled", True)]
        if enabled:
            out[process] = enabled
    for name, section in nodes.items():
        if name in host or not section.get("enabled", True):
            continue
        if name in out:
            raise ConfigError(f"processes.{name}: a process may not take the name of node {name}")
        out[name] = [name]
    for process, members in out.items():
        if process in nodes and members != [process] and process not in members:
            raise ConfigError(
                f"processes.{process}: a process may not take the name of node {process}"
            )
    return out


PER_NODE = "per-node"
"""``hil up --processes per-node``: one process per node, whatever ``processes`` says."""


def per_node(stack: Stack) -> None:
    """Give every node of ``stack`` a process of its own (``--processes per-node``)."""
    stack.config["processes"] = {name: [name] for name in stack.nodes}


def _stack_schema(classes: Mapping[str, type[Node]]) -> dict:
    schema = copy.deepcopy(RUNTIME_SCHEMA)
    props = schema["properties"]
    node_props: dict = {}
    for name, cls in classes.items():
        params = copy.deepcopy(cls.PARAMS)
        params.setdefault("type", "object")
        params.setdefault("properties", {})
        for key, sub in _NODE_COMMON.items():
            params["properties"].setdefault(key, sub)
        node_props[name] = params
        for section, fragment in cls.STACK_SCHEMA.items():
            target = props.setdefault(section, {"type": "object", "default": {}, "properties": {}})
            target.setdefault("properties", {}).update(
                copy.deepcopy(fragment.get("properties", {}))
            )
            target.setdefault("required", [])
            target["required"] += [
                r for r in fragment.get("required", []) if r not in target["required"]
            ]
    props["nodes"] = {"type": "object", "properties": node_props}
    return schema


_UNITS = {"": 1, "B": 1, "KB": 10**3, "MB": 10**6, "GB": 10**9, "TB": 10**12,
          "KIB": 1 << 10, "MIB": 1 << 20, "GIB": 1 << 30, "TIB": 1 << 40}  # fmt: skip


def parse_size(text: str | int, where: str = "record.split.size") -> int:
    """A size in bytes from ``512MB``, ``2GiB`` or a plain number of bytes (at least 64 KiB)."""
    match = re.fullmatch(r"\s*(\d+(?:\.\d+)?)\s*([A-Za-z]*)\s*", str(text))
    unit = match.group(2).upper() if match else None
    if match is None or unit not in _UNITS:
        raise ConfigError(f"{where}: expected a size such as 512MB or 2GiB, got {text!r}")
    size = int(float(match.group(1)) * _UNITS[unit])
    if size < 65536:
        raise ConfigError(f"{where}: expected at least 64KiB, got {text!r}")
    return size


def _resolve_graph(stack: Stack) -> None:
    split = stack.config.get("record", {}).get("split") or {}
    if "size" in split:
        parse_size(split["size"])
    for name in stack.config["nodes"]:
        try:
            node = stack.build(name)
        except (ValueError, KeyError, TypeError) as error:
            text = str(error)  # a node that names the full key path keeps it as it is
            where = "" if text.startswith(f"nodes.{name}.") else f"nodes.{name}: "
            raise ConfigError(f"{where}{text}") from None
        if not node.rate:
            raise ConfigError(f"nodes.{name}.rate: the node declares no rate")
        stack.nodes[name] = node
    publishers: dict[str, str] = {}
    for name, node in stack.nodes.items():
        for topic, port in node.outputs.items():
            if topic in publishers:
                raise ConfigError(
                    f"nodes.{name}: topic {topic!r} is already published by {publishers[topic]}"
                )
            publishers[topic] = name
            if port.rate is not None:
                try:
                    period_ns(port.rate, f"nodes.{name}: output {topic} rate")
                except ValueError as error:
                    raise ConfigError(str(error)) from None
    ports = stack.topics()
    for name, node in stack.nodes.items():
        for topic, port in node.inputs.items():
            if keys.runtime_type(topic) is not None:
                continue  # published by the orchestrator (health, fault requests)
            if topic not in ports:
                stack.warnings.append(
                    f"nodes.{name}: input {topic!r} has no publisher in the stack"
                )
            elif ports[topic].type != port.type:
                raise ConfigError(
                    f"nodes.{name}: input {topic!r} expects {port.type}, "
                    f"but {publishers[topic]} publishes {ports[topic].type}"
                )
    if stack.base_period_ns() < MIN_TICK_NS:
        periods = {n: node.period_ns for n, node in stack.nodes.items()}
        raise ConfigError(
            f"nodes: the rates give a base tick of {stack.base_period_ns()} ns "
            f"(periods {periods} ns); choose rates whose periods share a divisor of at least 1 ms"
        )
    for cls in {type(node) for node in stack.nodes.values()}:
        stack.warnings.extend(cls.check_stack(stack.config))
