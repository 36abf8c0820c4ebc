"""The host probe (tests/wakeup_probe.py) that the timing tests and ``bench/soak.py`` run
beside: it steps under ``SCHED_FIFO`` when given a priority, as the nodes of a stack with
``clock.priority`` do (ordinary scheduling without one), and what it was kept from running
(SIGSTOP here, as a host that does not schedule it) shows in ``stolen`` and ``late_s``."""

from __future__ import annotations

import os
import signal
import time

import pytest
from wakeup_probe import WakeupProbe


def test_the_probe_steps_under_the_priority_it_is_given():
    with WakeupProbe(0.01, 0.0) as ordinary:
        assert os.sched_getscheduler(ordinary.pid) == os.SCHED_OTHER
    if os.geteuid() != 0:
        pytest.skip("SCHED_FIFO needs root (or CAP_SYS_NICE)")
    with WakeupProbe(0.01, 0.0003, priority=7) as fifo:
        assert os.sched_getscheduler(fifo.pid) == os.SCHED_FIFO
        assert os.sched_getparam(fifo.pid).sched_priority == 7


@pytest.mark.timing
def test_a_stall_of_the_probe_shows_in_stolen_and_in_its_lateness():
    with WakeupProbe(0.005, 0.0) as probe:
        time.sleep(0.2)
        start = time.time_ns()
        os.kill(probe.pid, signal.SIGSTOP)
        time.sleep(0.15)
        os.kill(probe.pid, signal.SIGCONT)
        end = time.time_ns()
        time.sleep(0.1)
        stolen = probe.stolen(start, end)
        quiet = probe.stolen(start - 150_000_000, start - 50_000_000)
    assert 0.12 <= stolen <= 0.3, stolen
    assert quiet < stolen, (quiet, stolen)  # the interval's, not the largest of the run
    assert max(probe.late_s()) >= 0.12
