"""The fast codec path (msgspec types generated from schemas/*.json) against the reference
validator, and in-process delivery (runtime/binding.py ``deliver``): checked once, encoded only
for a sink, never decoded by a reader, each reader with its own view."""

from __future__ import annotations

import json
import math
import time

import msgspec
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from runtime import transport
from runtime.binding import Binding, deliver
from runtime.codec import Registry, Reject, attachment, decode_checked, stamp_ns, stamp_of
from runtime.config import from_dict
from runtime.process import wire_reader
from runtime.schema import Invalid

REGISTRY = Registry()
TYPES = sorted(REGISTRY.types)
MS = 1_000_000

JUNK = st.sampled_from(
    [None, True, "x", "", [], {}, 1.5, -1, 10**30, 1e300, -1e300, math.nan, math.inf, -math.inf]
)


def valid(schema: dict) -> st.SearchStrategy:
    """Values that the schema accepts (the generator follows the subset schema.py supports)."""
    kind = schema["type"]
    if "enum" in schema:
        return st.sampled_from(schema["enum"])
    if kind == "object":
        props = schema.get("properties", {})
        required = [k for k in schema.get("required", ()) if k in props]
        optional = [k for k in props if k not in required]
        return st.fixed_dictionaries(
            {k: valid(props[k]) for k in required},
            optional={k: valid(props[k]) for k in optional},
        )
    if kind == "array":
        low, high = schema.get("minItems", 0), schema.get("maxItems", 4)
        item = valid(schema["items"]) if "items" in schema else st.integers()
        return st.lists(item, min_size=low, max_size=min(high, low + 4))
    if kind in ("number", "integer"):
        low = schema.get("minimum", schema.get("exclusiveMinimum", -1e9))
        high = schema.get("maximum", schema.get("exclusiveMaximum", 1e9))
        if kind == "integer":
            lo, hi = math.ceil(low), math.floor(high)
            if "exclusiveMinimum" in schema:
                lo = math.floor(schema["exclusiveMinimum"]) + 1
            if "exclusiveMaximum" in schema:
                hi = math.ceil(schema["exclusiveMaximum"]) - 1
            return st.integers(lo, hi)
        return st.floats(
            low,
            high,
            exclude_min="exclusiveMinimum" in schema,
            exclude_max="exclusiveMaximum" in schema,
            allow_nan=False,
        )
    if kind == "string":
        return st.text(max_size=min(schema.get("maxLength", 8), 8))
    return st.booleans()


def paths(value, prefix: tuple = ()):
    """Every place in a JSON value: () for the root, then keys and indices."""
    yield prefix
    items = (
        value.items()
        if isinstance(value, dict)
        else enumerate(value)
        if isinstance(value, list)
        else ()
    )
    for key, item in items:
        yield from paths(item, (*prefix, key))


def spoil(value, path: tuple, op: str, junk):
    """A copy of ``value`` with one change at ``path``: replaced by junk, deleted, or given an
    extra key."""
    value = json.loads(json.dumps(value))
    if op == "extra":
        target = value
        for key in path:
            target = target[key]
        if isinstance(target, dict):
            target["zz"] = junk
            return value
    if not path:
        return junk
    parent = value
    for key in path[:-1]:
        parent = parent[key]
    if op == "delete":
        del parent[path[-1]]
    else:
        parent[path[-1]] = junk
    return value


def converts(type_name: str, value) -> bool:
    """Whether the in-process check (``msgspec.convert`` into the generated type) takes it."""
    try:
        msgspec.convert(value, REGISTRY.types[type_name].fast)
    except msgspec.ValidationError:
        return False
    return True


def fast_accepts(type_name: str, data: bytes) -> bool:
    try:
        REGISTRY.types[type_name].fast_check(data)
    except Exception:
        return False
    return True


def test_every_shipped_schema_has_a_fast_type():
    assert TYPES, "no schemas loaded"
    slow = [name for name in TYPES if REGISTRY.types[name].fast_check is None]
    assert not slow, f"these types would only take the reference path: {slow}"


@pytest.mark.parametrize("type_name", TYPES)
@settings(max_examples=60, deadline=None, suppress_health_check=list(HealthCheck))
@given(data=st.data())
def test_fast_path_accepts_what_the_reference_accepts_and_nothing_else(type_name, data):
    schema = REGISTRY.types[type_name].schema
    good = data.draw(valid(schema), "valid")
    text = json.dumps(good).encode()
    assert not isinstance(REGISTRY._decode_reference(REGISTRY.types[type_name], text), Reject)
    assert fast_accepts(type_name, text), f"valid {type_name} refused by the fast path: {text}"
    assert REGISTRY.decode(type_name, text) == json.loads(text)
    path = data.draw(st.sampled_from(list(paths(good))), "path")
    op = data.draw(st.sampled_from(["replace", "delete", "extra"]), "op")
    bad = spoil(good, path, op, data.draw(JUNK, "junk"))
    text = json.dumps(bad).encode()  # NaN/Infinity literals included
    reference = REGISTRY._decode_reference(REGISTRY.types[type_name], text)
    if fast_accepts(type_name, text):
        assert not isinstance(reference, Reject), f"fast path took what {reference} refused"
    try:
        REGISTRY.types[type_name].check(bad, "")
        valid_object = True
    except Invalid:
        valid_object = False
    if converts(type_name, bad):
        assert valid_object, f"the in-process check took what the reference refuses: {bad}"
    assert converts(type_name, good)
    assert REGISTRY.decode(type_name, text) == reference


@pytest.mark.parametrize("type_name", TYPES)
@settings(max_examples=40, deadline=None, suppress_health_check=list(HealthCheck))
@given(data=st.data())
def test_the_wire_readers_checker_agrees_with_decode(type_name, data):
    check = REGISTRY.header_checker(type_name)
    if check is None:
        return
    schema = REGISTRY.types[type_name].schema
    good = data.draw(valid(schema), "valid")
    path = data.draw(st.sampled_from(list(paths(good))), "path")
    op = data.draw(st.sampled_from(["replace", "delete", "extra", "keep"]), "op")
    value = good if op == "keep" else spoil(good, path, op, data.draw(JUNK, "junk"))
    text = json.dumps(value).encode()
    decoded = REGISTRY.decode(type_name, text)
    verdict = check(text)
    if isinstance(verdict, tuple):
        assert decode_checked(text) == decoded, "kept bytes decode to what decode gives"
        assert verdict == (stamp_ns(decoded), decoded["seq"])
    else:
        assert verdict == decoded


@pytest.fixture
def bindings():
    """A source and two filters reading its signal/raw (from two stacks: one publisher each)."""
    nodes = {"source": {"type": "runtime.demo:Source", "noise": 0.0}}
    stacks = [
        from_dict({"name": "unit", "seed": 1, "nodes": {**nodes, "filter": {"type": kind}}})
        for kind in ("runtime.demo:Filter", "runtime.demo:Filter")
    ]
    source = stacks[0].build("source")
    return [
        Binding(node, REGISTRY, 0, "inprocess")
        for node in (source, *(s.build("filter") for s in stacks))
    ]


def test_in_process_delivery_encodes_only_for_a_sink_and_readers_decode_nothing(bindings):
    source, a, b = bindings
    [(topic, message, seq)] = source.step_local(20 * MS)
    assert isinstance(message, dict) and message["stamp"] == stamp_of(20 * MS)
    assert deliver(topic, message, seq, 20 * MS, 20 * MS, [a, b]) is None, "encoded for nobody"
    wire = []
    [(topic, message, seq)] = source.step_local(40 * MS)
    data = deliver(topic, message, seq, 40 * MS, 40 * MS, [a], [lambda *m: wire.append(m)])
    assert wire == [(topic, data, 1, 40 * MS, 40 * MS)]
    assert json.loads(data) == message
    assert REGISTRY.decode("demo.Signal", data) == message
    assert a.buffers[topic].latest_before(10**12) == message
    assert a.rejects.total == b.rejects.total == 0


def test_a_reader_that_changes_its_input_changes_no_one_elses(bindings):
    source, a, b = bindings
    [(topic, message, seq)] = source.step_local(20 * MS)
    kept = json.loads(json.dumps(message))
    deliver(topic, message, seq, 20 * MS, 20 * MS, [a, b])
    seen_a = a.buffers[topic].latest_before(10**12)
    seen_a["value"] = 99.0
    seen_a["stamp"]["sec"] = 7
    assert b.buffers[topic].latest_before(10**12) == kept


def test_a_payload_the_node_keeps_changing_does_not_reach_readers_changed(bindings):
    source, a, _ = bindings
    state = {"value": 1.0}
    source.node.step = lambda t, inputs: {"signal/raw": state}
    [(topic, message, seq)] = source.step_local(20 * MS)
    deliver(topic, message, seq, 20 * MS, 20 * MS, [a])
    state["value"] = 2.0
    assert a.buffers[topic].latest_before(10**12)["value"] == 1.0


def test_bad_outputs_in_process_are_counted_as_over_the_wire(bindings):
    source, a, b = bindings
    source.node.step = lambda t, inputs: {"signal/raw": {"value": math.nan}}
    assert source.step_local(0) == []
    assert source.rejects.counts == {("out:signal/raw", "nonfinite"): 1}
    source.node.step = lambda t, inputs: {"signal/raw": {"value": 2e6}}
    [(topic, message, seq)] = source.step_local(20 * MS)
    assert isinstance(message, bytes), "a message outside its schema goes as bytes"
    deliver(topic, message, seq, 20 * MS, 20 * MS, [a, b])
    assert a.rejects.counts == b.rejects.counts == {("signal/raw", "range"): 1}
    assert a.buffers[topic].latest_before(10**12) is None


@pytest.mark.parametrize("payload", [[1.0], "value", None, 0.5])
def test_an_output_that_is_not_an_object_is_refused_by_the_check_not_raised(payload):
    """The fast check only says no; what happens next is the encoder's to decide."""
    registry = Registry()
    assert registry.checked("demo.Signal", payload, 10**9, 0) is None


def test_a_wire_topic_read_twice_in_one_process_is_checked_and_kept_by_each_reader(bindings):
    """Over Zenoh (one real session, local delivery): both readers keep the bytes and decode
    only what they read, each its own copy; a bad message is counted by both."""
    _, a, b = bindings
    good = REGISTRY.encode("demo.Signal", {"value": 0.5}, 20 * MS, 0)
    bad = REGISTRY.encode("demo.Signal", {"value": 2e6}, 40 * MS, 1)
    key = "unit/signal/raw"
    with transport.router({"listen": [transport.free_local_endpoint()]}) as session:
        sub = session.declare_subscriber(key, wire_reader("signal/raw", [a, b]))
        pub = transport.reliable_publisher(session, key)
        for data, t_ns, seq in ((good, 20 * MS, 0), (bad, 40 * MS, 1)):
            pub.put(data, attachment=attachment(t_ns, seq, t_ns))
        deadline = time.monotonic() + 10.0
        while b.rejects.total < 1 and time.monotonic() < deadline:
            time.sleep(0.01)
        sub.undeclare()
    assert a.rejects.counts == b.rejects.counts == {("signal/raw", "range"): 1}
    assert [type(e[1]) for r in (a, b) for e in r.buffers["signal/raw"]._queue] == [bytes] * 2
    seen_a = a.buffers["signal/raw"].latest_before(10**12)
    seen_b = b.buffers["signal/raw"].latest_before(10**12)
    assert seen_a == seen_b == REGISTRY.decode("demo.Signal", good)
    assert seen_a is not seen_b
    assert a.buffers["signal/raw"].origin == 20 * MS
