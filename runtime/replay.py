"""``hil replay``: put a recorded run back onto Zenoh, with its original spacing scaled by a rate.

Every message goes out on its own key with the payload bytes, stamp and seq it was recorded
with (the transport attachment; its origin is the stamp, as the file keeps no origin), so a
subscriber cannot tell it from the original publisher.
Topics that a live node publishes are left out: at start the replay looks for the liveliness
tokens ``hil/<vehicle>/@node/<name>`` and drops the outputs of those nodes (per the recorded
graph), plus any ``--exclude``.

Re-driving a node under test: a freshly started ``hil node NAME`` asks ``@clock/info`` for its
clock. Unless told not to, the replay serves one: real time, warp = the replay rate, and the
recorded ``epoch_ns`` (shifted by ``--start``), so the live node steps at the recorded times and
stamps what it publishes as the original did. The replay waits for the nodes it was told to
wait for, starts the clock, and publishes each message ``lead`` wall seconds before the live
clock reaches its stamp. A node takes, at time t, the latest input stamped strictly before t
(runtime/binding.py), whatever the arrival order, so publishing ahead makes the inputs of
every step the recorded ones, and a node with no hidden randomness reproduces its recorded
outputs. At the end the replay publishes ``@clock/stop``.
"""

from __future__ import annotations

import json
import logging
import struct
import sys
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import zenoh
from mcap.exceptions import McapError
from mcap.reader import NonSeekingReader

from runtime import acl, keys, transport
from runtime.codec import attachment
from runtime.config import set_dotted
from runtime.errors import HilError
from runtime.mcap_log import run_files
from runtime.node import NS

log = logging.getLogger("hil.replay")

START_MARGIN_S = 1.0
"""Wall time between starting the served clock and its t = 0, so every live node starts at 0."""


@dataclass
class ReplayOptions:
    """What ``hil replay`` was asked to do (times in seconds of run time, rate a factor)."""

    rate: float = 1.0
    topics: list[str] | None = None
    exclude: list[str] = field(default_factory=list)
    start: float | None = None
    end: float | None = None
    loop: bool = False
    connect: list[str] | None = None
    listen: list[str] | None = None
    serve_clock: bool = True
    wait_for: list[str] = field(default_factory=list)
    discover: float = 1.0
    lead: float = 0.5
    foxglove: int | None = None
    progress: bool = True
    sets: dict[str, Any] = field(default_factory=dict)
    """Dotted-key overrides of the recorded stack (``zenoh.identity=NAME``, secrets' paths)."""


@dataclass(frozen=True)
class Logged:
    """One recorded message: topic, type, payload bytes, stamp [ns] and seq."""

    topic: str
    type: str
    data: bytes
    stamp_ns: int
    seq: int


@dataclass
class Recorded:
    """The part of a run file that a replay needs."""

    metadata: dict[str, dict[str, str]]
    schemas: dict[str, tuple[str, bytes]]
    messages: list[Logged]

    @property
    def vehicle(self) -> str:
        return self.metadata.get("run", {}).get("vehicle", "sirene")

    @property
    def epoch_ns(self) -> int:
        return int(self.metadata.get("run", {}).get("epoch_ns", "0"))

    @property
    def graph(self) -> dict:
        return json.loads(self.metadata.get("graph", {}).get("json", "{}"))

    @property
    def config(self) -> dict:
        return json.loads(self.metadata.get("config", {}).get("yaml", "{}"))


def load(path: Path, topics: list[str] | None, start: float | None, end: float | None) -> Recorded:
    """The messages of ``topics`` (all: None) stamped in [start, end) of run time, stamp order.

    A file cut short gives what it holds; a folder or a glob gives every file of a split run.
    Everything is held in memory (a 900 s run of the AUV stack is about 320,000 messages,
    some 100 MB).
    """
    metadata: dict[str, dict[str, str]] = {}
    schemas: dict[str, tuple[str, bytes]] = {}
    messages: list[Logged] = []
    files = run_files(path)
    with open(files[0], "rb") as stream:
        reader = NonSeekingReader(stream)
        try:
            for record in reader.iter_metadata():
                metadata[record.name] = dict(record.metadata)
        except (McapError, EOFError, ValueError, struct.error):
            pass
    epoch = int(metadata.get("run", {}).get("epoch_ns", "0"))
    lo = epoch + round(start * NS) if start is not None else None
    hi = epoch + round(end * NS) if end is not None else None
    for one in files:
        with open(one, "rb") as stream:
            reader = NonSeekingReader(stream)
            try:
                for schema, channel, message in reader.iter_messages(
                    topics=topics, log_time_order=False
                ):
                    t = message.publish_time
                    if (lo is not None and t < lo) or (hi is not None and t >= hi):
                        continue
                    name = schema.name if schema is not None else ""
                    if schema is not None:
                        schemas[channel.topic] = (name, schema.data)
                    messages.append(Logged(channel.topic, name, message.data, t, message.sequence))
            except (McapError, EOFError, ValueError, struct.error) as error:
                log.warning("%s: read what was there (%s)", one, error)
    messages.sort(key=lambda m: m.stamp_ns)
    return Recorded(metadata, schemas, messages)


def live_outputs(live: set[str], graph: dict) -> dict[str, str]:
    """Topic -> live node, for every output (and stats topic) of a node that is running."""
    out = {}
    for name in sorted(live):
        node = graph.get(name)
        if node is None:
            continue
        for topic in node.get("outputs", {}):
            out[topic] = name
        out[keys.stats(name)] = name
    return out


class ClockServer:
    """Answers ``@clock/info`` like the orchestrator does, in real time with a given warp."""

    def __init__(self, session: zenoh.Session, vehicle: str, epoch_ns: int, warp: float) -> None:
        self.vehicle = vehicle
        self.info: dict[str, Any] = {
            "mode": "realtime",
            "warp": warp,
            "epoch_ns": epoch_ns,
            "epoch_wall_ns": 0,
            "started": False,
            "base_period_ns": 0,
        }
        self._queryable = session.declare_queryable(keys.clock(vehicle, "info"), self._on_info)
        self._stop = transport.reliable_publisher(session, keys.clock(vehicle, "stop"))

    def _on_info(self, query: zenoh.Query) -> None:
        query.reply(keys.clock(self.vehicle, "info"), json.dumps(self.info))

    def start(self, epoch_wall_ns: int) -> None:
        """The clock's t = 0 is at wall time ``epoch_wall_ns``."""
        self.info.update(epoch_wall_ns=epoch_wall_ns, started=True)

    def stop(self) -> None:
        """Tell every node on this clock to stop."""
        self._stop.put(b"{}")


class Replay:
    """One replay of one file onto one Zenoh session."""

    def __init__(self, recorded: Recorded, options: ReplayOptions, session: zenoh.Session) -> None:
        self.recorded = recorded
        self.options = options
        self.session = session
        self.vehicle = recorded.vehicle
        self.live: set[str] = set()
        self._live_lock = threading.Lock()
        self._tokens = session.liveliness().declare_subscriber(
            keys.node_tokens(self.vehicle), self._on_token, history=True
        )
        self.published = 0
        self.skipped: dict[str, str] = {}
        self.interrupted = threading.Event()
        self._publishers: dict[str, zenoh.Publisher] = {}

    def _on_token(self, sample: zenoh.Sample) -> None:
        name = keys.node_of_token(str(sample.key_expr))
        with self._live_lock:
            if sample.kind == zenoh.SampleKind.PUT:
                self.live.add(name)
            else:
                self.live.discard(name)

    def discover(self) -> set[str]:
        """Wait for ``wait_for`` (or ``discover`` seconds) and return the live node names."""
        opts = self.options
        timeout = float(self.recorded.config.get("clock", {}).get("start_timeout", 30.0))
        deadline = time.monotonic() + (timeout if opts.wait_for else opts.discover)
        while time.monotonic() < deadline and not self.interrupted.is_set():
            with self._live_lock:
                if opts.wait_for and set(opts.wait_for) <= self.live:
                    break
            time.sleep(0.02)
        with self._live_lock:
            live = set(self.live)
        missing = sorted(set(opts.wait_for) - live)
        if missing:
            raise HilError(
                f"hil replay: node(s) {', '.join(missing)} did not appear within {timeout:g} s "
                f"(clock.start_timeout): start them against this router, or leave out --wait-for"
            )
        return live

    def plan(self, live: set[str]) -> list[Logged]:
        """The messages to publish: those of topics no live node publishes, nor excluded."""
        owned = live_outputs(live, self.recorded.graph)
        for topic, node in owned.items():
            self.skipped[topic] = f"published live by {node}"
        for topic in self.options.exclude:
            self.skipped[topic] = "--exclude"
        return [m for m in self.recorded.messages if m.topic not in self.skipped]

    def _publisher(self, topic: str) -> zenoh.Publisher:
        pub = self._publishers.get(topic)
        if pub is None:
            pub = transport.reliable_publisher(self.session, keys.data(self.vehicle, topic))
            self._publishers[topic] = pub
        return pub

    def play(self, messages: list[Logged], epoch_ns: int, wall0_ns: int) -> None:
        """Publish ``messages``: the one stamped s at wall ``wall0 + (s - epoch) / rate - lead``
        (rate 0: at once)."""
        rate = self.options.rate
        lead = round(self.options.lead * NS)
        total = (messages[-1].stamp_ns - epoch_ns) / NS if messages else 0.0
        shown = 0.0
        for m in messages:
            if self.interrupted.is_set():
                return
            if rate > 0:
                due = wall0_ns + (m.stamp_ns - epoch_ns) / rate - lead
                delay = (due - time.time_ns()) / NS
                if delay > 0 and self.interrupted.wait(delay):
                    return
            # the file keeps no origin (data age): the stamp stands in, as for a fresh sample
            extra = attachment(m.stamp_ns, m.seq, m.stamp_ns)
            self._publisher(m.topic).put(m.data, attachment=extra)
            self.published += 1
            if self.options.progress and time.monotonic() - shown > 0.25:
                shown = time.monotonic()
                t = (m.stamp_ns - epoch_ns) / NS
                print(
                    f"\rreplay t = {t:8.2f} / {total:.2f} s, {self.published} messages",
                    end="",
                    file=sys.stderr,
                    flush=True,
                )


def forbidden_topics(recorded: Recorded, zsec: dict, messages: list[Logged]) -> list[str]:
    """Topics of ``messages`` that the secured stack's policy (runtime/acl.py, from the recorded
    graph) does not let the replay's identity put; none when sessions do not log in."""
    if not zsec.get("credentials"):
        return []
    written = zsec.get("router", {}).get("access_control")
    rules = written or acl.graph_policy(recorded.vehicle, recorded.graph)
    allowed = acl.allowed_puts(rules, zsec["identity"])
    topics = sorted({m.topic for m in messages})
    return [t for t in topics if not acl.may_put(allowed, keys.data(recorded.vehicle, t))]


def run(path: Path, options: ReplayOptions) -> int:
    """Entry point of ``hil replay``; returns the exit code."""
    recorded = load(Path(path), options.topics, options.start, options.end)
    if not recorded.messages:
        print(f"hil replay: {path}: no messages to replay", file=sys.stderr)
        return 1
    zsec = dict(recorded.config.get("zenoh") or {"listen": ["tcp/127.0.0.1:7447"]})
    zsec.pop("identity", None)  # the recorder's: a replay logs in as the operator or as told
    for dotted, value in options.sets.items():
        set_dotted({"zenoh": zsec}, dotted, value)
    if options.listen:
        zsec["listen"] = options.listen
    if options.connect:
        zsec = transport.as_tool(zsec)
    session = transport.client(zsec, options.connect) if options.connect else transport.router(zsec)
    with session:
        bridge = None
        if options.foxglove is not None:
            from runtime.foxglove_bridge import FoxgloveBridge

            bridge = FoxgloveBridge(recorded.schemas, port=options.foxglove)
            bridge.attach(session, recorded.vehicle)
        replay = Replay(recorded, options, session)
        epoch = recorded.epoch_ns + round((options.start or 0.0) * NS)
        clock = (
            ClockServer(session, recorded.vehicle, epoch, options.rate)
            if options.serve_clock and options.rate > 0
            else None
        )
        try:
            live = replay.discover()
            messages = replay.plan(live)
            refused = forbidden_topics(recorded, zsec, messages) if options.connect else []
            if refused:
                print(
                    f"hil replay: {zsec['identity']} may not put {', '.join(refused)} into "
                    "this stack (each topic has one owner): log in as its owner with "
                    "--set zenoh.identity=NAME, or leave it out with --exclude",
                    file=sys.stderr,
                )
                return 2
            for topic, why in sorted(replay.skipped.items()):
                log.info("not replaying %s: %s", topic, why)
            if live and options.loop:
                raise ValueError("hil replay: --loop with live nodes would run their clock back")
            wall0 = time.time_ns() + round(START_MARGIN_S * NS)
            if clock is not None:
                clock.start(wall0)
            while True:
                replay.play(messages, epoch, wall0)
                if not options.loop or replay.interrupted.is_set():
                    break
                wall0 = time.time_ns() + round(options.lead * NS)
            if options.rate > 0 and messages and not replay.interrupted.is_set():
                end = wall0 + (messages[-1].stamp_ns - epoch) / options.rate
                replay.interrupted.wait(max(0.0, (end - time.time_ns()) / NS))
        except KeyboardInterrupt:
            replay.interrupted.set()
        finally:
            if clock is not None:
                clock.stop()
            if options.progress:
                print(file=sys.stderr)
            time.sleep(0.2)
            if bridge is not None:
                bridge.close()
    print(f"replayed {replay.published} messages from {path}")
    return 130 if replay.interrupted.is_set() else 0
