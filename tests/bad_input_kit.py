"""Hostile payloads for every input of a node, and the checks a node must pass under them.

Shared by the property tests of the runtime's demo nodes and of the AUV nodes. The payloads
go through the real decode path (``Binding.receive``) and the node through ``Binding.step``,
with no network: what reaches ``step`` is exactly what a Zenoh subscriber would hand over.

A payload is either valid (drawn from the input's own JSON Schema, extremes included) or bad
in one of the ways a wire can be: arbitrary JSON, a valid message with one value of the wrong
type, a huge number, NaN or Infinity, a missing or unknown key, cut short, grown past the size
limit, or plain random bytes. Whether a payload is valid is decided by an oracle independent of
the runtime's own validator (the ``jsonschema`` package, strict JSON, finiteness, size).
"""

from __future__ import annotations

import collections
import functools
import json
import logging
import math
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import jsonschema
from hypothesis import strategies as st

from runtime.binding import Binding
from runtime.codec import NS, Registry, Reject
from runtime.config import Stack

WIRE_LIMIT = 256 * 1024
"""Largest payload a node may accept [bytes] (the oracle's own copy of the codec's limit)."""

HUGE = "__HUGE__"
"""Placeholder replaced by the literal ``1e999`` (parses to inf) in the encoded text."""

EXAMPLES: collections.Counter = collections.Counter()
"""Hypothesis examples run per ``stack/node/topic``, printed at the end of the run."""

KINDS = (
    "valid",
    "arbitrary-json",
    "wrong-type",
    "huge",
    "non-finite",
    "missing-key",
    "unknown-key",
    "truncated",
    "oversize",
    "random-bytes",
)

json_values = st.recursive(
    st.none()
    | st.booleans()
    | st.integers()
    | st.floats(allow_nan=True, allow_infinity=True)
    | st.text(max_size=20),
    lambda inner: st.lists(inner, max_size=5) | st.dictionaries(st.text(max_size=8), inner),
    max_leaves=25,
)
"""Any JSON value (NaN and infinities included, encoded as Python's json writes them)."""


def from_schema(schema: dict) -> st.SearchStrategy:
    """Values valid under a schema of the runtime's JSON Schema subset, bounds included."""
    return _from_schema_text(json.dumps(schema, sort_keys=True))


@functools.cache
def _from_schema_text(text: str) -> st.SearchStrategy:
    return _build(json.loads(text))


def _build(schema: dict) -> st.SearchStrategy:
    kind = schema["type"]
    if "enum" in schema:
        return st.sampled_from(schema["enum"])
    if kind == "object":
        props = schema.get("properties", {})
        required = set(schema.get("required", ()))
        return st.fixed_dictionaries(
            {k: _build(props[k]) for k in props if k in required},
            optional={k: _build(props[k]) for k in props if k not in required},
        )
    if kind == "array":
        items = _build(schema.get("items", {"type": "number"}))
        return st.lists(items, min_size=schema.get("minItems", 0), max_size=schema.get("maxItems"))
    if kind in ("number", "integer"):
        lo = schema.get("minimum", schema.get("exclusiveMinimum"))
        hi = schema.get("maximum", schema.get("exclusiveMaximum"))
        if kind == "integer":
            lo_i = None if lo is None else math.floor(lo) + ("exclusiveMinimum" in schema)
            hi_i = None if hi is None else math.ceil(hi) - ("exclusiveMaximum" in schema)
            return st.integers(lo_i, hi_i)
        floats = st.floats(
            lo,
            hi,
            exclude_min="exclusiveMinimum" in schema,
            exclude_max="exclusiveMaximum" in schema,
            allow_nan=False,
            allow_infinity=False,
        )
        edges = [v for v in (lo, hi, 0.0) if v is not None and _inside(schema, v)]
        return st.sampled_from(edges) | floats if edges else floats
    if kind == "string":
        return st.text(max_size=schema.get("maxLength", 30))
    return st.booleans()


def _inside(schema: dict, value: float) -> bool:
    return not (
        ("minimum" in schema and value < schema["minimum"])
        or ("maximum" in schema and value > schema["maximum"])
        or ("exclusiveMinimum" in schema and value <= schema["exclusiveMinimum"])
        or ("exclusiveMaximum" in schema and value >= schema["exclusiveMaximum"])
    )


def _paths(value: Any, prefix: tuple = ()) -> list[tuple]:
    """Every path to a leaf or container below the root, as tuples of keys and indexes."""
    out = []
    if isinstance(value, dict):
        for key, sub in value.items():
            out += [(*prefix, key), *_paths(sub, (*prefix, key))]
    elif isinstance(value, list):
        for i, sub in enumerate(value):
            out += [(*prefix, i), *_paths(sub, (*prefix, i))]
    return out


def _replace(value: Any, path: tuple, new: Any) -> Any:
    if not path:
        return new
    head, *rest = path
    copy = dict(value) if isinstance(value, dict) else list(value)
    copy[head] = _replace(value[head], tuple(rest), new)
    return copy


def _delete(value: Any, path: tuple) -> Any:
    head, *rest = path
    copy = dict(value) if isinstance(value, dict) else list(value)
    if rest:
        copy[head] = _delete(value[head], tuple(rest))
    else:
        del copy[head]
    return copy


def encode(value: Any) -> bytes:
    """JSON text as a careless publisher writes it: NaN/Infinity literals, ``1e999``."""
    return json.dumps(value, allow_nan=True).replace(f'"{HUGE}"', "1e999").encode()


@st.composite
def payloads(
    draw: Callable, schema: dict, stamp: Callable[[], dict], kinds: tuple[str, ...] = KINDS
) -> tuple[str, bytes]:
    """(kind, bytes) of one payload for an input of ``schema``; valid ones carry ``stamp()``."""
    kind = draw(st.sampled_from(kinds))
    message = draw(from_schema(schema))
    message["stamp"] = stamp()
    paths = _paths(message)
    if kind == "valid":
        return kind, encode(message)
    if kind == "arbitrary-json":
        return kind, encode(draw(json_values))
    if kind == "random-bytes":
        return kind, draw(st.binary(max_size=64))
    if kind == "truncated":
        data = encode(message)
        return kind, data[: draw(st.integers(0, len(data) - 1))]
    if kind == "oversize":
        pad = draw(st.integers(WIRE_LIMIT, WIRE_LIMIT + 4096))
        return kind, encode({**message, "pad": "x" * pad})[: WIRE_LIMIT + 4096]
    if kind == "unknown-key":
        return kind, encode({**message, draw(st.text(min_size=1, max_size=8)): draw(json_values)})
    path = draw(st.sampled_from(paths))
    if kind == "missing-key":
        return kind, encode(_delete(message, path))
    if kind == "wrong-type":
        bad = draw(
            st.sampled_from(["1.5", None, True, [], {}, [1.0, 2.0, 3.0], {"x": 1}])
            | st.text(max_size=8)
        )
        return kind, encode(_replace(message, path, bad))
    if kind == "huge":
        bad = draw(st.sampled_from([1e308, -1e308, 10**400, -(10**400), 2**63, HUGE]))
        return kind, encode(_replace(message, path, bad))
    bad = draw(st.sampled_from([math.nan, math.inf, -math.inf, HUGE]))
    return kind, encode(_replace(message, path, bad))


def _strict(data: bytes) -> Any:
    def refuse(text: str) -> float:
        raise ValueError(text)

    def finite(text: str) -> float:
        value = float(text)
        if not math.isfinite(value):
            raise ValueError(text)
        return value

    return json.loads(data.decode("utf-8"), parse_constant=refuse, parse_float=finite)


_INTEGER = jsonschema.Draft202012Validator.TYPE_CHECKER.redefine(
    "integer", lambda _, v: isinstance(v, int) and not isinstance(v, bool)
)
_Validator = jsonschema.validators.extend(jsonschema.Draft202012Validator, type_checker=_INTEGER)


@dataclass
class Oracle:
    """Valid-or-not for payloads of one type, without the runtime's validator."""

    schema: dict
    validator: Any = field(init=False)

    def __post_init__(self) -> None:
        self.validator = _Validator(self.schema)

    def valid(self, data: bytes) -> bool:
        if len(data) > WIRE_LIMIT:
            return False
        try:
            value = _strict(data)
        except (ValueError, UnicodeDecodeError, RecursionError):
            return False
        return self.validator.is_valid(value)


def _has_literal(data: bytes) -> bool:
    """True when ``data`` is JSON but for NaN / Infinity literals, and holds at least one."""
    seen = []
    try:
        json.loads(data.decode("utf-8"), parse_constant=lambda text: seen.append(text) or 0.0)
    except (ValueError, UnicodeDecodeError, RecursionError):
        return False
    return bool(seen)


def finite_everywhere(value: Any) -> bool:
    """True when every number in a decoded JSON value is finite."""
    if isinstance(value, float):
        return math.isfinite(value)
    if isinstance(value, dict):
        return all(finite_everywhere(v) for v in value.values())
    if isinstance(value, list):
        return all(finite_everywhere(v) for v in value)
    return True


class LogCapture(logging.Handler):
    """Records of one logger while a block runs."""

    def __init__(self, name: str) -> None:
        super().__init__(logging.WARNING)
        self.logger = logging.getLogger(name)
        self.records: list[logging.LogRecord] = []

    def emit(self, record: logging.LogRecord) -> None:
        self.records.append(record)

    def __enter__(self) -> LogCapture:
        self.logger.addHandler(self)
        return self

    def __exit__(self, *exc: object) -> None:
        self.logger.removeHandler(self)


def inputs_of(stack: Stack) -> list[tuple[str, str]]:
    """(node, topic) for every input of every node of ``stack``."""
    return [(name, topic) for name, node in stack.nodes.items() for topic in node.inputs]


@dataclass
class Outcome:
    """What one example did: rejects expected and counted, outputs seen, log lines."""

    expected_rejects: int = 0
    counted_rejects: int = 0
    output_rejects: int = 0
    oversize: int = 0
    literals: int = 0
    reasons: collections.Counter = field(default_factory=collections.Counter)
    steps: int = 0
    outputs: list[tuple[str, bytes]] = field(default_factory=list)
    warnings: list[str] = field(default_factory=list)
    kinds: collections.Counter = field(default_factory=collections.Counter)


def drive(
    stack: Stack,
    registry: Registry,
    name: str,
    target: str,
    draw: Callable,
    steps: int = 6,
) -> Outcome:
    """Build node ``name`` afresh, and at each of ``steps`` ticks hand it a few hostile payloads
    on ``target`` and one valid message on each other input, then step it."""
    binding = Binding(stack.build(name), registry, epoch_ns=0, clock="lockstep")
    period = binding.period_ns
    oracles = {t: Oracle(registry.get(ty).schema) for t, ty in binding.types.items()}
    outcome = Outcome()
    held: dict[str, dict] = {}
    with LogCapture("hil.binding") as logs:
        for k in range(1, steps + 1):
            t = k * period

            def stamp(t: int = t) -> dict:
                before = t - period // 2
                return {"sec": before // NS, "nsec": before % NS}

            for topic, oracle in oracles.items():
                if topic == target:
                    batch = draw(st.lists(payloads(oracle.schema, stamp), min_size=1, max_size=4))
                else:  # the same valid message every tick, stamped afresh
                    if topic not in held:
                        held[topic] = draw(from_schema(oracle.schema))
                    batch = [("valid", encode({**held[topic], "stamp": stamp(), "seq": k}))]
                for kind, data in batch:
                    outcome.kinds[kind] += topic == target
                    if not oracle.valid(data):
                        outcome.expected_rejects += 1
                    if topic == target:
                        outcome.oversize += len(data) > WIRE_LIMIT
                        outcome.literals += len(data) <= WIRE_LIMIT and _has_literal(data)
                    binding.receive(topic, data)
            outcome.outputs += [(topic, data) for topic, data, _ in binding.step(t)]
            outcome.steps += 1
    counts = binding.rejects.counts
    outcome.reasons = collections.Counter({r: n for (t, r), n in counts.items() if t == target})
    outcome.counted_rejects = sum(n for (t, _), n in counts.items() if not t.startswith("out:"))
    outcome.output_rejects = binding.rejects.total - outcome.counted_rejects
    outcome.warnings = [r.getMessage() for r in logs.records]
    return outcome


VALID_OUTPUTS = frozenset({"thrusters/state"})
"""Outputs that must also be valid for their receivers whatever the inputs: the thrust actually
applied saturates. Elsewhere a node may publish a finite value past its schema's range when its
inputs sit on the range's edge (noise added to a truth of -100 rad/s; a controller command for
u_r = -100 m/s, see tests/nodes/test_auv_bad_input_props.py); the receiver then drops it."""


def check_outputs(registry: Registry, stack: Stack, name: str, outcome: Outcome) -> None:
    """Every output is strict JSON and finite everywhere; applied thrust is schema-valid."""
    types = {topic: port.type for topic, port in stack.nodes[name].outputs.items()}
    for topic, data in outcome.outputs:
        value = _strict(data)  # raises on NaN / Infinity / 1e999
        assert finite_everywhere(value), (topic, data[:200])
        if topic in VALID_OUTPUTS:
            decoded = registry.decode(types[topic], data)
            assert not isinstance(decoded, Reject), (topic, decoded, data[:200])


def check_example(
    registry: Registry, stack: Stack, name: str, target: str, outcome: Outcome, steps: int
) -> None:
    """The node stepped every time, counted exactly the bad payloads, logged them with key and
    reason, and published nothing non-finite (and no applied thrust its receiver would drop)."""
    assert outcome.steps == steps
    assert outcome.counted_rejects == outcome.expected_rejects, outcome.kinds
    assert outcome.output_rejects == 0, "an output was dropped for a non-finite value"
    assert outcome.reasons["oversize"] == outcome.oversize, outcome.reasons
    assert outcome.reasons["nonfinite"] >= outcome.literals, outcome.reasons
    if outcome.expected_rejects:
        assert any(f"on {target}:" in w and "dropped" in w for w in outcome.warnings), (
            outcome.warnings
        )
    check_outputs(registry, stack, name, outcome)


def report_examples(config: Any, prefix: str) -> None:
    """Print the examples run per input whose key starts with ``prefix``, past pytest's
    output capture."""
    capture = config.pluginmanager.getplugin("capturemanager")
    with capture.global_and_fixture_disabled():
        print(f"\nhypothesis examples per input ({prefix}*):")
        for key, count in sorted(EXAMPLES.items()):
            if key.startswith(prefix):
                print(f"  {key:<50} {count:>6}")


def minimal(schema: dict) -> Any:
    """The plainest valid value of ``schema``: required keys only, numbers as near 0 as allowed."""
    kind = schema["type"]
    if "enum" in schema:
        return schema["enum"][0]
    if kind == "object":
        props = schema.get("properties", {})
        return {k: minimal(props[k]) for k in schema.get("required", ())}
    if kind == "array":
        return [minimal(schema.get("items", {"type": "number"}))] * schema.get("minItems", 0)
    if kind in ("number", "integer"):
        lo = schema.get("minimum", schema.get("exclusiveMinimum", 0))
        value = max(lo, 0) + (1 if "exclusiveMinimum" in schema and lo >= 0 else 0)
        return int(value) if kind == "integer" else float(value)
    if kind == "string":
        return ""
    return False


def garbage(schema: dict, stamp: dict) -> list[tuple[str, bytes]]:
    """One payload of each bad kind for an input of ``schema``, each invalid by construction
    (for a live run, where hypothesis does not drive the publisher). No oversize one: the
    caller adds it once, to keep the traffic modest."""
    message = {**minimal(schema), "stamp": stamp}
    number = next((k for k, v in message.items() if isinstance(v, float)), "seq")
    text = encode(message)
    return [
        ("random-bytes", b"\xff\xfe\x00garbage"),
        ("arbitrary-json", b'[1, {"a": null}, "x"]'),
        ("wrong-type", encode({**message, number: "1.5"})),
        ("huge", encode({**message, number: HUGE})),
        ("non-finite", encode({**message, number: math.nan})),
        ("missing-key", encode({k: v for k, v in message.items() if k != number})),
        ("unknown-key", encode({**message, "intruder": 1})),
        ("truncated", text[: len(text) // 2]),
    ]


def oversize(schema: dict, stamp: dict) -> bytes:
    """A payload just past the size limit."""
    return encode({**minimal(schema), "stamp": stamp, "pad": "x" * WIRE_LIMIT})
