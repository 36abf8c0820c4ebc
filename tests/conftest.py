"""Shared by every test folder: ``hil_testkit`` (beside this file) is importable from all.

The suite runs on three workers (pyproject.toml) and shares the CPU's cores out among them, so
that a worker whose test mostly waits (on a real-time run, a device, a timeout) does not leave
a core idle, and no test's wall-clock bound meets more load than it was written for:

- a test holds its share of the cores while it runs: one core, or what its ``cores`` marker
  says: ``cores(0.5)`` for one that mostly waits (two of them and one ordinary test run at
  once), ``cores("all")`` for a bound that needs the machine to itself, ``cores(0)`` for none.
  The shares are lock files in the temporary folder, two a core. So a ``timing`` test meets
  at most one core's worth of other tests, as it did when the suite ran on two workers;
- tests that measure time and tests that load the CPU with ``SCHED_FIFO`` stacks never run at
  the same moment: a ``timing`` test holds a shared lock on one more file, an
  ``exclusive_cpu`` test holds it exclusively, so they wait for each other and nothing else
  does. Slots are taken before that lock, so no two tests wait for each other in a circle.

The suite starts some thousands of Python processes (every ``hil`` command and each node of
every stack). Where the environment says ``PYTHONDONTWRITEBYTECODE``, each of them would
compile the project's modules again (a quarter of a second of CPU each); so the processes the
tests start keep their bytecode in one cache folder of this user's temporary folder
(``PYTHONPYCACHEPREFIX``), never in the checkout.
"""

from __future__ import annotations

import fcntl
import os
import tempfile
import time
from collections.abc import Iterator
from contextlib import ExitStack
from pathlib import Path

import pytest

CPU_LOCK = Path(tempfile.gettempdir()) / f"auv-hil-tests-{os.getuid()}.cpu.lock"
"""The lock every worker of every test run of this user shares."""

if os.environ.pop("PYTHONDONTWRITEBYTECODE", None):
    os.environ.setdefault(
        "PYTHONPYCACHEPREFIX", str(Path(tempfile.gettempdir()) / f"auv-hil-tests-{os.getuid()}.pyc")
    )


SLOT_POLL_S = 0.02
"""How often a test waiting for its share of the cores looks for one [s]."""

SLOTS_PER_CORE = 2
"""Lock files a core: the finest share a ``cores`` marker can ask for is half a core."""


def core_slots() -> list[Path]:
    """The lock files of the cores this process may run on."""
    count = SLOTS_PER_CORE * len(os.sched_getaffinity(0))
    return [CPU_LOCK.with_suffix(f".slot{i}") for i in range(count)]


def wanted_slots(node: pytest.Item) -> int:
    """How many slots a test holds: what its ``cores`` marker says, one core without it."""
    marker = node.get_closest_marker("cores")
    total = len(core_slots())
    if marker is None:
        return min(SLOTS_PER_CORE, total)
    (cores,) = marker.args
    return total if cores == "all" else min(round(float(cores) * SLOTS_PER_CORE), total)


def take_slots(count: int, stack: ExitStack) -> None:
    """Hold ``count`` slots until ``stack`` closes: all of them in order when it is all of them
    (so two such tests cannot each hold a part), otherwise ``count`` free ones at once or none
    (a test never holds part of its share while it waits for the rest)."""
    slots = core_slots()
    if count == 0:
        return
    if count == len(slots):
        for path in slots:
            fcntl.flock(stack.enter_context(path.open("a")), fcntl.LOCK_EX)
        return
    while True:
        locked = []
        for path in slots:
            handle = path.open("a")
            try:
                fcntl.flock(handle, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except BlockingIOError:
                handle.close()
                continue
            locked.append(handle)
            if len(locked) == count:
                for handle in locked:
                    stack.enter_context(handle)
                return
        for handle in locked:
            handle.close()
        time.sleep(SLOT_POLL_S)


def pytest_collection_modifyitems(items: list[pytest.Item]) -> None:
    """Files with the most whole-stack runs (``slow``) first, the quick ones last (each file in
    its order): the workers take files in this order, so that the end of a run is short tests
    filling the cores, not one long run keeping a worker after the others are done."""
    slow: dict[Path, int] = {}
    for item in items:
        slow[item.path] = slow.get(item.path, 0) + (item.get_closest_marker("slow") is not None)
    order = {path: rank for rank, path in enumerate(sorted(slow, key=lambda p: -slow[p]))}
    items.sort(key=lambda item: order[item.path])


@pytest.fixture(autouse=True)
def _cpu_lock(request: pytest.FixtureRequest) -> Iterator[None]:
    """Take the cores' slots, then the CPU lock, as the test's markers ask (unlocked on close)."""
    if request.node.get_closest_marker("exclusive_cpu") is not None:
        mode = fcntl.LOCK_EX
    elif request.node.get_closest_marker("timing") is not None:
        mode = fcntl.LOCK_SH
    else:
        mode = None
    with ExitStack() as stack:
        take_slots(wanted_slots(request.node), stack)
        if mode is not None:
            fcntl.flock(stack.enter_context(CPU_LOCK.open("a")), mode)
        yield
