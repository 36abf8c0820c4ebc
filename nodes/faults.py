"""Fault injection, after PX4's failure-injection types: pure, seeded, scheduled by run time t.

A fault corrupts one signal (a sensor's sample, one thruster's thrust) from ``start`` for
``duration`` seconds of run time (no duration: to the end of the run):

- ``off``: the signal is lost (a sensor publishes nothing, a thruster gives no thrust);
- ``stuck``: the value is frozen at the last one before the fault began;
- ``garbage``: random bytes (``garbage: bytes``) or a payload of wrong types
  (``garbage: types``) go out on the wire instead of the message;
- ``wrong``: ``scale * value + offset`` on every element (a weak thruster: ``scale: 0.5``);
- ``slow``: the rate is divided by ``divisor`` (sensors publish every n-th sample, thrusters
  update their output every n-th step and hold it between);
- ``delayed``: the value is released ``latency + U(0, jitter)`` seconds after it was taken;
- ``intermittent``: each sample is lost with probability ``p``.

Several active faults on one signal apply in the order they were configured. Random draws come
from the generator the node passes in (``Node.rng``), never from global state or the wall clock.
``FaultSet.update(t)`` reports every start and end (and every refused request) as an event for
the ``faults/events/<node>`` topic (schemas/hil.FaultEvent.json).
"""

from __future__ import annotations

import json
import math
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np

FAULT_TYPES = ("off", "stuck", "garbage", "wrong", "slow", "delayed", "intermittent")
GARBAGE_KINDS = ("bytes", "types")
THRUSTERS = ("left", "right")
BOTH = "both"

Sample = tuple[float, ...]


def fault_schema(targets: Iterable[str] | None = None, default_target: str | None = None) -> dict:
    """JSON Schema of one fault entry; with ``targets``, a ``target`` key chooses among them."""
    props: dict[str, Any] = {
        "type": {"type": "string", "enum": list(FAULT_TYPES)},
        "start": {"type": "number", "minimum": 0, "default": 0.0, "description": "run time [s]"},
        "duration": {"type": "number", "exclusiveMinimum": 0, "description": "[s]; omit: no end"},
        "offset": {"type": "number", "default": 0.0, "description": "wrong: added [SI]"},
        "scale": {"type": "number", "default": 1.0, "description": "wrong: factor"},
        "divisor": {"type": "integer", "minimum": 1, "default": 2, "description": "slow"},
        "latency": {"type": "number", "minimum": 0, "default": 0.5, "description": "delayed [s]"},
        "jitter": {"type": "number", "minimum": 0, "default": 0.0, "description": "delayed [s]"},
        "p": {"type": "number", "minimum": 0, "maximum": 1, "default": 0.5},
        "garbage": {"type": "string", "enum": list(GARBAGE_KINDS), "default": "bytes"},
    }
    if targets is not None:
        props["target"] = {"type": "string", "enum": list(targets)}
        if default_target is not None:
            props["target"]["default"] = default_target
    return {"type": "object", "required": ["type"], "properties": props}


def faults_schema(targets: Iterable[str] | None = None, default_target: str | None = None) -> dict:
    """JSON Schema of a list of faults (``faults: [...]`` in the stack file)."""
    return {
        "type": "array",
        "default": [],
        "maxItems": 64,
        "items": fault_schema(targets, default_target),
        "description": "injected faults (nodes/faults.py)",
    }


@dataclass(frozen=True)
class Fault:
    """One scheduled fault on ``target`` (a sensor name, ``left``, ``right`` or ``both``)."""

    type: str
    target: str
    start: float = 0.0
    duration: float | None = None
    offset: float = 0.0
    scale: float = 1.0
    divisor: int = 2
    latency: float = 0.5
    jitter: float = 0.0
    p: float = 0.5
    garbage: str = "bytes"
    source: str = "config"
    ident: int = 0

    @classmethod
    def from_config(
        cls, entry: Mapping[str, Any], target: str, source: str = "config", ident: int = 0
    ) -> Fault:
        """A fault from a config entry or a run-time request; bad values raise ValueError."""
        kind = entry.get("type")
        if kind not in FAULT_TYPES:
            raise ValueError(f"type: expected one of {list(FAULT_TYPES)}, got {kind!r}")
        numbers = {
            k: float(entry[k])
            for k in ("start", "duration", "offset", "scale", "latency", "jitter", "p")
            if entry.get(k) is not None
        }
        if not all(math.isfinite(v) for v in numbers.values()):
            raise ValueError("fault parameters must be finite")
        fault = cls(kind, target, source=source, ident=ident, **numbers)
        if "divisor" in entry:
            fault = replace(fault, divisor=int(entry["divisor"]))
        if "garbage" in entry:
            fault = replace(fault, garbage=str(entry["garbage"]))
        if fault.start < 0 or (fault.duration is not None and fault.duration <= 0):
            raise ValueError("start must be >= 0 and duration > 0")
        if fault.divisor < 1 or not 0.0 <= fault.p <= 1.0 or fault.garbage not in GARBAGE_KINDS:
            raise ValueError("divisor >= 1, p in [0, 1], garbage: bytes or types")
        if fault.latency < 0 or fault.jitter < 0:
            raise ValueError("latency and jitter must be >= 0")
        return fault

    @property
    def end(self) -> float:
        """Run time the fault ends [s] (inf: never)."""
        return math.inf if self.duration is None else self.start + self.duration

    def active(self, t: float) -> bool:
        """True while ``start <= t < start + duration``."""
        return self.start <= t < self.end

    def applies_to(self, channel: str) -> bool:
        return self.target in (channel, BOTH)

    def event(self, node: str, what: str, t: float, detail: str = "") -> dict:
        """The ``faults/events`` payload for a start, an end or a refusal of this fault."""
        return {
            "node": node,
            "target": self.target,
            "fault": self.type,
            "event": what,
            "t": float(t),
            "source": self.source,
            "id": self.ident,
            "start": self.start,
            "duration": 0.0 if self.duration is None else self.duration,
            "offset": self.offset,
            "scale": self.scale,
            "divisor": self.divisor,
            "latency": self.latency,
            "jitter": self.jitter,
            "p": self.p,
            "garbage": self.garbage,
            "detail": detail[:200],
        }


class Lost:
    """Sentinel: the sample is lost (off, intermittent)."""


class Nothing:
    """Sentinel: nothing new this time (slow between samples, delayed before the release)."""


@dataclass(frozen=True)
class Garbage:
    """Put bad bytes on the wire instead of the message (``kind``: bytes or types)."""

    kind: str


LOST = Lost()
NOTHING = Nothing()
Outcome = Sample | Lost | Nothing | Garbage


def garbage_bytes(kind: str, fields: Iterable[str], rng: np.random.Generator) -> bytes:
    """A payload no decoder accepts: random bytes behind an invalid UTF-8 lead byte
    (``bytes``), or a JSON object whose fields have the wrong types (``types``)."""
    if kind == "bytes":
        n = int(rng.integers(1, 64))
        return b"\xff" + rng.integers(0, 256, n, dtype=np.uint8).tobytes()
    wrong: list[Any] = ["garbage", None, [1, 2], True, {"v": 1}]
    out: dict[str, Any] = {"stamp": "now", "seq": -1}
    for name in fields:
        out[name] = wrong[int(rng.integers(0, len(wrong)))]
    return json.dumps(out).encode()


@dataclass
class _Channel:
    """What the faults of one signal remember: the last clean value, the held (stuck) value,
    samples counted by ``slow`` and samples waiting to be released by ``delayed``."""

    last: Sample | None = None
    held: dict[int, Sample] = field(default_factory=dict)
    counts: dict[int, int] = field(default_factory=dict)
    pending: dict[int, list[tuple[float, Sample]]] = field(default_factory=dict)


class FaultSet:
    """Every fault of one node, each scheduled on run time, with per-signal state."""

    def __init__(self, node: str, faults: Iterable[Fault], rng: np.random.Generator) -> None:
        self.node = node
        self.faults: list[Fault] = list(faults)
        self.faults = [replace(f, ident=i) for i, f in enumerate(self.faults)]
        self.rng, self._garbage_rng = rng.spawn(2)
        self.channels: dict[str, _Channel] = {}
        self._active: set[int] = set()
        self._events: list[dict] = []
        self._next_ident = len(self.faults)

    def add(self, fault: Fault) -> Fault:
        """Schedule one more fault (a run-time request); returns it with its id."""
        fault = replace(fault, ident=self._next_ident)
        self._next_ident += 1
        self.faults.append(fault)
        return fault

    def refuse(self, t: float, request: Mapping[str, Any], why: str) -> None:
        """Log a request that could not be scheduled (unknown target, bad value)."""
        stub = Fault(str(request.get("type", "off")), str(request.get("target", "?")))
        stub = replace(stub, source="runtime", ident=-1)
        if stub.type not in FAULT_TYPES:
            stub = replace(stub, type="off")
        self._events.append(stub.event(self.node, "rejected", t, why))

    def update(self, t: float) -> list[dict]:
        """Events since the last call: faults that started or ended by ``t``, refusals."""
        events, self._events = self._events, []
        if not self.faults:
            return events
        for i, fault in enumerate(self.faults):
            now = fault.active(t)
            if now and i not in self._active:
                self._active.add(i)
                events.append(fault.event(self.node, "start", t))
            elif not now and i in self._active:
                self._active.discard(i)
                events.append(fault.event(self.node, "end", t))
                for channel in self.channels.values():
                    channel.held.pop(i, None)
                    channel.counts.pop(i, None)
                    channel.pending.pop(i, None)
        return events

    def active(self, t: float, channel: str) -> list[tuple[int, Fault]]:
        """The faults acting on ``channel`` at ``t``, in configured order."""
        return [(i, f) for i, f in enumerate(self.faults) if f.applies_to(channel) and f.active(t)]

    def apply(self, t: float, channel: str, sample: Sample) -> Outcome:
        """The sample as the faults of ``channel`` leave it at time ``t``."""
        state = self.channels.get(channel)
        if state is None:
            state = self.channels[channel] = _Channel()
        clean = tuple(map(float, sample))
        active = self.active(t, channel) if self.faults else None
        if not active:
            state.last = clean
            return clean
        out: Outcome = clean
        for i, fault in active:
            if not isinstance(out, tuple):
                break
            out = self._one(i, fault, t, state, out)
        if not any(f.type == "stuck" for _, f in active):
            state.last = clean
        return out

    def note(self, channels: Iterable[str], values: Iterable[float]) -> list[float]:
        """``apply`` for one-element samples of channels with no fault: each value as a float,
        remembered as the channel's last clean one (what a later ``stuck`` holds)."""
        out = []
        for channel, value in zip(channels, values, strict=True):
            state = self.channels.get(channel)
            if state is None:
                state = self.channels[channel] = _Channel()
            value = float(value)
            state.last = (value,)
            out.append(value)
        return out

    def garbage(self, kind: str, fields: Iterable[str]) -> bytes:
        """Bad bytes for a ``Garbage`` outcome, from this set's own generator."""
        return garbage_bytes(kind, fields, self._garbage_rng)

    def _one(self, i: int, fault: Fault, t: float, state: _Channel, value: Sample) -> Outcome:
        kind = fault.type
        if kind == "off":
            return LOST
        if kind == "stuck":
            return state.held.setdefault(i, state.last if state.last is not None else value)
        if kind == "garbage":
            return Garbage(fault.garbage)
        if kind == "wrong":
            return tuple(fault.scale * v + fault.offset for v in value)
        if kind == "slow":
            n = state.counts.get(i, 0)
            state.counts[i] = n + 1
            return value if n % fault.divisor == 0 else NOTHING
        if kind == "delayed":
            extra = float(self.rng.uniform(0.0, fault.jitter)) if fault.jitter > 0 else 0.0
            queue = state.pending.setdefault(i, [])
            queue.append((t + fault.latency + extra, value))
            released = [(r, s) for r, s in queue if r <= t + 1e-9]
            if not released:
                return NOTHING
            state.pending[i] = [(r, s) for r, s in queue if r > t + 1e-9]
            return max(released, key=lambda item: item[0])[1]
        if self.rng.random() < fault.p:  # intermittent
            return LOST
        return value


THRUSTER_FAULTS = {
    k: v for k, v in faults_schema([*THRUSTERS, BOTH], BOTH).items() if k != "default"
}
"""``nodes.thrusters.faults``: like a sensor's, with ``target: left | right | both``. Opt-in:
only a thruster section with a ``faults`` key (``faults: []`` will do) takes run-time requests,
and never one with a hardware backend."""


class ThrusterFaults:
    """Faults of a thruster pair: the hook the thruster node calls between command and backend.

    ``apply(t, thrust)`` gives the thrust the faulty pair delivers: a lost sample is no thrust,
    ``slow`` and ``delayed`` hold the previous output while nothing new is due; ``garbage``
    leaves the thrust alone and returns the bytes to publish instead of ``thrusters/state``.
    The node uses three calls: ``ThrusterFaults.declare(node)`` in its constructor (ports and
    config), ``thrust(t, inputs, command)`` for what goes to the backend, and ``publish(out)``
    on its outputs before it returns them.
    """

    def __init__(self, node: str, faults: Iterable[Mapping[str, Any]], rng: np.random.Generator):
        self.set = FaultSet(
            node, [Fault.from_config(f, f.get("target", BOTH)) for f in faults], rng
        )
        self.output = [0.0, 0.0]
        self.events: list[dict] = []
        self.garbage: bytes | None = None
        self.last_inject = -1
        self.events_topic = f"faults/events/{node}"
        self.inject_topic = f"faults/inject/{node}"

    @classmethod
    def declare(cls, node: Any) -> ThrusterFaults:
        """The faults of thruster node ``node`` (its ``faults`` parameter), ports declared."""
        faults = node.params.get("faults")
        hook = cls(node.name, faults or [], node.rng("faults"))
        if faults is not None and getattr(node, "hardware", False):
            raise ValueError("faults: no fault injection on a hardware backend")
        if faults is not None:
            node.declare_output(hook.events_topic, "hil.FaultEvent")
            node.declare_input(hook.inject_topic, "hil.FaultCommand")
        return hook

    def thrust(self, t: float, inputs: Mapping[str, Any], command: list[float]) -> list[float]:
        """Take a run-time request, log starts and ends, and return the faulty thrust."""
        request = inputs.get(self.inject_topic)
        if request is None and not self.set.faults:  # nothing configured, nothing asked
            self.events = self.set.update(t)
            self.garbage = None
            self.output = self.set.note(THRUSTERS, command)
            return self.output
        if request is not None and request["seq"] > self.last_inject:
            self.last_inject = request["seq"]
            fault = request["fault"]
            if fault["target"] in (*THRUSTERS, BOTH):
                self.set.add(Fault.from_config(fault, fault["target"], "runtime"))
            else:
                self.set.refuse(t, fault, f"no thruster {fault['target']!r} (left, right, both)")
        self.events = self.set.update(t)
        thrust, self.garbage = self.apply(t, list(command))
        return thrust

    def publish(self, out: dict[str, Any]) -> dict[str, Any]:
        """Add this step's fault events to ``out``; garbage replaces ``thrusters/state``."""
        if self.events:
            out[self.events_topic] = {"events": self.events}
        if self.garbage is not None:
            from runtime.binding import Raw

            out["thrusters/state"] = Raw(self.garbage)
        return out

    def apply(self, t: float, thrust: list[float]) -> tuple[list[float], bytes | None]:
        garbage = None
        out = []
        for i, name in enumerate(THRUSTERS):
            got = self.set.apply(t, name, (thrust[i],))
            if isinstance(got, Garbage):
                garbage = self.set.garbage(got.kind, ("thrust", "tau_u", "tau_r"))
                out.append(thrust[i])
            elif isinstance(got, Lost):
                out.append(0.0)
            elif isinstance(got, Nothing):
                out.append(self.output[i])
            else:
                out.append(got[0])
        self.output = out
        return out, garbage
