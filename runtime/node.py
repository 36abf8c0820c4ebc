"""The node API: declared ports, a rate, parameters, and ``step(t, inputs) -> outputs``.

A node never reads wall time or global random state: the executor passes ``t`` in, and random
streams come from ``self.rng(name)``, seeded from the stack seed, the node name and the stream
name. The same class runs unchanged in-process, in lockstep and in real time.
"""

from __future__ import annotations

import functools
import importlib
import json
import os
import zlib
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any, ClassVar

from runtime import keys

if TYPE_CHECKING:  # imported where used: every hil process imports this module, few use it
    import numpy as np

NODE_GROUP = "auv_hil.nodes"
NS = 1_000_000_000


@functools.lru_cache(maxsize=256)
def period_ns(rate_hz: float, where: str = "rate") -> int:
    """The period of ``rate_hz`` in integer nanoseconds; rates must give an exact period."""
    if not isinstance(rate_hz, int | float) or isinstance(rate_hz, bool) or not rate_hz > 0:
        raise ValueError(f"{where}: expected a positive number, got {rate_hz!r}")
    exact = NS / rate_hz
    period = round(exact)
    if abs(exact - period) > 1e-3:  # float noise only: 3 Hz (333333333.3 ns) is refused
        raise ValueError(f"{where}: {rate_hz} Hz has no whole-nanosecond period")
    return period


@dataclass(frozen=True)
class Port:
    """A declared input or output: topic, message type and (outputs) nominal rate [Hz]."""

    topic: str
    type: str
    rate: float | None = None


@dataclass(frozen=True)
class NodeSpec:
    """What a node is built from: its name, its config section, the whole stack and the seed."""

    name: str
    params: Mapping[str, Any]
    stack: Mapping[str, Any] = field(default_factory=dict)
    seed: int = 0

    @property
    def vehicle(self) -> str:
        """The vehicle id that namespaces this node's keys."""
        return self.stack.get("vehicle", {}).get("id", "sirene")


class Node:
    """Base class of every node: declare ports and a rate in ``__init__``, compute in ``step``.

    ``PARAMS`` is a JSON-Schema object for the node's config section (checked at load, with
    defaults applied); ``STACK_SCHEMA`` lets a node claim top-level stack sections it reads.
    """

    PARAMS: ClassVar[dict] = {"type": "object", "properties": {}}
    ORIGIN: ClassVar[bool] = False
    """True for nodes whose outputs start a data path (sensors): the age of the data behind
    any later output is measured from their stamps."""
    STACK_SCHEMA: ClassVar[dict[str, dict]] = {}
    STOPS: ClassVar[bool] = False
    """True for nodes that may end the run (``request_stop``): in lockstep every process then
    waits for their progress, so that every node stops after the same step as in ``hil sim``."""

    def __init__(self, spec: NodeSpec) -> None:
        self.spec = spec
        self.name = keys.check_name("node name", spec.name)
        self.params = spec.params
        self.inputs: dict[str, Port] = {}
        self.outputs: dict[str, Port] = {}
        self.rate: float = float(spec.params.get("rate", 0) or 0)
        self.stop_request: tuple[bool, str] | None = None
        self.epoch_ns = 0
        """Absolute time of t = 0 [ns]; set by the executor before the first step."""

    def declare_input(self, topic: str, type_name: str) -> None:
        """Declare that ``step`` reads the latest message of ``topic`` (stamped before t)."""
        self.inputs[keys.check_topic(topic)] = Port(topic, type_name)

    def declare_output(self, topic: str, type_name: str, rate: float | None = None) -> None:
        """Declare that ``step`` may return a payload for ``topic`` (nominal ``rate`` in Hz)."""
        self.outputs[keys.check_topic(topic)] = Port(topic, type_name, rate)

    def declare_rate(self, rate_hz: float) -> None:
        """Set the step rate [Hz]; it must be a whole number of nanoseconds per period."""
        period_ns(rate_hz, f"nodes.{self.name}.rate")
        self.rate = float(rate_hz)

    @property
    def period_ns(self) -> int:
        """Step period [ns]."""
        return period_ns(self.rate, f"nodes.{self.name}.rate")

    def rng(self, stream: str) -> np.random.Generator:
        """An independent generator for ``stream``, fixed by the stack seed and node name."""
        import numpy as np

        words = [zlib.crc32(self.name.encode()), zlib.crc32(stream.encode())]
        return np.random.default_rng(np.random.SeedSequence([self.spec.seed, *words]))

    def request_stop(self, ok: bool, reason: str) -> None:
        """Ask the executor to end the run after this step (e.g. mission complete or aborted)."""
        if not self.STOPS:
            raise RuntimeError(f"{self.name}: a node that ends the run must declare STOPS = True")
        self.stop_request = (ok, reason)

    def stamp_time(self, message: Mapping[str, Any]) -> float:
        """The run time [s] at which ``message`` was stamped (comparable with ``t``)."""
        stamp = message["stamp"]
        return (stamp["sec"] * NS + stamp["nsec"] - self.epoch_ns) / NS

    @staticmethod
    def due(t: float, rate_hz: float) -> bool:
        """True when time ``t`` [s] falls on a tick of ``rate_hz`` (for multi-rate outputs)."""
        return round(t * NS) % period_ns(rate_hz) == 0

    def step(self, t: float, inputs: Mapping[str, dict | None]) -> dict[str, dict]:
        """Compute outputs at time ``t`` [s] from the latest inputs; override in each node."""
        raise NotImplementedError

    @classmethod
    def check_stack(cls, stack: Mapping[str, Any]) -> list[str]:
        """Warnings about the whole stack that this node type knows to look for (e.g. gains)."""
        return []

    @classmethod
    def summarize(cls, stack: Mapping[str, Any], mcap_path: Any) -> list[str]:
        """Lines for the end-of-run report, read from the run's MCAP file (default: none)."""
        return []

    def close(self) -> None:
        """Release what the node holds (hardware links, files); called once at shutdown."""


TYPES_ENV = "HIL_NODE_TYPES"
"""What ``hil up`` hands the processes it starts: the registered node types it read (JSON, name
-> ``module:Class``), so that each does not walk every installed distribution again."""


@functools.cache
def registered_types() -> dict[str, str]:
    """The node types installed packages register (``auv_hil.nodes`` entry points: name ->
    ``module:Class``, the first of a name), read once per process, or handed down by ``hil up``
    (``TYPES_ENV``): reading them walks every installed distribution (50-100 ms)."""
    handed = os.environ.get(TYPES_ENV)
    if handed:
        return json.loads(handed)
    from importlib.metadata import entry_points

    found: dict[str, str] = {}
    for ep in entry_points(group=NODE_GROUP):
        found.setdefault(ep.name, ep.value)
    return found


def resolve_type(type_name: str) -> type[Node]:
    """The Node class for ``type_name``: a registered name, or ``package.module:Class``."""
    target = type_name if ":" in type_name else registered_types().get(type_name)
    if target is None:
        known = sorted(registered_types())
        raise LookupError(f"unknown node type {type_name!r} (registered: {known})")
    module_name, _, attribute = target.partition(":")
    cls: Any = importlib.import_module(module_name)
    for part in attribute.split("."):
        cls = getattr(cls, part, None)
    if not (isinstance(cls, type) and issubclass(cls, Node)):
        raise LookupError(f"{type_name!r} is not a Node class")
    return cls
