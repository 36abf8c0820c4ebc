"""Shared by every test folder: ``hil_testkit`` (beside this file) is importable from all.

The suite runs on three workers (pyproject.toml) and shares the CPU's cores out among them, so
that a worker whose test mostly waits (on a real-time run, a device, a timeout) does not leave
a core idle, and no test's wall-clock bound meets more load than it was written for:

- a test holds its share of the cores while it runs: one core, or what its ``cores`` marker
  says: ``cores(0.5)`` for one that mostly waits (two of them and one ordinary test run at
  once), ``cores("all")`` for a bound that needs the machine to itself, ``cores(0)`` for none.
  The shares are lock files in the temporary folder, two a core. So a ``timing`` test meets
  at most one core's worth of other tests, as it did when the suite ran on two workers (one and
  a half beside the bridge's ``timing`` tests, which wait on their peers and say ``cores(0.5)``:
  their bounds held beside two and three busy loops on the two cores);
- tests that measure time and tests that load the CPU with ``SCHED_FIFO`` stacks never run at
  the same moment: a ``timing`` test holds a shared lock on one more file, an
  ``exclusive_cpu`` test holds it exclusively, so they wait for each other and nothing else
  does. Slots are taken before that lock, so no two tests wait for each other in a circle;
- a fixture of a module or of the session (a recorded run, a Ray cluster, shared by the tests
  of a file) holds one core while it sets up: pytest sets it up before the first test that
  needs it takes its share, and so beside the shares of two other tests it would be a third
  core's worth of work on two cores.

A ``timing`` test runs beside a probe of the host (``WakeupProbe``: a process that sleeps to
deadlines as a node does and notes how late it woke). One that fails while the host kept that
process from running for ``HOST_STALL_S`` or more (the hypervisor's steal, a burst of the
machine's load) is run again, up to ``HOST_RERUNS`` times, and the end of the run names it with
the stall and the failure; one that fails on a host that ran the probe on time fails at once,
and a bound broken by the code fails every time. A test's own bound may allow what the host
took from that probe in an interval (the ``host_probe`` fixture), and no more.

Tests press Ctrl-C on the processes they start (SIGINT). A suite started where SIGINT is
ignored (in the background of a script, under ``nohup``) would hand that on to every process it
starts, whose Ctrl-C would then do nothing; so the suite's processes take SIGINT as a terminal's
foreground job does.

The suite starts some thousands of Python processes (every ``hil`` command and each node of
every stack). Where the environment says ``PYTHONDONTWRITEBYTECODE``, each of them would
compile the project's modules again (a quarter of a second of CPU each); so the processes the
tests start keep their bytecode in one cache folder of this user's temporary folder
(``PYTHONPYCACHEPREFIX``), never in the checkout.
"""

from __future__ import annotations

import fcntl
import json
import os
import signal
import tempfile
import time
from collections.abc import Iterator
from contextlib import ExitStack, contextmanager
from pathlib import Path

import pytest
from _pytest.runner import runtestprotocol
from wakeup_probe import WakeupProbe

CPU_LOCK = Path(tempfile.gettempdir()) / f"auv-hil-tests-{os.getuid()}.cpu.lock"
"""The lock every worker of every test run of this user shares."""

if os.environ.pop("PYTHONDONTWRITEBYTECODE", None):
    os.environ.setdefault(
        "PYTHONPYCACHEPREFIX", str(Path(tempfile.gettempdir()) / f"auv-hil-tests-{os.getuid()}.pyc")
    )

if signal.getsignal(signal.SIGINT) is signal.SIG_IGN:
    signal.signal(signal.SIGINT, signal.default_int_handler)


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
    cores = _cores(node)
    total = len(core_slots())
    if cores is None:
        return min(SLOTS_PER_CORE, total)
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


HOST_STALL_S = 0.02
"""How long the host kept the probe from running [s], beside a failed ``timing`` test, for that
test to run again: a period of the stacks' 50 Hz loops, more than any of the tests' bounds
leave for the host."""

HOST_RERUNS = 2
"""How many times at most a ``timing`` test runs again after failing beside such a stall."""

PROBE_PERIOD_S = 0.002
"""The probe's period beside a ``timing`` test [s] (a stall shows as at least this much less)."""

HOST_PROBE = pytest.StashKey[WakeupProbe]()
"""Where a ``timing`` test's item keeps the probe beside it, for ``host_probe``."""


@pytest.hookimpl(tryfirst=True)
def pytest_runtest_protocol(item: pytest.Item, nextitem: pytest.Item | None) -> bool | None:
    """A ``timing`` test beside the probe, and again where it failed beside a stall of the
    host; only the last run's reports count, with the earlier runs' failures in them."""
    if item.get_closest_marker("timing") is None:
        return None
    item.ihook.pytest_runtest_logstart(nodeid=item.nodeid, location=item.location)
    earlier: list[str] = []
    for _ in range(HOST_RERUNS + 1):
        with WakeupProbe(PROBE_PERIOD_S) as probe:
            item.stash[HOST_PROBE] = probe
            reports = runtestprotocol(item, nextitem=nextitem, log=False)
        stall = max(probe.late_s(), default=0.0)
        failed = next((report for report in reports if report.failed), None)
        if failed is None or stall < HOST_STALL_S or len(earlier) == HOST_RERUNS:
            break
        lines = failed.longreprtext.splitlines() or [""]
        why = next((line[1:].strip() for line in lines if line.startswith("E ")), lines[-1])
        earlier.append(f"failed while the host kept a process waiting {stall * 1e3:.0f} ms: {why}")
    for report in reports:
        if earlier:
            report.user_properties.append(("host_reruns", earlier))
        item.ihook.pytest_runtest_logreport(report=report)
    item.ihook.pytest_runtest_logfinish(nodeid=item.nodeid, location=item.location)
    return True


@pytest.fixture
def host_probe(request: pytest.FixtureRequest) -> WakeupProbe:
    """The probe beside this ``timing`` test, the one its reruns are decided by: for a bound
    that allows what the host took in an interval (``WakeupProbe.stolen``)."""
    probe = request.node.stash.get(HOST_PROBE, None)
    assert probe is not None, "host_probe is for tests marked timing"
    return probe


_reruns: dict[str, list[str]] = {}
"""The ``timing`` tests run again after a stall of the host, with why (on the controller)."""


def pytest_terminal_summary(terminalreporter) -> None:
    """Name every test that ran again after a stall of the host, and what it failed with."""
    if _reruns:
        terminalreporter.section("run again after a stall of the host")
        for nodeid, earlier in _reruns.items():
            for line in earlier:
                terminalreporter.write_line(f"{nodeid}: {line}")


DURATIONS = Path(__file__).with_name("durations.json")
"""Each test file's measured time [s] (its tests' calls and teardowns, one run): the order the
workers take files in. ``pytest --store-durations`` writes it again after a run that passed."""

UNMEASURED_S = 10.0
"""What a file not in DURATIONS is taken to cost [s]: a new file runs early, not in the tail."""


def pytest_addoption(parser: pytest.Parser) -> None:
    parser.addoption(
        "--store-durations",
        action="store_true",
        help=f"after a run that passes, write each test file's time to {DURATIONS.name}",
    )


def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    """Files that need the machine to themselves (``cores("all")``) first, while nothing else
    is running to be waited for; then the longest first (DURATIONS), each file in its order.
    The workers take files in this order (``--no-loadscope-reorder``), so that the end of a run
    is short files filling the cores, not one long run keeping a worker after the others are
    done."""
    measured = json.loads(DURATIONS.read_text()) if DURATIONS.exists() else {}
    alone = {item.path for item in items if _cores(item) == "all"}

    def key(path: Path) -> tuple[bool, float, str]:  # the same order on every worker
        name = Path(os.path.relpath(path, config.rootpath)).as_posix()
        return path not in alone, -measured.get(name, UNMEASURED_S), name

    order = {path: rank for rank, path in enumerate(sorted({i.path for i in items}, key=key))}
    items.sort(key=lambda item: order[item.path])


def _cores(item: pytest.Item) -> float | str | None:
    """What the test's ``cores`` marker asks for (None: unmarked)."""
    marker = item.get_closest_marker("cores")
    return None if marker is None else marker.args[0]


_spent: dict[str, float] = {}


def pytest_runtest_logreport(report: pytest.TestReport) -> None:
    """Add up each file's calls and teardowns (not its setups: they wait for the cores); note
    the tests run again after a stall of the host."""
    for name, earlier in report.user_properties:
        if name == "host_reruns":
            _reruns[report.nodeid] = earlier
    if report.when != "setup":
        name = report.nodeid.split("::")[0]
        _spent[name] = _spent.get(name, 0.0) + report.duration


def pytest_sessionfinish(session: pytest.Session, exitstatus: int) -> None:
    """With ``--store-durations``, on the controller, after a run that passed: DURATIONS, the
    files of this run measured again, the others kept."""
    config = session.config
    store = config.getoption("store_durations") and not hasattr(config, "workerinput")
    if store and exitstatus == 0:
        old = json.loads(DURATIONS.read_text()) if DURATIONS.exists() else {}
        new = {name: round(seconds, 1) for name, seconds in _spent.items()}
        rows = sorted({**old, **new}.items(), key=lambda row: -row[1])
        DURATIONS.write_text(json.dumps(dict(rows), indent=1) + "\n")


_holding = False
"""Whether this worker holds a share of the cores right now (for a test or a fixture)."""


@contextmanager
def _share(count: int) -> Iterator[None]:
    """Hold ``count`` slots, and say so in ``_holding``."""
    global _holding
    with ExitStack() as stack:
        take_slots(count, stack)
        _holding = True
        try:
            yield
        finally:
            _holding = False


@pytest.hookimpl(hookwrapper=True)
def pytest_fixture_setup(fixturedef: pytest.FixtureDef, request: pytest.FixtureRequest):
    """A fixture broader than a test does its setup under one core's share (none where this
    worker holds one already: another fixture's, or a test's that asked for it late)."""
    if fixturedef.scope == "function" or _holding:
        yield
        return
    with _share(min(SLOTS_PER_CORE, len(core_slots()))):
        yield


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
        stack.enter_context(_share(wanted_slots(request.node)))
        if mode is not None:
            fcntl.flock(stack.enter_context(CPU_LOCK.open("a")), mode)
        yield
