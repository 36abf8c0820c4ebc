"""A node killed with SIGKILL is reported by the orchestrator within 1 s, and
``hil up`` exits non-zero, in real time and in lockstep (where a dead node must not leave the
barrier waiting for its acknowledgement).
"""

from __future__ import annotations

import os
import signal
import time

import pytest
from hil_testkit import (
    DEMO,
    LiveHil,
    gone,
    listen,
    node_pid,
    raw_client,
    read_mcap,
    wait_for_sample,
)

from runtime.executors import EXIT_RUNTIME

pytestmark = pytest.mark.slow

REPORT_WITHIN_S = 1.0


@pytest.mark.parametrize("clock", ["realtime", "lockstep"])
def test_a_killed_node_is_reported_within_a_second(tmp_path, port, clock):
    out = tmp_path / "killed.mcap"
    up = LiveHil(
        "up", str(DEMO), "--clock", clock, "--duration", "300", "--record", str(out),
        "--set", "nodes.sink.stop_after=1000", *listen(port), cwd=tmp_path,
    )  # fmt: skip
    try:
        with raw_client(port) as session:
            first = wait_for_sample(session, "hil/demo/signal/filtered", timeout=30)
        assert first is not None, up.text()
        time.sleep(1.0)  # into the steady state
        pid = node_pid(up.popen.pid, "filter")
        assert pid is not None, up.text()
        others = [p for p in (node_pid(up.popen.pid, n) for n in ("source", "sink")) if p]
        assert len(others) == 2
        killed_at = time.monotonic()
        os.kill(pid, signal.SIGKILL)
        code = up.wait(timeout=60)
    finally:
        up.kill()
    found = up.first_line("filter exited with code -9") or up.first_line("filter lost")
    assert found is not None, up.text()
    latency = found[0] - killed_at
    print(f"\n{clock}: SIGKILL of filter -> '{found[1].strip()}' after {1e3 * latency:.0f} ms")
    assert latency < REPORT_WITHIN_S, up.text()
    assert code == EXIT_RUNTIME, up.text()
    assert "(t = " in found[1] and f"exit {EXIT_RUNTIME}" in found[1]
    for other in others:  # the orchestrator left nothing behind
        assert gone(other), other
    rec = read_mcap(out)  # the recording of the aborted run is finished and readable
    assert len(rec.messages["signal/raw"]) > 0
    assert "recording" in rec.metadata
