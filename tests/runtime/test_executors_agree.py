"""Executor 1 (``hil sim``) and executor 2 (``hil up --clock lockstep``) agree, whatever the
placement: one process per node (the demo's default) or nodes grouped in one process.

Same config, seed and epoch give the same stream on every data topic: same count, same order,
same payload bytes. ``stats/*`` carries wall-clock diagnostics, so it is only checked to exist.
"""

from __future__ import annotations

import pytest
from hil_testkit import DEMO, EPOCH_NS, assert_same_stream, listen, pick_port, read_mcap, run_hil

pytestmark = pytest.mark.slow

DATA_TOPICS = ["signal/filtered", "signal/raw", "signal/summary"]
STATS_TOPICS = ["stats/filter", "stats/sink", "stats/source"]


def test_sim_and_lockstep_streams_are_identical(demo_recordings):
    sim, lock = demo_recordings["sim"], demo_recordings["lockstep"]
    assert sim.data_topics() == DATA_TOPICS
    assert lock.data_topics() == DATA_TOPICS
    for topic in DATA_TOPICS:
        a, b = sim.payloads(topic), lock.payloads(topic)
        assert len(a) == len(b), topic
        first = next((i for i, (x, y) in enumerate(zip(a, b, strict=True)) if x != y), None)
        assert first is None, f"{topic}: message {first} differs: {a[first]!r} != {b[first]!r}"
        assert sim.digest(topic) == lock.digest(topic), topic
        assert [m.sequence for m in sim.messages[topic]] == [
            m.sequence for m in lock.messages[topic]
        ]
    # The demo stops at sink.stop_after = 10 s: ticks 0..10 s at 50 Hz on every node's tick.
    assert len(sim.payloads("signal/raw")) == 501
    assert len(sim.payloads("signal/summary")) == 101


def test_stats_topics_exist_in_both(demo_recordings):
    for rec in (demo_recordings["sim"], demo_recordings["lockstep"]):
        for topic in STATS_TOPICS:
            stats = rec.decoded(topic)
            assert len(stats) == 10, (rec.path, topic)
            assert stats[-1]["node"] == topic.split("/")[1]
    assert {s["clock"] for s in demo_recordings["sim"].decoded("stats/source")} == {"inprocess"}
    assert {s["clock"] for s in demo_recordings["lockstep"].decoded("stats/source")} == {"lockstep"}


def test_a_different_seed_gives_a_different_stream(demo_recordings, tmp_path):
    other = tmp_path / "seed8.mcap"
    done = run_hil(
        "sim", str(DEMO), "--seed", "8", "--record", str(other), "--quiet",
        "--epoch-ns", str(EPOCH_NS), cwd=tmp_path,
    )  # fmt: skip
    assert done.returncode == 0, done.stderr
    rec = read_mcap(other)
    base = demo_recordings["sim"]
    assert len(rec.payloads("signal/raw")) == len(base.payloads("signal/raw"))
    assert rec.digest("signal/raw") != base.digest("signal/raw")
    assert rec.digest("signal/filtered") != base.digest("signal/filtered")
    # ... while the stamps, which do not depend on the seed, are the same.
    stamps = [(m["stamp"], m["seq"]) for m in rec.decoded("signal/raw")]
    assert stamps == [(m["stamp"], m["seq"]) for m in base.decoded("signal/raw")]


@pytest.mark.parametrize(
    "groups",
    [["processes.chain=[source, filter]"], ["processes.chain=[source, filter, sink]"]],
    ids=["source+filter, sink", "all in one"],
)
def test_a_process_group_gives_the_same_stream(demo_recordings, tmp_path, groups):
    """Nodes of one process exchange messages in process, the stream stays that of hil sim;
    the stop request of the sink ends every process after the same step."""
    path = tmp_path / "grouped.mcap"
    sets = [arg for group in groups for arg in ("--set", group)]
    done = run_hil(
        "up", str(DEMO), "--clock", "lockstep", "--record", str(path), "--epoch-ns",
        str(EPOCH_NS), *sets, *listen(pick_port()), cwd=tmp_path,
    )  # fmt: skip
    assert done.returncode == 0, done.stdout + done.stderr
    assert "sink done after 10 s" in done.stdout + done.stderr
    grouped = read_mcap(path)
    assert_same_stream(demo_recordings["sim"], grouped)
    assert_same_stream(demo_recordings["lockstep"], grouped)
    for topic in STATS_TOPICS:
        assert grouped.decoded(topic)[-1]["node"] == topic.split("/")[1]
