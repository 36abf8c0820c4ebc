"""runtime/mcap_log.py's message path and packed chunk indexes: the same file bytes as mcap's
own ``add_message`` and index list, and readable back with the mcap library."""

from __future__ import annotations

import signal
import subprocess
import sys
import time

import pytest
from hil_testkit import DEMO, hil_argv, read_mcap
from mcap.exceptions import McapError
from mcap.reader import make_reader

from runtime.codec import Registry
from runtime.mcap_log import McapLog, WriterProcess, read_messages

REGISTRY = Registry()


def write(path, public: bool) -> None:
    """Three channels, chunks closed by size, one log time out of order, a seq past 32 bits."""
    log = McapLog(path, REGISTRY, "sirene", chunk_size=2048, flush_period=1e9)
    if public:
        log._add_message = log._writer.add_message
        log._writer._Writer__chunk_indices = []
    for k in range(600):
        topic = ("nav/state", "sensors/gyro", "stats/vehicle")[k % 3]
        t = 1_000_000_000 + k * 20_000_000 - (5_000_000 if k == 300 else 0)
        data = REGISTRY.encode("demo.Signal", {"value": k / 7}, t, k)
        log.write(topic, "demo.Signal", data, t, t + 1, k + (1 << 32 if k == 599 else 0))
    log.finish({"note": "test"})


def test_fast_message_path_writes_the_bytes_mcap_writes(tmp_path):
    write(tmp_path / "fast.mcap", public=False)
    write(tmp_path / "public.mcap", public=True)
    assert (tmp_path / "fast.mcap").read_bytes() == (tmp_path / "public.mcap").read_bytes()


def test_the_file_reads_back_with_its_index(tmp_path):
    write(tmp_path / "run.mcap", public=False)
    with open(tmp_path / "run.mcap", "rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        assert summary.statistics.message_count == 600
        assert len(summary.chunk_indexes) > 3, "chunks closed by size"
        messages = list(reader.iter_messages(log_time_order=True))
    assert len(messages) == 600
    times = [m.log_time for _, _, m in messages]
    assert times == sorted(times)
    assert {c.topic for _, c, _ in messages} == {"nav/state", "sensors/gyro", "stats/vehicle"}
    assert messages[-1][2].sequence == 599


def write_through(log, count: int = 600) -> None:
    """``count`` messages on three channels through ``log`` (McapLog or WriterProcess)."""
    for k in range(count):
        topic = ("nav/state", "sensors/gyro", "stats/vehicle")[k % 3]
        t = 1_000_000_000 + k * 20_000_000
        data = REGISTRY.encode("demo.Signal", {"value": k / 7}, t, k)
        log.write_many([(topic, "demo.Signal", data, t, t, k // 3 + (5 if k == 598 else 0))])


def test_the_writer_process_writes_the_file_mcap_log_writes(tmp_path):
    here = McapLog(tmp_path / "here.mcap", REGISTRY, "sirene", chunk_size=2048, flush_period=1e9)
    there = WriterProcess(tmp_path / "there.mcap", [], "sirene", chunk_size=2048, flush_period=1e9)
    for log in (here, there):
        log.metadata("run", {"seed": 3, "nodes": ["a", "b"]})
        write_through(log)
        log.finish({"note": "test"})
    assert (tmp_path / "there.mcap").read_bytes() == (tmp_path / "here.mcap").read_bytes()
    assert there.count == here.count == 600
    assert there.seq_gaps == here.seq_gaps == {"sensors/gyro": 5}
    assert there.last_seqs() == here.last_seqs()


def test_a_path_the_writer_cannot_open_fails_at_once_with_its_name(tmp_path):
    (tmp_path / "taken").mkdir()
    with pytest.raises(IsADirectoryError) as raised:
        WriterProcess(tmp_path / "taken", [], "sirene")
    assert raised.value.filename == str(tmp_path / "taken")
    done = subprocess.run(
        [*hil_argv(), "sim", str(DEMO), "--duration", "1", "--record", str(tmp_path / "taken")],
        capture_output=True,
        text=True,
        check=False,
    )
    assert done.returncode == 2, done.stderr
    assert done.stderr.strip().splitlines() == [f"hil: {tmp_path / 'taken'}: Is a directory"]


KILLED = """
import os, signal, sys
from runtime.codec import Registry
from runtime.mcap_log import WriterProcess
registry = Registry()
log = WriterProcess(sys.argv[1], [], "sirene", flush_period=1e9)
for k in range(300):
    t = 1_000_000_000 + k * 20_000_000
    data = registry.encode("demo.Signal", {"value": k}, t, k)
    log.write_many([("nav/state", "demo.Signal", data, t, t, k)])
log.metadata("handed over", {"messages": 300})
os.kill(os.getpid(), signal.SIGKILL)
"""


def test_a_killed_run_leaves_a_finished_file_with_all_it_handed_over(tmp_path):
    path = tmp_path / "killed.mcap"
    done = subprocess.run([sys.executable, "-c", KILLED, str(path)], check=False, timeout=60)
    assert done.returncode == -signal.SIGKILL
    deadline = time.monotonic() + 20
    summary = None
    while summary is None and time.monotonic() < deadline:
        with open(path, "rb") as f:
            try:
                summary = make_reader(f).get_summary()
            except Exception:  # not finished yet
                summary = None
        time.sleep(0.1)
    assert summary is not None, "the writer did not finish the file after its parent died"
    assert summary.statistics.message_count == 300


def test_hil_sim_records_the_same_messages_with_either_writer(tmp_path):
    runs = {}
    for writer in ("process", "inline"):
        path = tmp_path / f"{writer}.mcap"
        argv = ["sim", str(DEMO), "--record", str(path), "--epoch-ns", "1000", "--quiet"]
        done = subprocess.run(
            [*hil_argv(), *argv, "--writer", writer], capture_output=True, text=True, check=False
        )
        assert done.returncode == 0, done.stderr
        runs[writer] = read_mcap(path)
    process, inline = runs["process"], runs["inline"]
    assert process.data_topics() == inline.data_topics() != []
    for topic in process.data_topics():
        assert process.payloads(topic) == inline.payloads(topic), topic
    assert process.metadata["recording"] == inline.metadata["recording"]


@pytest.fixture(scope="module")
def demo_run(tmp_path_factory):
    """A ``hil sim`` recording of the demo stack, in many small chunks."""
    path = tmp_path_factory.mktemp("read") / "demo.mcap"
    argv = ["sim", str(DEMO), "--record", str(path), "--set", "record.chunk_size=4096", "--quiet"]
    done = subprocess.run([*hil_argv(), *argv], capture_output=True, text=True, check=False)
    assert done.returncode == 0, done.stderr
    return path


def mcap_messages(path, topics=None) -> list[tuple]:
    """What mcap's own reader gives, in file order, as ``read_messages`` tuples."""
    with open(path, "rb") as stream:
        found = make_reader(stream).iter_messages(topics=topics, log_time_order=False)
        return [(c.topic, m.sequence, m.log_time, m.publish_time, m.data) for _, c, m in found]


@pytest.mark.parametrize("topics", [None, ["signal/filtered", "stats/sink"], ["no/such/topic"]])
def test_read_messages_gives_what_mcaps_reader_gives(demo_run, topics):
    expected = mcap_messages(demo_run, topics)
    assert [tuple(m)[:5] for m in read_messages(demo_run, topics)] == expected
    assert {m.type for m in read_messages(demo_run, ["signal/filtered"])} == {"demo.Signal"}
    assert topics == ["no/such/topic"] or len(expected) > 100


def test_a_file_cut_short_reads_as_far_as_it_goes_then_raises(demo_run, tmp_path):
    whole = [tuple(m) for m in read_messages(demo_run)]
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(demo_run.read_bytes()[: demo_run.stat().st_size * 6 // 10])
    got = []
    with pytest.raises((McapError, EOFError, ValueError)):
        for message in read_messages(cut):
            got.append(tuple(message))
    assert 0 < len(got) < len(whole) and got == whole[: len(got)]
