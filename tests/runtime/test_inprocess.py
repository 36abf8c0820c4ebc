"""Executor 1 in-process (no network): deterministic, and the order of nodes within a tick cannot
change the result, because a reader only sees messages stamped strictly before its t.
"""

from __future__ import annotations

from hil_testkit import read_mcap

from runtime.codec import Registry
from runtime.config import from_dict
from runtime.executors import EXIT_OK, inprocess
from runtime.mcap_log import McapLog

NODES = {
    "source": {"type": "runtime.demo:Source", "rate": 50},
    "filter": {"type": "runtime.demo:Filter", "rate": 50},
    "sink": {"type": "runtime.demo:Sink", "rate": 10, "stop_after": 2},
}


def record(tmp_path, name: str, order: list[str], seed: int = 7):
    stack = from_dict({"name": "order", "seed": seed, "nodes": {n: NODES[n] for n in order}})
    path = tmp_path / f"{name}.mcap"
    log = McapLog(path, Registry(), stack.vehicle)
    result = inprocess.run(stack, duration=5.0, recorder=log, epoch_ns=1000)
    log.finish()
    assert result.code == EXIT_OK and result.reason == "sink done after 2 s"
    assert result.t_end == 2.0
    return read_mcap(path)


def test_node_order_within_a_tick_does_not_matter(tmp_path):
    forward = record(tmp_path, "forward", ["source", "filter", "sink"])
    backward = record(tmp_path, "backward", ["sink", "filter", "source"])
    assert forward.data_topics() == ["signal/filtered", "signal/raw", "signal/summary"]
    for topic in forward.data_topics():
        assert forward.payloads(topic) == backward.payloads(topic), topic
    assert len(forward.payloads("signal/raw")) == 101


def test_same_seed_same_stream_other_seed_other_stream(tmp_path):
    a = record(tmp_path, "a", list(NODES))
    b = record(tmp_path, "b", list(NODES))
    c = record(tmp_path, "c", list(NODES), seed=8)
    for topic in a.data_topics():
        assert a.digest(topic) == b.digest(topic), topic
    assert a.digest("signal/raw") != c.digest("signal/raw")


def test_the_filter_lags_its_input_by_one_tick(tmp_path):
    rec = record(tmp_path, "lag", list(NODES))
    raw = rec.decoded("signal/raw")
    filtered = rec.decoded("signal/filtered")
    value = 0.0
    for k, out in enumerate(filtered):
        if k > 0:
            value += (raw[k - 1]["value"] - value) / (1.0 + 0.2 * 50.0)
        assert out["value"] == value, k  # bit for bit, the message stamped one tick earlier
        assert out["stamp"] == raw[k]["stamp"]
