"""No data lost: the recorder of a real-time ``hil up`` is SIGKILLed mid-run.

A witness (a bare Zenoh client on the router) counts every message the stack publishes. At the
kill, the file holds no summary and perhaps half a chunk, yet ``hil check``'s reader gets every
message of every finished chunk, each topic a gap-free prefix of what was published, and
``hil recover`` turns it into a complete file with the same messages. What is lost is the tail
the recorder had not yet closed into a chunk: at most ``record.flush_period`` (1 s) of traffic.
"""

from __future__ import annotations

import collections
import os
import signal
import threading
import time

import pytest
from hil_testkit import DEMO, children_of, listen, raw_client, run_hil_async, wait_for_sample
from process_kit import stop_up
from test_recover import chunk_ends, file_messages

from runtime.check import read_run
from runtime.recover import recover

pytestmark = pytest.mark.slow

RUN_S = 12
KILL_AFTER_S = 4.5
FLUSH_S = 1.0


class Witness:
    """Counts the messages seen per topic, and the count at a moment (the kill)."""

    def __init__(self, session, key: str) -> None:
        self.counts: collections.Counter = collections.Counter()
        self.lock = threading.Lock()
        self.sub = session.declare_subscriber(key, self._on)

    def _on(self, sample) -> None:
        topic = str(sample.key_expr).split("/", 2)[2]
        with self.lock:
            self.counts[topic] += 1

    def snapshot(self) -> collections.Counter:
        with self.lock:
            return collections.Counter(self.counts)


def recorder_pid(up_pid: int, timeout: float = 20.0) -> int:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        for pid, argv in children_of(up_pid).items():
            if "record" in argv:
                return pid
        time.sleep(0.1)
    raise AssertionError("no `hil record` child")


@pytest.mark.cores(0.5)
def test_sigkill_of_the_recorder_loses_only_the_unfinished_chunk(tmp_path, port):
    out = tmp_path / "crash.mcap"
    up = run_hil_async(
        "up", str(DEMO), "--clock", "realtime", "--duration", str(RUN_S), "--record", str(out),
        "--set", "nodes.sink.stop_after=1000", "--set", f"record.flush_period={FLUSH_S}",
        *listen(port),
        cwd=tmp_path,
    )  # fmt: skip
    try:
        with raw_client(port) as session:
            witness = Witness(session, "hil/demo/**")
            assert wait_for_sample(session, "hil/demo/signal/filtered", timeout=30) is not None
            pid = recorder_pid(up.pid)
            time.sleep(KILL_AFTER_S)
            os.kill(pid, signal.SIGKILL)
            published = witness.snapshot()  # what went out while the recorder lived
            time.sleep(0.5)
        stdout, stderr = up.communicate(timeout=RUN_S + 60)
    finally:
        stop_up(up)
    assert "recorder" in stdout + stderr  # the run says it lost its recorder

    run = read_run(out)  # `hil check` on the file as the crash left it
    assert run.truncated, "a killed recorder cannot have written the summary"
    in_file = sum(len(t.sequence) for t in run.topics.values())
    ends = chunk_ends(out)
    assert ends and in_file == ends[-1][1], "every message of every finished chunk is read"
    for topic, log in run.topics.items():
        if log.sequence:  # the file holds a gap-free prefix of each publisher's stream
            assert log.sequence == list(
                range(log.sequence[0], log.sequence[0] + len(log.sequence))
            ), topic

    result = recover(out)
    assert result.messages == in_file and result.cut
    assert len(file_messages(result.output)) == in_file

    total = sum(published.values())
    recorded = collections.Counter({t: len(log.sequence) for t, log in run.topics.items()})
    lost = sum((published - recorded).values())
    rate = total / (KILL_AFTER_S + 1.0)  # about: messages per second of the run so far
    print(
        f"\nrecorder SIGKILL after {KILL_AFTER_S:g} s: {total} messages published before the "
        f"kill, {in_file} in finished chunks, {lost} lost ({lost / rate:.2f} s of traffic); "
        f"hil recover kept {result.messages}"
    )
    assert 0 < in_file <= total
    assert lost <= rate * (FLUSH_S + 0.5), (lost, rate)
