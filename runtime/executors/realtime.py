"""Executor 3: real time over Zenoh (also warped): a process steps on absolute deadlines
``epoch + k * base / warp`` (drift-free, never sleep(period)), where ``base`` is the greatest
common divisor of its nodes' periods; at tick k its due nodes step one after the other in config
order (the order of ``hil sim``), in one thread, so nodes of one process never contend for the
interpreter.

Each node of a process has its own deadline in the tick, its phase: node i (config order) steps
``i * slot`` after the tick's deadline, ``slot`` being ``clock.slot`` (wall time, default 2 ms,
room for a step and its publishes) or less, so that every phase lies in the first half of the
base period (``PHASE_SPREAD``): the plant's vehicle, thrusters and sensors at 0, 2 and 4 ms of
their 20 ms tick. A later node's lateness then no longer holds the earlier nodes' steps, only
what they overrun of their slot (``clock.slot: 0`` steps them all at the tick's deadline). The
phase is wall time only: the step of tick k still runs at run time ``k * base``, sees the latest
inputs stamped before it and stamps its outputs with it (the semantics of ``hil sim`` and
lockstep, which have no phases), the order within a tick stays config order, and a node's data
age (``age_*`` in ``stats/<node>``) counts its phase, since its outputs leave that much after
their stamp. Each node measures its lateness (the period error in ``stats/<node>``) against its
own deadline; ticks a process had to skip (it woke a whole base period or more behind) are
counted as overruns of every node due in them.

Processes are staggered the same way: the ticks of the process at place i of the run's
``processes`` (in ``@clock/info``) are ``i * clock.stagger`` late (wall time, default 0.5 ms,
shrunk so that all lie within ``STAGGER_SPREAD`` of the stack's base period), which adds to its
nodes' phases. Without it the first nodes of every process wake at the same instant, more of
them than there are cores, and a ``SCHED_FIFO`` thread does not preempt another of its
priority: the last ones wait for the others' steps.

In a node process the stepping thread, and it alone, asks for ``SCHED_FIFO`` at
``clock.priority`` N (0, the default, does not ask), so that its wake-ups preempt ordinary work
on the machine; its Zenoh threads and the stop callback keep ordinary scheduling. The Zenoh
threads of the router (``hil up``) and of the recorder run at N - 1 (``raise_transport``): the
nodes wait on them through BLOCK. Priority is opt-in because on a 2-core host already loaded
with real-time work the kernel's real-time throttling still stalls whole ticks. Where the
system refuses (no ``CAP_SYS_NICE``, no ``RLIMIT_RTPRIO``) a process runs at ordinary priority
and says so in its log; a node process whose steps keep it behind its deadlines for ``HOG_S``
of CPU returns to ordinary priority. The stepping thread sleeps until ``clock.spin`` (default
0.3 ms) before a deadline and watches the clock for the rest: the machine's wake-up latency
(0.2-0.3 ms here, under ``SCHED_FIFO`` too) is spent before the deadline instead of after it.
Inputs wait in Zenoh FIFOs that the stepping thread takes right before each step
(``ProcessHost.drain``): no callback thread competes with a step, or with a wake-up, for the
interpreter."""

from __future__ import annotations

import logging
import math
import os
import queue
import threading
import time
from collections.abc import Mapping, Sequence
from typing import Any

from runtime.config import parse_clock
from runtime.executors import (
    EXIT_MISSION_FAILED,
    EXIT_OK,
    Watch,
)
from runtime.node import NS
from runtime.process import ProcessHost, query_info

START_MARGIN_S = 0.3
"""The epoch is set this far after every node is ready, so all start at t = 0."""

log = logging.getLogger("hil.realtime")

HOG_S = 1.0
"""A ``SCHED_FIFO`` stepping thread that has found every deadline already past for this much
CPU time [s] (its steps take longer than their period) returns to ordinary scheduling: at
real-time priority it would hold a core from everything else on the machine."""

PHASE_SPREAD = 0.5
"""The phases of a process lie within this fraction of its base period: the last node still
has half a period for its step and for its messages to reach the other processes."""

STAGGER_SPREAD = 0.25
"""The processes' staggered ticks lie within this fraction of the stack's base period."""


def due_in(first: int, count: int, every: int) -> int:
    """How many of the ticks ``first .. first + count - 1`` are multiples of ``every``."""
    return (first + count - 1) // every - (first - 1) // every if count > 0 else 0


def phases(periods_ns: Sequence[int], warp: float, slot_s: float) -> list[float]:
    """Wall offset [s] after a tick's deadline of each node of a process (their periods in
    config order): ``i * slot_s``, the slot shrunk to fit the phases in ``PHASE_SPREAD``."""
    wall_base_s = math.gcd(*periods_ns) / warp / NS
    slot = min(slot_s, PHASE_SPREAD * wall_base_s / len(periods_ns))
    return [i * slot for i in range(len(periods_ns))]


def stagger(place: int, count: int, wall_base_s: float, stagger_s: float) -> float:
    """Wall offset [s] of the ticks of the process at ``place`` of the run's ``count``
    processes (``@clock/info``'s ``processes``): ``place * stagger_s``, the stagger shrunk so
    that every process's lies within ``STAGGER_SPREAD`` of the stack's base period (wall)."""
    return place * min(stagger_s, STAGGER_SPREAD * wall_base_s / max(count, 1))


def _fifo(priority: int) -> str | None:
    """Put the calling thread under ``SCHED_FIFO`` at ``priority``; None, or why the system
    refused (no ``CAP_SYS_NICE``, no ``RLIMIT_RTPRIO``)."""
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))
    except OSError as error:
        return error.strerror
    return None


def raise_priority(name: str, priority: int) -> bool:
    """Put the calling thread of process ``name`` under ``SCHED_FIFO`` at ``priority`` (0:
    leave it) and log what it steps under; whether it got it."""
    if priority <= 0:
        log.info("%s: stepping under ordinary scheduling (clock.priority 0)", name)
        return False
    refused = _fifo(priority)
    if refused:
        log.warning(
            "%s: SCHED_FIFO %d refused (%s): stepping under ordinary scheduling, with more "
            "jitter (clock.priority: 0 does not ask)", name, priority, refused,
        )  # fmt: skip
        return False
    log.info("%s: stepping under SCHED_FIFO %d", name, priority)
    return True


def raise_transport(name: str, clock: Mapping[str, Any]) -> bool:
    """In a real-time run whose nodes step under ``SCHED_FIFO`` (``clock.priority`` N), put the
    calling thread of ``name`` (``hil up``, whose session is the router, or the recorder) under
    ``SCHED_FIFO`` N - 1 (at least 1) before it opens its session, so that the Zenoh threads
    the session starts inherit it: at ordinary priority they would lose the CPU to everything
    else on the machine while the nodes wait on them through BLOCK. Below the nodes, so that
    they never hold a step. Whether it got it (``ordinary`` returns the calling thread)."""
    priority = int(clock["priority"])
    if parse_clock(clock["mode"])[0] != "realtime" or priority <= 0:
        return False
    below = max(1, priority - 1)
    refused = _fifo(below)
    if refused:
        log.warning(
            "%s: SCHED_FIFO %d refused (%s): its transport runs under ordinary scheduling",
            name, below, refused,
        )  # fmt: skip
        return False
    log.info("%s: transport under SCHED_FIFO %d, below the nodes' %d", name, below, priority)
    return True


def ordinary() -> None:
    """Return the calling thread to ordinary scheduling (threads it starts later, and processes
    it spawns, then start ordinary too)."""
    os.sched_setscheduler(0, os.SCHED_OTHER, os.sched_param(0))


def wait_until(deadline_ns: float, stop: threading.Event, spin_ns: int) -> bool:
    """Until the wall clock reads ``deadline_ns``: sleep to ``spin_ns`` before it, then watch
    the clock; True when told to stop meanwhile."""
    delay = (deadline_ns - spin_ns - time.time_ns()) / NS
    if delay > 0 and stop.wait(delay):
        return True
    while time.time_ns() < deadline_ns:
        pass
    return False


def lower_priority(name: str, busy_s: float) -> None:
    """Return the calling thread of process ``name`` to ordinary scheduling: it has stepped
    ``busy_s`` [s of CPU] behind its deadlines without a pause."""
    ordinary()
    log.warning(
        "%s: %.1f s of steps behind its deadlines without a pause: back to ordinary "
        "scheduling, so that the rest of the machine (the router, the recorder) still runs",
        name, busy_s,
    )  # fmt: skip


def serve(host: ProcessHost) -> None:
    """Step the process's nodes on their deadlines until the process is told to stop."""
    clock = host.stack.config["clock"]
    real_time = raise_priority(host.name, clock["priority"])
    spin_ns = round(clock["spin"] * NS)
    idle_cpu = time.thread_time_ns()
    """This thread's CPU time when it last found a deadline still ahead [ns] (CPU time, so that
    a stall of the whole machine does not count as a step that holds the CPU)."""
    bindings = host.bindings
    warp = float(host.info["warp"])
    epoch_wall = int(host.info["epoch_wall_ns"])
    base = math.gcd(*(b.period_ns for b in bindings))
    every = [b.period_ns // base for b in bindings]
    wall_base = base / warp
    slot = float(clock["slot"])
    order = host.info.get("processes", [])
    place = order.index(host.name) if host.name in order else 0
    wall_stack_base_s = int(host.info["base_period_ns"]) / warp / NS
    shift = stagger(place, len(order), wall_stack_base_s, float(clock["stagger"]))
    offsets = phases([b.period_ns for b in bindings], warp, slot)
    for binding, phase in zip(bindings, offsets, strict=True):
        binding.phase_s = shift + phase
    schedule = [(b, n, b.phase_s * NS) for b, n in zip(bindings, every, strict=True)]
    now = time.time_ns()
    k = max(0, int(-(-(now - epoch_wall) * warp // base))) if now > epoch_wall else 0
    while not host.stop.is_set():
        tick = epoch_wall + k * wall_base
        for binding, n, offset in schedule:
            if k % n:
                continue
            deadline = tick + offset
            if real_time:  # the hog guard: CPU time is a system call, so only under FIFO
                if deadline > time.time_ns():
                    idle_cpu = time.thread_time_ns()
                elif (busy := time.thread_time_ns() - idle_cpu) > HOG_S * NS:
                    lower_priority(host.name, busy / NS)
                    real_time = False
            if wait_until(deadline, host.stop, spin_ns):
                return
            lateness = (time.time_ns() - deadline) / NS
            host.drain()
            host.step(binding, int(k * base), lateness)
            node = binding.node
            if node.stop_request:
                ok, reason = node.stop_request
                node.stop_request = None
                host.request_stop(node.name, ok, reason)
        k += 1
        behind = (time.time_ns() - (epoch_wall + k * wall_base)) / wall_base
        if behind >= 1:
            skipped = int(behind)
            for binding, n in zip(bindings, every, strict=True):
                binding.overruns += due_in(k, skipped, n)
            k += skipped


def run(host: ProcessHost) -> int:
    """Say ready, wait for the epoch, run the process's nodes until told to stop."""
    host.declare_tokens()
    timeout = host.stack.config["clock"]["start_timeout"]
    info = query_info(
        host.session, host.vehicle, until_started=True, timeout=timeout, stop=host.stop
    )
    if info is None:  # stopped before the start: nothing ran, nothing to acknowledge
        return EXIT_OK
    host.info = info
    for binding in host.bindings:
        binding.epoch_ns = int(host.info["epoch_ns"])
    serve(host)
    host.final_ack()
    return EXIT_OK


def follow(
    info: dict, duration: float | None, requests: queue.Queue, watch: Watch
) -> tuple[int, str, float]:
    """``hil up``'s side of a real-time run: set the epoch (``info``), then watch until the
    duration, a node's stop request (``requests``), a death that ends the run or an interrupt;
    (exit code, reason, run time)."""
    epoch = time.time_ns() + int(START_MARGIN_S * NS)
    info.update(epoch_ns=epoch, epoch_wall_ns=epoch, started=True)
    warp = float(info["warp"])
    while True:
        t = max(0.0, (time.time_ns() - epoch) * warp / NS)
        watch.set_time(t)
        if duration is not None and t >= duration:
            return EXIT_OK, f"duration {duration:g} s reached", t
        ended = watch.verdict(t)
        if ended is not None:
            return ended
        try:
            request = requests.get(timeout=0.05)
        except queue.Empty:
            continue
        return (EXIT_OK if request["ok"] else EXIT_MISSION_FAILED), request["reason"], t
