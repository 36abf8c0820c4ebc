"""Stopping a ``hil up`` that a test started, children and all, even when the test failed."""

from __future__ import annotations

import os
import signal
import subprocess
import time
from pathlib import Path

from hil_testkit import children_of

from runtime.cli import STACKS_SIGNAL


def stop_up(popen: subprocess.Popen, grace_s: float = 15.0) -> None:
    """Ask ``hil up`` to stop (SIGINT, as Ctrl-C); if it does not within ``grace_s``, SIGKILL
    it and each process it started (they run in sessions of their own, so killing the
    orchestrator alone would orphan them)."""
    if popen.poll() is not None:
        return
    children = list(children_of(popen.pid))
    popen.send_signal(signal.SIGINT)
    try:
        popen.wait(grace_s)
        return
    except subprocess.TimeoutExpired:
        pass
    _kill(popen, children)


def interrupt_up(popen: subprocess.Popen, timeout_s: float) -> str:
    """Ctrl-C a ``hil up`` started with its output on a pipe and return that output. One that
    is still running ``timeout_s`` later is a failure: it is asked for every thread's stack
    (``STACKS_SIGNAL``), killed with what it started, and the assertion carries the stacks
    (its own, and each child's from the tail of the child's log)."""
    children = list(children_of(popen.pid))
    popen.send_signal(signal.SIGINT)
    try:
        return popen.communicate(timeout=timeout_s)[0] or ""
    except subprocess.TimeoutExpired:
        pass
    children += [pid for pid in children_of(popen.pid) if pid not in children]
    logs = {pid: _stderr_file(pid) for pid in children}
    for pid in [popen.pid, *children]:
        try:
            os.kill(pid, STACKS_SIGNAL)
        except ProcessLookupError:
            pass
    time.sleep(1.0)
    _kill(popen, children)
    out = popen.communicate()[0] or ""
    tails = [f"--- child {pid} ({log}):\n{log.read_text(errors='replace')[-4000:]}"
             for pid, log in logs.items() if log is not None and log.is_file()]  # fmt: skip
    raise AssertionError(
        f"hil up did not stop within {timeout_s:g} s of SIGINT; its output, with every "
        f"thread's stack at the end:\n{out[-12000:]}\n" + "\n".join(tails)
    )


def _stderr_file(pid: int) -> Path | None:
    """The file a process writes its stderr to (a node's log), if it is a file."""
    try:
        target = Path(os.readlink(f"/proc/{pid}/fd/2"))
    except OSError:
        return None
    return target if target.is_absolute() else None


def _kill(popen: subprocess.Popen, children: list[int]) -> None:
    """SIGKILL ``hil up`` and every process it started."""
    children += [pid for pid in children_of(popen.pid) if pid not in children]
    popen.kill()
    popen.wait()
    for pid in children:
        try:
            os.kill(pid, signal.SIGKILL)
        except ProcessLookupError:
            pass
