"""Executor 2: lockstep over Zenoh, data-driven (conservative parallel simulation).

A node stepping at t sees the latest message of each input stamped strictly before t, and every
node's period is in the graph, so each process knows what its step at t needs: every other node
has stepped through its last step before t. After each tick at which one of its nodes was due, a
process publishes a progress marker on ``@clock/progress/<process>``: ``{t, nodes, seqs}`` (its
nodes have stepped through t; ``seqs`` is the last seq of each output another process reads).
A process steps t as soon as every other node's marker has reached its last step before t and
the messages those markers announce are in (the Chandy-Misra-Bryant idea with one base period
of lookahead; a marker also covers outputs that are not published every step, and ``Raw``
garbage takes no seq, so nobody waits for a message no reader can decode). Processes pipeline
across the cores; no tick or acknowledgement goes through the orchestrator.

One thread per process does it all: inputs and markers wait in Zenoh FIFOs, and the stepping
thread takes them (``ProcessHost.drain``, ``_take_markers``) before each tick's steps and while
it waits, blocked on the inbox of the marker it waits for; no other thread is woken per message,
which is what lockstep's CPU went to. A stop, or a wait longer than ``NUDGE_S``, wakes it with
a sample only its own session sees.

Stops agree with ``hil sim``: a marker carries a node's stop request (``stop``), every process
steps the tick of the request and none the next; ``--duration`` ends every process before the
same run time (``end_ns`` in ``@clock/info``). A process then marks itself ``done`` and waits
for the orchestrator's ``@clock/stop`` to send its final statistics and acknowledgement.
"""

from __future__ import annotations

import logging
import threading
import time
from dataclasses import dataclass, field

import msgspec
import zenoh

from runtime import keys, transport
from runtime.binding import Binding
from runtime.config import Stack
from runtime.executors import (
    EXIT_MISSION_FAILED,
    EXIT_OK,
    EXIT_RUNTIME,
    Watch,
)
from runtime.node import NS
from runtime.process import ProcessHost, query_info

log = logging.getLogger("hil.lockstep")

WATCH_PERIOD_S = 0.05
"""How often ``hil up`` looks at the processes' progress [s of wall time]."""

MARKER_CAPACITY = 65536
"""Markers a process's inbox of one other process holds before the transport waits."""

NUDGE_S = 0.5
"""A stepping thread blocked this long [s of wall time] is woken to look around."""

WAKE = b"@wake"
"""The attachment of the session-local sample that wakes a blocked stepping thread."""

TAKE_POLL_S = 0.0002
"""How often a process looks again for an input message a marker announced and that is not in
yet [s of wall time] (rare: the marker comes after its messages)."""


@dataclass(frozen=True)
class Stop:
    """A node's request to end the run after its step at ``t_ns`` (``order``: config order)."""

    t_ns: int
    order: int
    node: str
    ok: bool
    reason: str


def last_before(t_ns: int, period_ns: int) -> int:
    """Run time of the last step before ``t_ns`` of a node with ``period_ns`` (-1: none)."""
    return (t_ns - 1) // period_ns * period_ns if t_ns > 0 else -1


class StopNote(msgspec.Struct, frozen=True):
    """A marker's stop request: the node that made it and how the run ends."""

    node: str
    ok: bool
    reason: str


class Marker(msgspec.Struct, frozen=True, omit_defaults=True):
    """A progress marker (see the module docstring): its nodes have stepped through ``t``."""

    t: int
    nodes: list[str]
    seqs: dict[str, int] = {}
    stop: StopNote | None = None
    done: bool = False


_read_marker = msgspec.json.Decoder(Marker).decode
encode_marker = msgspec.json.Encoder().encode
"""JSON bytes of a ``Marker`` (what ``parse_marker`` reads back)."""


def parse_marker(data: bytes) -> Marker | None:
    """A progress marker checked for shape in one pass, or None (anyone may put on these
    keys): integers are integers (not booleans), names strings, unknown keys ignored."""
    try:
        return _read_marker(data)
    except (msgspec.DecodeError, msgspec.ValidationError):
        return None


def watched_nodes(stack: Stack) -> set[str]:
    """Nodes some other process waits for: they publish what a node elsewhere reads, or they
    may end the run."""
    process_of = stack.process_of()
    publisher = stack.publisher_of()
    out = {name for name, node in stack.nodes.items() if node.STOPS}
    for name, node in stack.nodes.items():
        for topic in node.inputs:
            source = publisher.get(topic)
            if source is not None and process_of.get(source) != process_of.get(name):
                out.add(source)
    return out


@dataclass
class Frontier:
    """What is known of every node's progress, from the markers: stepped-through run time [ns]
    per node, last announced seq per topic, the earliest stop request and who is done. One
    thread folds the markers in: a process's stepping thread, or ``hil up``'s watcher."""

    order: dict[str, int]
    through: dict[str, int] = field(default_factory=dict)
    seqs: dict[str, int] = field(default_factory=dict)
    stop: Stop | None = None
    done: set[str] = field(default_factory=set)
    stalled: list[str] = field(default_factory=list)
    """The nodes a run ended waiting for, ``clock.step_timeout`` after the last news."""

    def __post_init__(self) -> None:
        self.through = {name: -1 for name in self.order}

    def update(self, marker: Marker) -> None:
        """Fold one marker in."""
        t = marker.t
        for name in marker.nodes:
            if name in self.through and t > self.through[name]:
                self.through[name] = t
        for topic, seq in marker.seqs.items():
            if seq > self.seqs.get(topic, -1):
                self.seqs[topic] = seq
        stop = marker.stop
        if stop is not None and stop.node in self.order:
            self.add_stop(Stop(t, self.order[stop.node], stop.node, stop.ok, stop.reason))
        if marker.done:
            self.done.update(n for n in marker.nodes if n in self.order)

    def add_stop(self, stop: Stop) -> None:
        """Keep the stop ``hil sim`` would keep: the earliest tick, then config order."""
        if self.stop is None or (stop.t_ns, stop.order) < (self.stop.t_ns, self.stop.order):
            self.stop = stop

    def pending(self, needs: dict[str, int]) -> list[str]:
        """Nodes whose progress has not yet reached ``needs``."""
        return [name for name, need in needs.items() if self.through[name] < need]


class Lockstep:
    """The data-driven lockstep loop of one process (see the module docstring)."""

    def __init__(self, host: ProcessHost) -> None:
        self.host = host
        stack = host.stack
        self.base = stack.base_period_ns()
        self.local = {b.node.name for b in host.bindings}
        self.nodes = sorted(self.local)
        self.periods = {n: node.period_ns for n, node in stack.nodes.items()}
        self.frontier = Frontier({name: i for i, name in enumerate(stack.nodes)})
        publisher = stack.publisher_of()
        read = {publisher.get(t) for b in host.bindings for t in b.buffers}
        self.remote = [
            n for n, node in stack.nodes.items()
            if n not in self.local and (n in read or node.STOPS)
        ]  # fmt: skip
        """The nodes whose progress a step here waits for: those it reads, and those that may
        end the run (a stop request at t must be seen before anyone steps past t)."""
        outside = {t for n in stack.nodes if n not in self.local for t in stack.nodes[n].inputs}
        watched = watched_nodes(stack)
        self.watched = [b for b in host.bindings if b.node.name in watched]
        """Nodes here that another process waits for: a marker is due after their steps only."""
        self.announce = sorted(
            t for b in host.bindings for t in [*b.node.outputs, b.stats_topic] if t in outside
        )
        self.inputs = {
            b.node.name: [t for t in b.buffers if t in host.remote_inputs] for b in host.bindings
        }
        self.step_timeout = stack.config["clock"]["step_timeout"]
        self._own = keys.progress(host.vehicle, host.name)
        self._pub = transport.reliable_publisher(host.session, self._own)
        process_of = stack.process_of()
        senders = sorted({process_of[n] for n in self.remote} | set(self.remote))
        self._inboxes = {
            key: host.session.declare_subscriber(key, zenoh.handlers.FifoChannel(MARKER_CAPACITY))
            for key in (keys.progress(host.vehicle, p) for p in senders)
        }
        """Markers only from the processes of the nodes waited for (a node run alone, by
        ``hil node NAME``, is a process named after it): a marker names its nodes. They wait in
        FIFOs that the stepping thread drains, blocking on the one it waits for."""
        self._source = {n: keys.progress(host.vehicle, process_of[n]) for n in self.remote}
        """The inbox each remote node's markers arrive in (learnt from the markers)."""
        self._blocked: str | None = None
        """The inbox the stepping thread is blocked on (``_nudge`` wakes it)."""
        self._blocked_since = 0.0
        self._nudging = threading.Lock()
        self._ended = False
        """Set under ``_nudging`` when the loop is over: no nudge may then touch the session,
        which is being closed (Zenoh refuses to close a session another thread is using)."""
        host.on_stop.append(self._nudge)

    def _take_markers(self) -> None:
        """Fold every marker waiting in the inboxes into the frontier."""
        for key, sub in self._inboxes.items():
            while (sample := sub.try_recv()) is not None:
                self._fold(key, sample)

    def _fold(self, key: str, sample: zenoh.Sample) -> None:
        extra = sample.attachment
        if key == self._own or (extra is not None and extra.to_bytes() == WAKE):
            return
        marker = parse_marker(sample.payload.to_bytes())
        if marker is None:
            log.warning("dropped a malformed progress marker on %s", sample.key_expr)
            return
        for name in marker.nodes:
            if name in self._source:
                self._source[name] = key
        self.frontier.update(marker)

    def _nudge(self) -> None:
        """Wake the stepping thread where it is blocked (a sample only this session sees)."""
        with self._nudging:
            key = self._blocked
            if key is not None and not self._ended:
                local = zenoh.Locality.SESSION_LOCAL
                self.host.session.put(key, b"", attachment=WAKE, allowed_destination=local)

    def _watchdog(self) -> None:
        """Nudge a stepping thread blocked longer than ``NUDGE_S``: it then takes the input
        FIFOs (a full one would hold back the marker it waits for) and says what it waits for."""
        while not self.host.stop.wait(NUDGE_S):
            if self._blocked is not None and time.monotonic() - self._blocked_since > NUDGE_S:
                self._nudge()

    def _wait(self, t: int) -> bool:
        """Until every other node has stepped through its last step before ``t`` (or a stop
        before ``t`` is known); False when told to stop meanwhile."""
        needs = {n: last_before(t, self.periods[n]) for n in self.remote}
        frontier = self.frontier
        host = self.host
        warned = False
        started = time.monotonic()
        while True:
            self._take_markers()
            if host.stop.is_set():
                return False
            if frontier.stop is not None and frontier.stop.t_ns < t:
                return True
            late = frontier.pending(needs)
            if not late:
                return True
            host.drain()  # a full input FIFO would hold back the markers behind it
            if not warned and time.monotonic() - started > self.step_timeout:
                log.error("%s: t = %.3f s: still waiting for %s", host.name, t / NS, late)
                warned = True
            key = self._source[late[0]]
            self._blocked_since = time.monotonic()
            self._blocked = key
            if host.stop.is_set():
                self._blocked = None
                return False
            sample = self._inboxes[key].recv()
            self._blocked = None
            self._fold(key, sample)

    def _take(self, binding: Binding, expect: dict[str, int]) -> None:
        """Until ``binding`` holds seq ``expect[topic]`` of each topic, take the inputs waiting
        in the FIFOs (the tick's one drain is the rule, since a marker follows its messages on
        the link; else poll, up to ``step_timeout``, then step with what there is)."""
        host, buffers = self.host, binding.buffers
        deadline = time.monotonic() + self.step_timeout
        while not all(buffers[t].last_seq >= seq for t, seq in expect.items()):
            if host.stop.is_set() or time.monotonic() > deadline:
                return
            time.sleep(TAKE_POLL_S)
            host.drain()

    def _marker(self, t: int, stop: Stop | None, done: bool = False) -> None:
        seqs = self.host.last_seqs()
        note = None if stop is None else StopNote(stop.node, stop.ok, stop.reason)
        announced = {topic: seqs[topic] for topic in self.announce if topic in seqs}
        self._pub.put(encode_marker(Marker(t, self.nodes, announced, note, done)))

    def run(self) -> int:
        """Step every tick this process is due at, in config order, until the run ends."""
        watchdog = threading.Thread(target=self._watchdog, name="lockstep-watchdog", daemon=True)
        watchdog.start()
        try:
            self._steps()
            self.host.final_ack()
        finally:
            with self._nudging:
                self._ended = True
        return EXIT_OK

    def _steps(self) -> None:
        host = self.host
        end_ns = host.info.get("end_ns")
        frontier = self.frontier
        k = 0
        last = -1
        while not host.stop.is_set():
            t = k * self.base
            k += 1
            if end_ns is not None and t >= end_ns:
                break
            due = [b for b in host.bindings if t % b.period_ns == 0]
            if not due:
                continue
            if not self._wait(t):
                break
            if frontier.stop is not None and frontier.stop.t_ns < t:
                break
            host.drain()  # once a tick: the steps of a tick deliver to each other in process
            for binding in due:
                expect = {t: frontier.seqs.get(t, -1) for t in self.inputs[binding.node.name]}
                self._take(binding, expect)
                host.step(binding, t)
                request = binding.node.stop_request
                if request is not None:
                    name = binding.node.name
                    frontier.add_stop(Stop(t, frontier.order[name], name, *request))
            stop = frontier.stop
            if stop is not None and stop.node in self.local and stop.t_ns == t:
                self._marker(t, stop)
            elif any(t % b.period_ns == 0 for b in self.watched):
                self._marker(t, None)
            last = t
        if not host.stop.is_set():
            own = frontier.stop if frontier.stop and frontier.stop.node in self.local else None
            self._marker(last, own, done=True)
            host.stop.wait()


def run(host: ProcessHost) -> int:
    """Serve the lockstep run: subscribe, say ready, wait for the start, step, wait for stop."""
    loop = Lockstep(host)
    host.declare_tokens()
    timeout = host.stack.config["clock"]["start_timeout"]
    while not host.stop.is_set():
        try:
            info = query_info(
                host.session, host.vehicle, until_started=True, timeout=timeout, stop=host.stop
            )
        except TimeoutError:
            log.warning("%s: the orchestrator has not started the run yet", host.name)
            continue
        if info is not None:  # None: stopped before the start
            host.info = info
        break
    return loop.run()


class MarkerInbox:
    """The progress markers as ``hil up`` hears them: every marker, in arrival order, waiting in
    a Zenoh FIFO that the watcher drains (no thread is woken per marker; a full FIFO would hold
    the transport back, never drop one)."""

    CAPACITY = 65536

    def __init__(self) -> None:
        self._sub: zenoh.Subscriber | None = None

    def declare(self, session: zenoh.Session, key: str) -> zenoh.Subscriber:
        """Subscribe to ``key`` (the processes' markers); the caller keeps the subscriber."""
        self._sub = session.declare_subscriber(key, zenoh.handlers.FifoChannel(self.CAPACITY))
        return self._sub

    def news(self) -> list[bytes]:
        """The markers that came in since the last call."""
        news: list[bytes] = []
        if self._sub is not None:
            while (sample := self._sub.try_recv()) is not None:
                news.append(sample.payload.to_bytes())
        return news


def follow(
    stack: Stack, info: dict, frontier: Frontier, inbox: MarkerInbox, watch: Watch
) -> tuple[int, str, float]:
    """``hil up``'s side of a lockstep run (started: ``info["started"]``): fold the markers into
    ``frontier`` until every process is done (the end of the run or a stop request), a node
    dies, the run is interrupted or nobody progresses any more; (exit code, reason, run time)."""
    periods = {name: node.period_ns for name, node in stack.nodes.items()}
    step_timeout = stack.config["clock"]["step_timeout"]
    watched = watched_nodes(stack)
    last_news = time.monotonic()
    while True:
        time.sleep(WATCH_PERIOD_S)
        for data in inbox.news():
            last_news = time.monotonic()
            marker = parse_marker(data)
            if marker is None:
                log.warning("dropped a malformed progress marker: %r", data[:80])
            else:
                frontier.update(marker)
        t = max(0, min(frontier.through[n] for n in watched)) / NS if watched else 0.0
        watch.set_time(t)
        if frontier.done >= set(stack.nodes):
            stop = frontier.stop
            if stop is not None:
                code = EXIT_OK if stop.ok else EXIT_MISSION_FAILED
                return code, stop.reason, stop.t_ns / NS
            end = info.get("end_ns", 0)
            return EXIT_OK, f"duration {end / NS:g} s reached", end / NS
        ended = watch.verdict(t)
        if ended is not None:
            return ended
        if time.monotonic() - last_news > step_timeout:
            waiting = {
                n: frontier.through[n] - frontier.through[n] % periods[n] + periods[n]
                for n in stack.nodes
                if n not in frontier.done and (n in watched or watched <= frontier.done)
            }
            due = min(waiting.values(), default=0)
            late = sorted(n for n, next_t in waiting.items() if next_t == due)
            frontier.stalled = late
            return (
                EXIT_RUNTIME,
                f"t = {due / NS:g} s: no step from {late} within {step_timeout:g} s",
                t,
            )
