"""How a real-time process waits for its deadlines: its stepping thread, and only it, runs under
``SCHED_FIFO`` at ``clock.priority`` (none with 0; a refusal is logged and the run goes on;
a process whose steps outlast their period returns to ordinary scheduling), and
``wait_until`` never returns before a deadline however it spins."""

from __future__ import annotations

import os
import re
import subprocess
import sys
import textwrap
import threading
import time
from pathlib import Path

import pytest
from hil_testkit import DEMO, REPO, LiveHil, children_of, listen, node_pid, wait_until_flowing

from runtime.executors.realtime import wait_until

SCHED_OTHER, SCHED_FIFO = 0, 1


def threads_of(pid: int) -> dict[int, tuple[int, int]]:
    """(scheduling policy, real-time priority) of every thread of ``pid``, from /proc."""
    out = {}
    for tid in os.listdir(f"/proc/{pid}/task"):
        stat = Path(f"/proc/{pid}/task/{tid}/stat").read_text()
        fields = stat.rsplit(")", 1)[1].split()
        out[int(tid)] = (int(fields[38]), int(fields[37]))  # stat fields 41 and 40
    return out


ZENOH_THREAD = re.compile(r"^(app|net|acc|tx|rx)-\d+$")
"""Names of the threads of Zenoh's runtimes (/proc/<pid>/task/<tid>/comm)."""


def comm(pid: int, tid: int) -> str:
    """The name of thread ``tid`` of ``pid``."""
    return Path(f"/proc/{pid}/task/{tid}/comm").read_text().strip()


def fifo_allowed() -> bool:
    probe = "import os; os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(10))"
    return subprocess.run([sys.executable, "-c", probe], capture_output=True).returncode == 0


def scheduling_of_nodes(tmp_path, port, *settings: str) -> dict[str, tuple[int, dict]]:
    """Each demo node's process id and ``threads_of`` it, in a running real-time stack."""
    up = LiveHil(
        "up", str(DEMO), "--clock", "realtime", "--duration", "30", "--no-record",
        "--set", "nodes.sink.stop_after=100000", *settings, *listen(port), cwd=tmp_path,
    )  # fmt: skip
    try:
        wait_until_flowing(port)
        pids = {name: node_pid(up.popen.pid, name) for name in ("source", "filter", "sink")}
        assert None not in pids.values(), up.text()
        return {name: (pid, threads_of(pid)) for name, pid in pids.items()}
    finally:
        up.kill()


@pytest.mark.slow
@pytest.mark.exclusive_cpu
def test_only_the_stepping_thread_runs_under_sched_fifo(tmp_path, port):
    if not fifo_allowed():
        pytest.skip("SCHED_FIFO is not allowed here")
    found = scheduling_of_nodes(tmp_path, port, "--set", "clock.priority=12")
    for name, (pid, threads) in found.items():
        assert threads[pid] == (SCHED_FIFO, 12), (name, threads)
        others = {tid: sched for tid, sched in threads.items() if tid != pid}
        assert len(others) >= 3, (name, threads)  # Zenoh's threads are there
        assert set(others.values()) == {(SCHED_OTHER, 0)}, (name, threads)


@pytest.mark.slow
@pytest.mark.exclusive_cpu
def test_a_process_whose_steps_outlast_their_period_returns_to_ordinary_scheduling(tmp_path, port):
    if not fifo_allowed():
        pytest.skip("SCHED_FIFO is not allowed here")
    out = tmp_path / "busy.mcap"
    up = LiveHil(
        "up", str(DEMO), "--clock", "realtime", "--duration", "30", "--record", str(out),
        "--set", "nodes.sink.stop_after=100000", "--set", "nodes.source.busy=0.03",
        "--set", "clock.priority=10", *listen(port), cwd=tmp_path,
    )  # fmt: skip
    try:
        wait_until_flowing(port)
        pids = {name: node_pid(up.popen.pid, name) for name in ("source", "filter")}
        assert None not in pids.values(), up.text()
        deadline = time.monotonic() + 20
        while threads_of(pids["source"])[pids["source"]][0] != SCHED_OTHER:
            assert time.monotonic() < deadline, threads_of(pids["source"])
            time.sleep(0.1)
        assert threads_of(pids["filter"])[pids["filter"]] == (SCHED_FIFO, 10)  # it keeps up
    finally:
        up.kill()
    text = (tmp_path / "busy.mcap.logs" / "source.log").read_text()
    assert "behind its deadlines without a pause: back to ordinary scheduling" in text, text


@pytest.mark.slow
@pytest.mark.exclusive_cpu
def test_the_router_and_the_recorder_run_just_below_the_nodes(tmp_path, port):
    if not fifo_allowed():
        pytest.skip("SCHED_FIFO is not allowed here")
    up = LiveHil(
        "up", str(DEMO), "--clock", "realtime", "--duration", "30",
        "--record", str(tmp_path / "run.mcap"), "--set", "nodes.sink.stop_after=100000",
        "--set", "clock.priority=12", *listen(port), cwd=tmp_path,
    )  # fmt: skip
    try:
        wait_until_flowing(port)
        recorder = [pid for pid, argv in children_of(up.popen.pid).items() if "record" in argv]
        assert len(recorder) == 1, children_of(up.popen.pid)
        pids = {"hil up": up.popen.pid, "recorder": recorder[0]}
        found = {name: threads_of(pid) for name, pid in pids.items()}
        names = {name: {tid: comm(pid, tid) for tid in found[name]} for name, pid in pids.items()}
        source = node_pid(up.popen.pid, "source")
        assert source is not None, up.text()
        found["source"] = threads_of(source)
    finally:
        up.kill()
    for name in pids:  # Zenoh's threads: receiving, sending, accepting...
        zenoh_threads = {
            tid: sched for tid, sched in found[name].items() if ZENOH_THREAD.match(names[name][tid])
        }
        assert {names[name][t].split("-")[0] for t in zenoh_threads} >= {"rx", "tx"}, names
        assert set(zenoh_threads.values()) == {(SCHED_FIFO, 11)}, (name, found[name])
    assert found["source"][source] == (SCHED_FIFO, 12)  # a node process it started: its own
    others = {sched for tid, sched in found["source"].items() if tid != source}
    assert others == {(SCHED_OTHER, 0)}, found["source"]


@pytest.mark.slow
def test_priority_zero_leaves_every_thread_ordinary(tmp_path, port):
    found = scheduling_of_nodes(tmp_path, port, "--set", "clock.priority=0")
    for name, (_, threads) in found.items():
        assert set(threads.values()) == {(SCHED_OTHER, 0)}, (name, threads)


def test_a_refused_priority_is_logged_and_the_thread_stays_ordinary():
    if os.getuid() != 0:
        pytest.skip("needs root to drop to an unprivileged user")
    probe = textwrap.dedent(
        """
        import logging, os
        from runtime.executors.realtime import raise_priority
        logging.basicConfig(level="INFO")
        os.setgid(65534)
        os.setuid(65534)
        granted = raise_priority("plant", 10)
        print(granted, os.sched_getscheduler(0))
        """
    )
    done = subprocess.run(
        [sys.executable, "-c", probe], capture_output=True, text=True, cwd=REPO, timeout=60
    )
    assert done.returncode == 0, done.stderr
    assert done.stdout.split() == ["False", str(SCHED_OTHER)], done.stdout
    assert "plant: SCHED_FIFO 10 refused" in done.stderr, done.stderr
    assert "ordinary scheduling" in done.stderr, done.stderr


def test_wait_until_never_returns_before_the_deadline_and_stops_when_told():
    stop = threading.Event()
    for spin_ns in (0, 300_000, 2_000_000):
        for _ in range(20):
            deadline = time.time_ns() + 3_000_000
            assert wait_until(deadline, stop, spin_ns) is False
            assert time.time_ns() >= deadline
    threading.Timer(0.05, stop.set).start()
    started = time.monotonic()
    assert wait_until(time.time_ns() + 10 * 1_000_000_000, stop, 300_000) is True
    assert time.monotonic() - started < 5
