"""What every executor does around a node (runtime/binding.py), without a network:
InputBuffer's "latest strictly before t", seq numbering, rejects and their logging, wait_for.
"""

from __future__ import annotations

import json
import logging
import math
import time

import pytest

from runtime import binding as binding_mod
from runtime.binding import Binding, InputBuffer, RejectCounter
from runtime.codec import Registry, Reject, encode_plain, stamp_of
from runtime.config import from_dict

MS = 1_000_000


def msg(t_ns: int, seq: int, value: float = 0.0) -> dict:
    return {"stamp": stamp_of(t_ns), "seq": seq, "value": value}


def test_latest_strictly_before_t():
    buf = InputBuffer()
    assert buf.latest_before(10**12) is None
    for k in range(3):
        buf.push(msg(k * 20 * MS, k))
    assert buf.latest_before(0) is None
    assert buf.latest_before(1)["seq"] == 0
    assert buf.latest_before(20 * MS)["seq"] == 0, "a message stamped t is not seen at t"
    assert buf.latest_before(20 * MS + 1)["seq"] == 1
    assert buf.latest_before(40 * MS)["seq"] == 1
    assert buf.latest_before(40 * MS + 1)["seq"] == 2
    assert buf.latest_before(10**12)["seq"] == 2, "the latest is held (zero-order hold)"
    assert buf.last_seq == 2


def test_newer_messages_wait_and_older_ones_are_discarded():
    buf = InputBuffer()
    buf.push(msg(0, 0))
    buf.push(msg(100 * MS, 1))
    buf.push(msg(200 * MS, 2))
    assert buf.latest_before(50 * MS)["seq"] == 0
    assert buf.latest_before(150 * MS)["seq"] == 1
    assert len(buf._queue) == 2, "older messages than the one returned are dropped"
    assert buf.latest_before(250 * MS)["seq"] == 2
    assert len(buf._queue) == 1


def test_memory_stays_bounded_when_stepping():
    buf = InputBuffer()
    for k in range(10_000):
        buf.push(msg(k * MS, k))
        assert buf.latest_before(k * MS + 1)["seq"] == k
    assert len(buf._queue) == 1


def test_a_future_stamped_message_does_not_freeze_the_input():
    """Input is untrusted: one message stamped far in the future (a foreign publisher, a replay,
    a skewed clock) must not hide every later, older-stamped message from the node."""
    buf = InputBuffer()
    buf.push(msg(0, 0))
    buf.push(msg(10**18, 1))
    for k in range(1, 5):
        buf.push(msg(k * 20 * MS, 1 + k))
    assert buf.latest_before(90 * MS)["stamp"] == stamp_of(80 * MS)
    assert len(buf._queue) <= 2


# --- Binding ---


@pytest.fixture
def demo_stack():
    return from_dict(
        {
            "name": "unit",
            "seed": 1,
            "nodes": {
                "source": {"type": "runtime.demo:Source", "noise": 0.0},
                "filter": {"type": "runtime.demo:Filter"},
            },
        }
    )


@pytest.fixture(scope="module")
def registry() -> Registry:
    return Registry()


def test_outputs_are_stamped_with_t_and_numbered_per_topic(demo_stack, registry):
    source = Binding(demo_stack.build("source"), registry, 5_000, "inprocess")
    seqs, stamps = [], []
    for k in range(4):
        [(topic, data, *_)] = source.step(k * 20 * MS)
        message = json.loads(data)
        assert topic == "signal/raw"
        seqs.append(message["seq"])
        stamps.append(message["stamp"])
    assert seqs == [0, 1, 2, 3]
    assert stamps == [stamp_of(5_000 + k * 20 * MS) for k in range(4)]
    assert source.last_seqs() == {"signal/raw": 3}
    assert source.steps == 4


def test_the_filter_sees_only_what_was_stamped_before_its_step(demo_stack, registry):
    source = Binding(demo_stack.build("source"), registry, 0, "inprocess")
    filt = Binding(demo_stack.build("filter"), registry, 0, "inprocess")
    [(_, first, *_)] = source.step(0)
    filt.receive("signal/raw", first)
    [(_, out0, *_)] = filt.step(0)
    assert json.loads(out0)["value"] == 0.0, "at t = 0 the message stamped 0 is not visible"
    [(_, out1, *_)] = filt.step(20 * MS)
    assert json.loads(out1)["value"] == 0.0  # sin(0) = 0 with noise 0 ... and then:
    [(_, second, *_)] = source.step(20 * MS)
    filt.receive("signal/raw", second)
    [(_, out2, *_)] = filt.step(40 * MS)
    raw = json.loads(second)["value"]
    assert raw > 0
    assert json.loads(out2)["value"] == pytest.approx(raw / (1 + 0.2 * 50))


def test_bad_inputs_are_counted_per_topic_and_reason_and_not_buffered(demo_stack, registry):
    filt = Binding(demo_stack.build("filter"), registry, 0, "inprocess")
    assert filt.receive("signal/raw", b"nope") is None
    assert filt.receive("signal/raw", b'{"stamp":{"sec":0,"nsec":0},"seq":0,"value":NaN}') is None
    assert filt.receive("signal/raw", b"nope2") is None
    assert filt.receive("not/an/input", b"nope") is None
    assert filt.rejects.counts == {("signal/raw", "malformed"): 2, ("signal/raw", "nonfinite"): 1}
    assert filt.rejects.total == 3
    assert filt.buffers["signal/raw"].latest_before(10**18) is None
    stats = json.loads(filt.stats(1_000 * MS, 1.0)[1])
    assert stats["rejects"] == 3
    assert stats["reject_detail"] == [
        {"topic": "signal/raw", "reason": "malformed", "count": 2},
        {"topic": "signal/raw", "reason": "nonfinite", "count": 1},
    ]


def test_non_finite_output_is_dropped_without_using_a_seq(demo_stack, registry):
    source = Binding(demo_stack.build("source"), registry, 0, "inprocess")
    source.node.step = lambda t, inputs: {"signal/raw": {"value": math.nan}}
    assert source.step(0) == []
    assert source.rejects.counts == {("out:signal/raw", "nonfinite"): 1}
    assert source.last_seqs() == {"signal/raw": -1}
    source.node.step = lambda t, inputs: {"signal/raw": {"value": 1.0}}
    assert json.loads(source.step(20 * MS)[0][1])["seq"] == 0


def test_a_wire_only_output_is_encoded_straight_with_the_same_bytes_and_rejects(
    demo_stack, registry
):
    checked = Binding(demo_stack.build("source"), registry, 5_000, "lockstep")
    straight = Binding(demo_stack.build("source"), registry, 5_000, "lockstep")
    straight.wire_only = frozenset({"signal/raw"})
    outputs = [{"value": 0.25}, {"value": math.nan}, {"value": "high"}, {"value": -1.5}]
    for binding in (checked, straight):
        binding.node.step = lambda t, inputs: {"signal/raw": outputs[round(t / 0.02)]}
    kinds = []
    for k in range(len(outputs)):
        a, b = checked.step_local(k * 20 * MS), straight.step_local(k * 20 * MS)
        assert [(t, s) for t, _, s in a] == [(t, s) for t, _, s in b]
        for (_, mine, _), (_, theirs, _) in zip(a, b, strict=True):
            kinds.append((type(mine), type(theirs)))
            plain = mine if isinstance(mine, bytes) else encode_plain(mine)
            assert theirs == plain, "the bytes on the wire are the same"
    assert kinds == [(dict, bytes), (bytes, bytes), (dict, bytes)], "NaN: no message, no seq"
    assert straight.rejects.counts == checked.rejects.counts
    assert straight.rejects.counts == {("out:signal/raw", "nonfinite"): 1}
    assert straight.last_seqs() == checked.last_seqs() == {"signal/raw": 2}


def test_an_undeclared_output_is_an_error(demo_stack, registry):
    source = Binding(demo_stack.build("source"), registry, 0, "inprocess")
    source.node.step = lambda t, inputs: {"signal/other": {"value": 1.0}}
    with pytest.raises(KeyError, match="undeclared output"):
        source.step(0)


def test_stats_windows(demo_stack, registry):
    source = Binding(demo_stack.build("source"), registry, 0, "lockstep")
    period = 1_000 * MS
    published = []
    for k in range(151):
        t = k * 20 * MS
        source.step(t, lateness_s=0.001 * (k % 10))
        if source.stats_due(t, period):
            published.append(json.loads(source.stats(t, 1.0)[1]))
    assert [s["seq"] for s in published] == [0, 1, 2]
    assert [s["steps"] for s in published] == [51, 101, 151]
    assert published[1]["rate_hz"] == 50.0
    assert published[1]["jitter_p50_s"] == pytest.approx(0.0045, abs=1e-3)
    assert published[1]["jitter_max_s"] == pytest.approx(0.009)
    assert published[1]["clock"] == "lockstep" and published[1]["node"] == "source"


def test_rejects_are_logged_once_per_burst(monkeypatch, caplog):
    monkeypatch.setattr(binding_mod, "BURST_S", 0.2)
    counter = RejectCounter("filter")
    with caplog.at_level(logging.WARNING, logger="hil.binding"):
        for _ in range(5):
            counter.add("signal/raw", Reject("malformed", "bad"))
        counter.add("signal/other", Reject("schema", "value: expected a number"))
        time.sleep(0.25)
        counter.add("signal/raw", Reject("oversize", "300000 bytes"))
    lines = [r.getMessage() for r in caplog.records]
    assert len(lines) == 3, lines
    assert lines[0] == "filter: dropped malformed message on signal/raw: bad"
    assert "signal/other" in lines[1] and "schema" in lines[1]
    assert lines[2].startswith("filter: dropped oversize message on signal/raw")
    assert lines[2].endswith("(+4 more since the last report)")
    assert counter.total == 7


def test_the_wire_receiver_keeps_bytes_and_agrees_with_receive(demo_stack, registry):
    from hil_testkit import MALFORMED_SIGNALS

    eager = Binding(demo_stack.build("filter"), registry, 0, "realtime")
    lazy = Binding(demo_stack.build("filter"), registry, 0, "realtime")
    keep = lazy.receiver("signal/raw")
    good = [registry.encode("demo.Signal", {"value": 0.25 * k}, k * 20 * MS, k) for k in range(3)]
    for data in good:
        assert eager.receive("signal/raw", data, 7) is not None
        assert keep(data, 7) is True
    for _, data, _ in MALFORMED_SIGNALS:
        assert eager.receive("signal/raw", data) is None
        assert keep(data) is False
    assert lazy.rejects.counts == eager.rejects.counts
    assert sum(lazy.rejects.counts.values()) == len(MALFORMED_SIGNALS)
    buffer = lazy.buffers["signal/raw"]
    assert buffer.last_seq == eager.buffers["signal/raw"].last_seq == 2
    kept = list(buffer._queue)
    assert [type(entry[1]) for entry in kept] == [bytes, bytes, bytes], "nothing decoded yet"
    for t in (1, 20 * MS + 1, 10**12):
        seen = buffer.latest_before(t)
        assert seen == eager.buffers["signal/raw"].latest_before(t)
        assert buffer.origin == 7
        assert buffer.latest_before(t) is seen, "a message is decoded once, when first read"
    assert type(kept[0][1]) is bytes, "the superseded first message was never decoded"
    with pytest.raises(KeyError):
        lazy.receiver("not/an/input")


def test_the_wire_receiver_keeps_what_only_the_reference_accepts_and_refuses_oversize(
    demo_stack, registry
):
    from runtime.codec import MAX_PAYLOAD

    lazy = Binding(demo_stack.build("filter"), registry, 0, "realtime")
    keep = lazy.receiver("signal/raw")
    open_stamp = b'{"stamp":{"sec":0,"nsec":5,"junk":1},"seq":4,"value":0.5}'
    assert keep(open_stamp, 3) is True, "the strict check refuses it, the reference accepts it"
    buffer = lazy.buffers["signal/raw"]
    assert [type(entry[1]) for entry in buffer._queue] == [dict], "kept decoded"
    assert buffer.last_seq == 4
    assert buffer.latest_before(6)["stamp"] == {"sec": 0, "nsec": 5, "junk": 1}
    assert buffer.origin == 3
    big = registry.encode("demo.Signal", {"value": 1.0}, 10, 5)
    big = big[:-1] + b" " * (MAX_PAYLOAD - len(big) + 1) + b"}"
    assert len(big) == MAX_PAYLOAD + 1 and registry.types["demo.Signal"].strict_check(big)
    assert keep(big) is False
    assert lazy.rejects.counts == {("signal/raw", "oversize"): 1}
    assert buffer.last_seq == 4
