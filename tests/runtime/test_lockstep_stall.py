"""Lockstep without a clock still names the node that stalls a run: a node process frozen in the
middle of a run (SIGSTOP, its Zenoh session too, under a lease long enough that its token stays)
ends the run after ``clock.step_timeout`` with the node's name, its process is killed at once
(it would send no final acknowledgement, and a frozen one takes no SIGTERM), and nothing is left
behind."""

from __future__ import annotations

import os
import signal
import time

import pytest
from hil_testkit import DEMO, LiveHil, gone, listen, node_pid, wait_until_flowing

from runtime.executors import EXIT_RUNTIME

pytestmark = pytest.mark.slow


@pytest.mark.timing  # the end within 8 s of the freeze
@pytest.mark.cores(0)  # the run waits on a frozen node (0.10 cores)
def test_a_frozen_node_is_named_after_the_step_timeout(tmp_path, port):
    up = LiveHil(
        "up", str(DEMO), "--clock", "lockstep", "--duration", "3000", "--no-record",
        "--set", "nodes.sink.stop_after=5000", "--set", "zenoh.lease_ms=60000",
        "--set", "clock.step_timeout=2", *listen(port), cwd=tmp_path,
    )  # fmt: skip
    frozen = None
    try:
        wait_until_flowing(port)
        frozen = node_pid(up.popen.pid, "filter")
        assert frozen is not None, up.text()
        os.kill(frozen, signal.SIGSTOP)
        frozen_at = time.monotonic()
        code = up.wait(timeout=60)
        took = time.monotonic() - frozen_at
    finally:
        up.kill()
    assert code == EXIT_RUNTIME, up.text()
    found = up.first_line("no step from ['filter'] within 2 s")
    assert found is not None, up.text()
    assert gone(frozen), frozen
    # the frozen process is killed at once: it sends no final acknowledgement and takes no
    # SIGTERM (it waited 5 s for the first and 7 s more before SIGKILL: 14 s in all)
    assert took < 8.0, f"hil up ended {took:.1f} s after the freeze, for a 2 s step timeout"
