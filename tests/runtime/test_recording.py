"""The recorder's MCAP reads back complete and self-describing.

Every published seq is present (0..N-1 per topic, in order, no gaps), the metadata records
run, config, graph, versions, host and recording are there, chunks are zstd, channels are
``json`` with ``jsonschema`` schemas named after the message type, and every payload matches
its schema (checked with the reference ``jsonschema`` library).
"""

from __future__ import annotations

import json

import jsonschema
import pytest

pytestmark = pytest.mark.slow

METADATA = {"run", "config", "graph", "versions", "host", "recording"}


@pytest.fixture(params=["lockstep", "sim"])
def recording(request, demo_recordings):
    return demo_recordings[request.param]


def test_every_seq_is_present_in_order(recording):
    assert len(recording.messages) == 6
    for topic, messages in recording.messages.items():
        seqs = [json.loads(m.data)["seq"] for m in messages]
        assert seqs == list(range(len(seqs))), topic
        assert [m.sequence for m in messages] == seqs, topic
    gaps = json.loads(recording.metadata["recording"]["seq_gaps"])
    assert gaps == {}
    last = json.loads(recording.metadata["recording"]["last_seq"])
    assert last == {t: len(m) - 1 for t, m in recording.messages.items()}
    assert int(recording.metadata["recording"]["messages"]) == sum(
        len(m) for m in recording.messages.values()
    )


def test_metadata_records(recording, demo_recordings):
    assert set(recording.metadata) >= METADATA
    run = recording.metadata["run"]
    assert run["name"] == "demo" and run["seed"] == "7" and run["vehicle"] == "demo"
    assert run["epoch_ns"] == "1000"
    assert run["clock_mode"] == (
        "lockstep" if recording is demo_recordings["lockstep"] else "inprocess"
    )
    config = json.loads(recording.metadata["config"]["yaml"])
    assert config["seed"] == 7 and set(config["nodes"]) == {"source", "filter", "sink"}
    graph = json.loads(recording.metadata["graph"]["json"])
    assert graph["filter"]["inputs"] == {"signal/raw": "demo.Signal"}
    assert graph["source"]["outputs"]["signal/raw"] == {"type": "demo.Signal", "rate": 50}
    versions = recording.metadata["versions"]
    assert {"python", "auv-hil", "eclipse-zenoh", "mcap", "numpy"} <= set(versions)
    assert recording.metadata["host"]["hostname"]
    if recording is demo_recordings["lockstep"]:
        extra = recording.metadata["recording"]
        assert json.loads(extra["missing_at_end"]) == {} and extra["unparsed"] == "0"


def test_chunks_channels_and_schemas(recording):
    assert recording.chunk_compressions == {"zstd"}
    graph = json.loads(recording.metadata["graph"]["json"])
    types = {t: o["type"] for n in graph.values() for t, o in n["outputs"].items()}
    types.update({f"stats/{n}": "hil.NodeStats" for n in graph})
    assert set(recording.messages) == set(types)
    for topic, channel in recording.channels.items():
        schema = recording.schemas[topic]
        assert channel.message_encoding == "json", topic
        assert schema.encoding == "jsonschema", topic
        assert schema.name == types[topic], topic
        assert channel.metadata["key"] == f"hil/demo/{topic}"
        validator = jsonschema.Draft202012Validator(json.loads(schema.data))
        for message in recording.messages[topic]:
            validator.validate(json.loads(message.data))


def test_log_and_publish_times_follow_the_stamps(recording):
    for topic, messages in recording.messages.items():
        for message in messages:
            stamp = json.loads(message.data)["stamp"]
            assert message.publish_time == stamp["sec"] * 1_000_000_000 + stamp["nsec"], topic
            assert message.log_time >= message.publish_time, topic
        stamps = [m.publish_time for m in messages]
        assert stamps == sorted(stamps), topic
