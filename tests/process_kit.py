"""Stopping a ``hil up`` that a test started, children and all, even when the test failed."""

from __future__ import annotations

import os
import signal
import subprocess

from hil_testkit import children_of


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
    children += [pid for pid in children_of(popen.pid) if pid not in children]
    popen.kill()
    popen.wait()
    for pid in children:
        try:
            os.kill(pid, signal.SIGKILL)
        except ProcessLookupError:
            pass
