"""Shared by every test folder: ``hil_testkit`` (beside this file) is importable from all.

Tests that measure time and tests that load the CPU with ``SCHED_FIFO`` stacks must not run
at the same moment on the two workers: a ``timing`` test holds a shared lock on a file in the
temporary folder, an ``exclusive_cpu`` test holds it exclusively, so they wait for each other
and nothing else does.
"""

from __future__ import annotations

import fcntl
import os
import tempfile
from collections.abc import Iterator
from pathlib import Path

import pytest

CPU_LOCK = Path(tempfile.gettempdir()) / f"auv-hil-tests-{os.getuid()}.cpu.lock"
"""The lock every worker of every test run of this user shares."""


@pytest.fixture(autouse=True)
def _cpu_lock(request: pytest.FixtureRequest) -> Iterator[None]:
    """Take the CPU lock as the test's markers ask: exclusively, shared, or not at all."""
    if request.node.get_closest_marker("exclusive_cpu") is not None:
        mode = fcntl.LOCK_EX
    elif request.node.get_closest_marker("timing") is not None:
        mode = fcntl.LOCK_SH
    else:
        yield
        return
    with CPU_LOCK.open("a") as lock:
        fcntl.flock(lock, mode)
        try:
            yield
        finally:
            fcntl.flock(lock, fcntl.LOCK_UN)
