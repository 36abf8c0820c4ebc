"""The codec (runtime/codec.py): encode/decode round trips, header layout, Reject reasons, and the
encoder's output checked against the schema files with the reference ``jsonschema`` library.

No network.
"""

from __future__ import annotations

import json
import math
import struct

import jsonschema
import numpy as np
import pytest
from hil_testkit import MALFORMED_SIGNALS
from hypothesis import given, settings
from hypothesis import strategies as st

from runtime.binding import Binding
from runtime.codec import (
    MAX_PAYLOAD,
    Registry,
    Reject,
    attachment,
    builtin_schema_dir,
    decode_checked,
    parse_attachment,
    peek_header,
    stamp_ns,
)
from runtime.config import from_dict

NS = 1_000_000_000
RUNTIME_TYPES = ["demo.Signal", "demo.Summary", "hil.NodeStats"]
FLOATS = {
    "type": "object",
    "properties": {
        "stamp": {"type": "object"},
        "seq": {"type": "integer", "minimum": 0},
        "values": {"type": "array", "items": {"type": "number"}},
    },
    "required": ["stamp", "seq", "values"],
    "additionalProperties": False,
}


REGISTRY = Registry()
REGISTRY.add("test.Floats", FLOATS)
SIGNAL = jsonschema.Draft202012Validator(
    json.loads((builtin_schema_dir() / "demo.Signal.json").read_text())
)


@pytest.fixture
def registry() -> Registry:
    return REGISTRY


def bits(x: float) -> bytes:
    return struct.pack("<d", x)


EDGE_FLOATS = [
    0.0,
    -0.0,
    5e-324,
    -5e-324,
    2.2250738585072014e-308,
    1.7976931348623157e308,
    -1.7976931348623157e308,
    0.1,
    1 / 3,
    math.pi,
    2.0**-1074 * 3,
    1e-7,
    123456789.123456789,
    float(np.nextafter(1.0, 2.0)),
]


def test_edge_floats_survive_bit_for_bit(registry):
    data = registry.encode("test.Floats", {"values": EDGE_FLOATS}, 0, 0)
    back = registry.decode("test.Floats", data)
    assert not isinstance(back, Reject), back
    assert [bits(x) for x in back["values"]] == [bits(x) for x in EDGE_FLOATS]


@settings(max_examples=300, deadline=None)
@given(st.lists(st.floats(allow_nan=False, allow_infinity=False), max_size=20))
def test_any_finite_float_round_trips_bit_for_bit(values):
    data = REGISTRY.encode("test.Floats", {"values": values}, 7, 3)
    back = REGISTRY.decode("test.Floats", data)
    assert not isinstance(back, Reject), back
    assert [bits(x) for x in back["values"]] == [bits(x) for x in values]


def test_numpy_values_encode_as_plain_numbers(registry):
    payload = {"values": np.array([0.1, -2.5, 3e-300])}
    data = registry.encode("test.Floats", payload, 0, 0)
    assert registry.decode("test.Floats", data)["values"] == [0.1, -2.5, 3e-300]
    scalar = registry.encode("demo.Signal", {"value": np.float32(0.5)}, 0, 0)
    assert json.loads(scalar)["value"] == 0.5
    integer = registry.encode(
        "demo.Summary", {"received": np.int64(4), "last_seq": 3, "mean": 0}, 0, 0
    )
    assert json.loads(integer)["received"] == 4


@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf])
def test_encoding_non_finite_raises(registry, bad):
    with pytest.raises(ValueError):
        registry.encode("demo.Signal", {"value": bad}, 0, 0)


@pytest.mark.parametrize(
    ("t_ns", "seq"), [(0, 0), (1000, 1), (NS - 1, 2), (1_797_224_252_854_209_684, 2**40)]
)
def test_stamp_and_seq_come_first(registry, t_ns, seq):
    data = registry.encode("demo.Signal", {"value": 1.25}, t_ns, seq)
    sec, nsec = divmod(t_ns, NS)
    assert data.startswith(f'{{"stamp":{{"sec":{sec},"nsec":{nsec}}},"seq":{seq},'.encode())
    assert list(json.loads(data)) == ["stamp", "seq", "value"]
    assert peek_header(data) == (t_ns, seq)
    message = registry.decode("demo.Signal", data)
    assert stamp_ns(message) == t_ns and message["seq"] == seq


def test_peek_header_falls_back_for_other_spellings():
    assert peek_header(b'{"seq": 4, "stamp": {"nsec": 5, "sec": 1}}') == (NS + 5, 4)
    assert peek_header(b'{"stamp":{"sec":1,"nsec":0},"seq":"x"}') is None
    assert peek_header(b"garbage") is None
    assert peek_header(b'{"stamp":1,"seq":1}') is None
    assert peek_header(b"\xff\xfe") is None


@pytest.mark.parametrize(("name", "payload", "reason"), MALFORMED_SIGNALS)
def test_malformed_payloads_are_rejected_with_their_reason(registry, name, payload, reason):
    got = registry.decode("demo.Signal", payload)
    assert isinstance(got, Reject), name
    assert got.reason == reason, (name, got)


def test_more_rejects(registry):
    ok = registry.encode("demo.Signal", {"value": 1.0}, 0, 0)
    assert registry.decode("nope.Type", ok) == Reject("unknown-type", "nope.Type")
    assert registry.decode("demo.Signal", b"\xff\xfe{}").reason == "malformed"
    deep = b"[" * 100_000 + b"]" * 100_000
    assert len(deep) < MAX_PAYLOAD
    assert registry.decode("demo.Signal", deep).reason == "malformed"
    assert (
        registry.decode(
            "demo.Signal", b'{"stamp":{"sec":0,"nsec":0},"seq":0,"value":-Infinity}'
        ).reason
        == "nonfinite"
    )
    out_of_range = registry.encode("demo.Signal", {"value": 2e6}, 0, 0)
    assert registry.decode("demo.Signal", out_of_range).reason == "range"
    negative_seq = b'{"stamp":{"sec":0,"nsec":0},"seq":-1,"value":0}'
    assert registry.decode("demo.Signal", negative_seq).reason == "range"
    extra = registry.encode("demo.Signal", {"value": 1.0, "extra": 1}, 0, 0)
    assert registry.decode("demo.Signal", extra).reason == "schema"


def test_payload_size_limit_is_inclusive(registry):
    head = b'{"stamp":{"sec":0,"nsec":0},"seq":0,"value":0'
    exact = head + b" " * (MAX_PAYLOAD - len(head) - 1) + b"}"
    assert len(exact) == MAX_PAYLOAD
    assert not isinstance(registry.decode("demo.Signal", exact), Reject)
    assert registry.decode("demo.Signal", exact + b" ").reason == "oversize"


# --- the encoder's output against the schema files, with the reference implementation ---


def load_schema(name: str) -> dict:
    return json.loads((builtin_schema_dir() / f"{name}.json").read_text())


@pytest.mark.parametrize("name", RUNTIME_TYPES)
def test_runtime_schema_files_are_valid_plain_json_schema(name):
    schema = load_schema(name)
    jsonschema.Draft202012Validator.check_schema(schema)
    assert schema["type"] == "object"
    assert schema["title"] == name
    text = json.dumps(schema)
    for construct in ('"$ref"', '"anyOf"', '"oneOf"', '"allOf"'):
        assert construct not in text, (name, construct)


def demo_outputs() -> list[tuple[str, bytes]]:
    """Real encoder output of every demo node and of the stats encoder."""
    stack = from_dict(
        {
            "name": "codec",
            "seed": 3,
            "nodes": {
                "source": {"type": "runtime.demo:Source"},
                "filter": {"type": "runtime.demo:Filter"},
                "sink": {"type": "runtime.demo:Sink", "stop_after": 1},
            },
        }
    )
    registry = Registry()
    bindings = {
        name: Binding(stack.build(name), registry, 123, "inprocess") for name in stack.nodes
    }
    out = []
    for k in range(0, 60):
        t = k * 20_000_000
        for binding in bindings.values():
            if not binding.is_due(t):
                continue
            for topic, data, *_ in binding.step(t):
                out.append((binding.node.outputs[topic].type, data))
                for reader in bindings.values():
                    reader.receive(topic, data)
    for binding in bindings.values():
        binding.rejects.add("signal/raw", Reject("schema", "x"))
        out.append(("hil.NodeStats", binding.stats(NS, 1.0)[1]))
    return out


def test_encoder_output_matches_the_schema_files():
    validators = {n: jsonschema.Draft202012Validator(load_schema(n)) for n in RUNTIME_TYPES}
    outputs = demo_outputs()
    assert {kind for kind, _ in outputs} == set(RUNTIME_TYPES)
    for kind, data in outputs:
        validators[kind].validate(json.loads(data))


JSON_VALUES = st.recursive(
    st.none()
    | st.booleans()
    | st.integers(-(2**40), 2**40)
    | st.floats(allow_nan=False, allow_infinity=False).filter(lambda f: not f.is_integer())
    | st.text(max_size=5),
    lambda inner: (
        st.lists(inner, max_size=3) | st.dictionaries(st.text(max_size=4), inner, max_size=3)
    ),
    max_leaves=8,
)


@settings(max_examples=300, deadline=None)
@given(
    stamp=st.one_of(
        st.fixed_dictionaries({"sec": st.integers(-2, 2**33), "nsec": st.integers(-2, 2 * NS)}),
        JSON_VALUES,
    ),
    seq=st.one_of(st.integers(-3, 2**40), JSON_VALUES),
    value=st.one_of(st.floats(-2e6, 2e6).filter(lambda f: not f.is_integer()), JSON_VALUES),
    drop=st.sampled_from([None, "stamp", "seq", "value"]),
    extra=st.booleans(),
)
def test_validator_agrees_with_jsonschema_on_demo_signal(stamp, seq, value, drop, extra):
    """Differential test. Known, intended divergences are kept out of the generated values:
    integral floats (3.0) for integers, which JSON Schema accepts and the wire format does not."""
    message = {"stamp": stamp, "seq": seq, "value": value}
    if drop:
        del message[drop]
    if extra:
        message["more"] = 1
    ours = not isinstance(REGISTRY.decode("demo.Signal", json.dumps(message).encode()), Reject)
    theirs = SIGNAL.is_valid(message)
    assert ours == theirs, message


@pytest.mark.parametrize(("name", "payload", "reason"), MALFORMED_SIGNALS)
def test_the_header_checker_rejects_as_decode_does(registry, name, payload, reason):
    check = registry.header_checker("demo.Signal")
    assert check(payload) == registry.decode("demo.Signal", payload), name


@pytest.mark.parametrize(("t_ns", "seq"), [(0, 0), (NS - 1, 5), (1_797_224_252_854_209_684, 2**40)])
def test_the_header_checker_gives_stamp_and_seq_of_what_decode_gives(registry, t_ns, seq):
    data = registry.encode("hil.NodeStats", _stats(), t_ns, seq)
    assert registry.header_checker("hil.NodeStats")(data) == (t_ns, seq)
    assert decode_checked(data) == registry.decode("hil.NodeStats", data)


def test_the_header_checker_decodes_at_once_what_it_has_not_parsed_whole(registry):
    check = registry.header_checker("demo.Signal")
    for extra in (b'"junk":1', b'"junk":1e400'):  # a key the (open) stamp schema does not name
        data = b'{"stamp":{"sec":1,"nsec":0,' + extra + b'},"seq":0,"value":0}'
        assert registry.types["demo.Signal"].fast_check(data), "the typed check skips it"
        assert check(data) == registry.decode("demo.Signal", data)
        assert isinstance(check(data), dict)
    with pytest.raises(ValueError):
        decode_checked(b'{"stamp":{"sec":1,"nsec":0,"junk":1e400},"seq":0,"value":0}')


def test_types_without_a_checked_stamp_have_no_header_checker(registry):
    assert registry.header_checker("test.Floats") is None, "its stamp is any object"
    assert registry.header_checker("foxglove.Log") is None, "no stamp/seq of ours"
    assert registry.header_checker("nope.Type") is None


def _stats() -> dict:
    return {
        "node": "n",
        "clock": "lockstep",
        "steps": 1,
        "rate_hz": 50.0,
        "period_hz": 50.0,
        "jitter_p50_s": 0.0,
        "jitter_p99_s": 0.0,
        "jitter_max_s": 0.0,
        "step_p99_s": 0.0,
        "age_p50_s": 0.0,
        "age_p99_s": 0.0,
        "overruns": 0,
        "rejects": 0,
        "reject_detail": [],
    }


@pytest.mark.parametrize(
    "header", [(0, 0, 0), (1_797_224_252_854_209_684, 2**40, 1_797_224_252_854_000_000)]
)
def test_attachment_round_trips(header):
    data = attachment(*header)
    assert len(data) == 24
    assert parse_attachment(data) == header


@pytest.mark.parametrize("data", [None, b"", b"1:2:3", b"x" * 23, b"x" * 25])
def test_a_malformed_attachment_reads_as_none(data):
    assert parse_attachment(data) is None


def test_encoding_a_null_or_the_word_in_a_string_still_encodes(registry):
    data = registry.encode("demo.Signal", {"value": None}, 0, 0)
    assert json.loads(data)["value"] is None
    assert registry.decode("demo.Signal", data).reason == "schema"
    text = registry.encode("demo.Signal", {"value": 1.0, "note": "nullable"}, 0, 0)
    assert json.loads(text)["note"] == "nullable"


def test_the_per_type_encoder_is_what_encode_gives(registry):
    encode = registry.encoder("demo.Signal")
    assert registry.encoder("demo.Signal") is encode, "built once per type"
    for payload in ({"value": 0.5}, {"value": 1.0, "note": "nullable"}, {"value": None}, {}):
        assert encode(payload, 1_797_224_252_854_209_684, 7) == registry.encode(
            "demo.Signal", payload, 1_797_224_252_854_209_684, 7
        )
    own = encode({"stamp": {"sec": 9, "nsec": 9}, "seq": 99, "value": 2.0}, NS + 5, 3)
    assert list(json.loads(own)) == ["stamp", "seq", "value"]
    assert peek_header(own) == (NS + 5, 3), "the runtime's stamp and seq win"
    for bad in (math.nan, math.inf):
        with pytest.raises(ValueError):
            encode({"value": bad}, 0, 0)
    with pytest.raises(KeyError):
        registry.encoder("no.SuchType")
