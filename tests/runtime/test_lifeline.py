"""No process outlives ``hil up``: a SIGKILL of the orchestrator stops every child it started
(and the fork server that forked them) within a second (runtime/lifeline.py), in each clock
mode, and a child started by hand is not bound to its shell."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from hil_testkit import DEMO, children_of, fork_servers_of, gone, listen, pick_port, run_hil_async

from runtime import lifeline

CHILD = (
    "import sys, time; from runtime import lifeline; "
    "print(lifeline.bind(), flush=True); time.sleep(30)"
)


def wait_gone(pids: list[int], timeout: float) -> float:
    """Seconds until every pid in ``pids`` has exited (fails after ``timeout``)."""
    start = time.monotonic()
    while not all(gone(pid) for pid in pids):
        left = [pid for pid in pids if not gone(pid)]
        assert time.monotonic() - start < timeout, f"still running: {left}"
        time.sleep(0.02)
    return time.monotonic() - start


@pytest.mark.slow
@pytest.mark.timing  # a wall-clock bound: never beside a SCHED_FIFO stack (tests/conftest.py)
@pytest.mark.cores("all")  # nor beside a test that loads a core (1.6 s beside a lockstep run)
@pytest.mark.parametrize("clock", ["lockstep", "realtime"])
def test_sigkill_of_hil_up_leaves_no_child(tmp_path: Path, clock: str) -> None:
    up = run_hil_async(
        "up", str(DEMO), "--clock", clock, "--duration", "600", "--record",
        str(tmp_path / "run.mcap"), "--set", "nodes.sink.stop_after=500",
        *listen(pick_port()), cwd=tmp_path,
    )  # fmt: skip
    try:
        deadline = time.monotonic() + 30
        while len(children_of(up.pid)) < 4 and time.monotonic() < deadline:
            time.sleep(0.2)
        time.sleep(2.0)  # running, not starting
        children = list(children_of(up.pid))
        assert len(children) == 4, children  # three nodes and the recorder
        servers = fork_servers_of(up.pid)  # and what forked them (runtime/forkserver.py)
        assert len(servers) == 1, servers
        up.kill()
        up.wait(10)
        took = wait_gone(children + servers, timeout=5.0)
        print(f"{clock}: every child of a SIGKILLed hil up gone in {took * 1e3:.0f} ms")
        assert took < 1.0
    finally:
        if up.poll() is None:
            up.kill()


def test_a_child_of_a_killed_parent_stops_and_one_started_by_hand_does_not(tmp_path):
    parent = subprocess.Popen(  # a stand-in orchestrator that starts one bound child
        [sys.executable, "-c",
         "import os, subprocess, sys, time; from runtime import lifeline; "
         f"subprocess.Popen([sys.executable, '-c', {CHILD!r}], "
         "env=dict(os.environ, **lifeline.env())); time.sleep(30)"],
        cwd=tmp_path,
    )  # fmt: skip
    loose = subprocess.Popen([sys.executable, "-c", CHILD], stdout=subprocess.PIPE, text=True)
    try:
        deadline = time.monotonic() + 10
        while not children_of(parent.pid) and time.monotonic() < deadline:
            time.sleep(0.05)
        (child,) = children_of(parent.pid)
        time.sleep(0.5)
        assert not gone(child)
        parent.kill()
        parent.wait()
        assert wait_gone([child], timeout=2.0) < 1.0
        assert loose.stdout.readline().strip() == "False"  # no variable: not bound
        assert loose.poll() is None
    finally:
        loose.kill()
        parent.kill()


def test_a_parent_that_died_before_bind_is_noticed():
    """The variable names a pid that is not (or no longer) the parent: stop at once."""
    env = dict(os.environ, **{lifeline.ENV: str(os.getpid() + 10_000_000)})
    child = subprocess.run([sys.executable, "-c", CHILD], env=env, timeout=10)
    assert child.returncode == -signal.SIGTERM


@pytest.mark.slow
def test_a_killed_fork_server_takes_its_processes_along_and_the_run_says_so(tmp_path):
    """The fork server (runtime/forkserver.py) SIGKILLed mid-run: nobody would reap its
    children or hear of their exits, so ``hil up`` kills them, says why and exits 3."""
    up = run_hil_async(
        "up", str(DEMO), "--clock", "realtime", "--duration", "600", "--no-record",
        "--set", "nodes.sink.stop_after=50000", *listen(pick_port()), cwd=tmp_path,
    )  # fmt: skip
    try:
        deadline = time.monotonic() + 30
        while len(children_of(up.pid)) < 3 and time.monotonic() < deadline:
            time.sleep(0.2)
        children = list(children_of(up.pid))
        (server,) = fork_servers_of(up.pid)
        assert len(children) == 3, children
        time.sleep(1.0)  # running, not starting
        os.kill(server, signal.SIGKILL)
        out, err = up.communicate(timeout=30)
        assert up.returncode == 3, out + err
        assert "the fork server exited with code -9: its 3 processes were killed" in err, err
        assert wait_gone(children, timeout=2.0) < 2.0
    finally:
        if up.poll() is None:
            up.kill()
