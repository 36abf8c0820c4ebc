"""One process of a stack on Zenoh: the nodes of one ``processes:`` group, bound to a session.

A process hosts one node (``hil node NAME``) or a group (``hil node --process NAME``). Its nodes
exchange messages in process, in the order ``hil sim`` steps them; every message they publish
also goes on Zenoh (BLOCK publishers), for the recorder, ``hil echo``, Foxglove and the other
processes. Each node holds its own liveliness token, so health still names nodes, and a killed
process takes every token it held with it. The clock loops live in ``runtime/executors/``:
``lockstep`` (data-driven: a node steps when it holds what the step needs) and ``realtime``
(absolute deadlines). Both publish ``stats/<node>`` once per ``clock.stats_period`` of run time.
Which of them drives the host is chosen in runtime/executors/dispatch.py (``run_process``), so
this module and the executors it serves do not import each other.
"""

from __future__ import annotations

import json
import logging
import threading
import time
from collections.abc import Callable
from typing import Any

import zenoh

from runtime import keys, transport
from runtime.binding import Binding, Local, deliver
from runtime.codec import (
    ATTACHMENT_SIZE,
    Registry,
    attachment,
    parse_attachment,
    unpack_attachment,
)
from runtime.config import Stack
from runtime.errors import NoClock
from runtime.node import NS

log = logging.getLogger("hil.node")

INFO_POLL_S = 0.05

INBOX_CAPACITY = 65536
"""Messages an input's FIFO holds before the transport waits for the process to take them (the
stepping thread takes them before its steps, and in lockstep whenever it wakes while waiting):
at 50 Hz, over 20 minutes of a stalled process."""


def query_info(
    session: zenoh.Session,
    vehicle: str,
    until_started: bool,
    timeout: float,
    stop: threading.Event | None = None,
) -> dict | None:
    """Ask the orchestrator for the clock (mode, epoch, warp); wait until it answers (NoClock
    after ``timeout`` [s]) or ``stop`` is set (None: told to stop before the start, as the
    orchestrator does when the start failed)."""
    deadline = time.monotonic() + timeout
    key = keys.clock(vehicle, "info")
    while time.monotonic() < deadline:
        if stop is not None and stop.is_set():
            return None
        for reply in session.get(key, timeout=1.0):
            if reply.ok is not None:
                info = json.loads(reply.ok.payload.to_bytes())
                if info.get("started") or not until_started:
                    return info
        time.sleep(INFO_POLL_S)
    raise NoClock(
        f"no clock from the orchestrator on {key} within {timeout:g} s: it is not running for "
        f"vehicle {vehicle} on this router, or it gave up before the start"
    )


def wire_reader(topic: str, readers: list[Binding]) -> Callable[[zenoh.Sample], None]:
    """What takes a sample of ``topic`` from its FIFO: the origin from the attachment, the
    payload checked and kept by each of ``readers`` (``Binding.receiver``: every reader counts
    a reject, as in a process of its own, and decodes only what its steps read)."""
    receivers = [reader.receiver(topic) for reader in readers]
    if len(receivers) == 1:
        (receive,) = receivers

        def one(sample: zenoh.Sample) -> None:
            extra = sample.attachment
            origin = None
            if extra is not None:  # parse_attachment in line: this runs for every message
                extra = extra.to_bytes()
                if len(extra) == ATTACHMENT_SIZE:
                    origin = unpack_attachment(extra)[2]
            receive(sample.payload.to_bytes(), origin)

        return one

    def many(sample: zenoh.Sample) -> None:
        extra = sample.attachment
        header = parse_attachment(extra.to_bytes() if extra is not None else None)
        data, origin = sample.payload.to_bytes(), header[2] if header else None
        for receive in receivers:
            receive(data, origin)

    return many


class ProcessHost:
    """The nodes of one process on a Zenoh session: inputs from other processes in FIFOs,
    inputs from this process in process, every output on a BLOCK publisher. A foreign message on
    a topic published here (a tool, garbage) still reaches the readers here, checked and counted
    as it would be in a process of their own."""

    def __init__(
        self, stack: Stack, name: str, nodes: list[str], session: zenoh.Session, info: dict
    ) -> None:
        self.stack = stack
        self.name = name
        self.vehicle = stack.vehicle
        self.session = session
        self.info = info
        self.registry = Registry(stack.schema_dirs())
        epoch = int(info["epoch_ns"])
        self.bindings = [
            Binding(stack.build(n), self.registry, epoch, info["mode"]) for n in stack.nodes
            if n in nodes
        ]  # fmt: skip
        self.stop = threading.Event()
        self.stats_period_ns = round(stack.config["clock"]["stats_period"] * NS)
        self.local_readers: dict[str, list[Binding]] = {}
        local_outputs = {t for b in self.bindings for t in b.node.outputs}
        remote_inputs: dict[str, list[Binding]] = {}
        for binding in self.bindings:
            for topic in binding.buffers:
                side = self.local_readers if topic in local_outputs else remote_inputs
                side.setdefault(topic, []).append(binding)
        self.remote_inputs = remote_inputs
        for binding in self.bindings:
            binding.wire_only = frozenset(set(binding.node.outputs) - set(self.local_readers))
        self._inboxes: list[tuple[zenoh.Subscriber, Callable[[zenoh.Sample], None]]] = []
        """Each input's FIFO and what takes a message from it (see ``drain``)."""
        inputs = [(topic, rs, zenoh.Locality.ANY) for topic, rs in remote_inputs.items()]
        inputs += [  # what another session puts on a topic published here
            (topic, rs, zenoh.Locality.REMOTE) for topic, rs in self.local_readers.items()
        ]
        for topic, readers, origin in inputs:
            key, take = keys.data(self.vehicle, topic), wire_reader(topic, readers)
            fifo = zenoh.handlers.FifoChannel(INBOX_CAPACITY)
            sub = session.declare_subscriber(key, fifo, allowed_origin=origin)
            self._inboxes.append((sub, take))
        self._publishers = {
            topic: transport.reliable_publisher(session, keys.data(self.vehicle, topic))
            for b in self.bindings
            for topic in [*b.node.outputs, b.stats_topic]
        }
        self._ack = transport.reliable_publisher(session, keys.ack(self.vehicle, name))
        self._control = [
            session.declare_subscriber(keys.clock(self.vehicle, "stop"), self._on_stop),
        ]
        self._request = transport.reliable_publisher(session, keys.stop_request(self.vehicle, name))
        self.on_stop: list[Any] = []
        """Callables run when the orchestrator says stop (executors hook their wake-ups here)."""
        self._tokens: list[zenoh.LivelinessToken] = []

    def declare_tokens(self) -> None:
        """Say every node of this process is ready (after the executor has subscribed)."""
        liveliness = self.session.liveliness()
        self._tokens = [
            liveliness.declare_token(keys.node_token(self.vehicle, b.node.name))
            for b in self.bindings
        ]

    def drain(self) -> None:
        """Take every input message waiting in the FIFOs into the readers' buffers, in this
        thread (no thread is woken per message, none competes with a step for the interpreter)."""
        for sub, take in self._inboxes:
            while (sample := sub.try_recv()) is not None:
                take(sample)

    def _on_stop(self, sample: zenoh.Sample) -> None:
        self.halt()

    def halt(self) -> None:
        """Stop every loop of this process (orchestrator's stop, SIGTERM)."""
        self.stop.set()
        for hook in self.on_stop:
            hook()

    def step(self, binding: Binding, t_rel: int, lateness: float = 0.0) -> None:
        """Step one node at ``t_rel``: deliver its outputs in process, then publish them all."""
        out = binding.step_local(t_rel, lateness)
        if binding.stats_due(t_rel, self.stats_period_ns):
            out.append(binding.stats_local(t_rel, self.stats_period_ns / NS))
        self.publish(binding, out, binding.epoch_ns + t_rel)

    def publish(self, binding: Binding, outputs: list[Local], t_abs: int) -> None:
        """Each output to its readers in this process (never decoded) and onto Zenoh."""
        origin = binding.origin
        sinks = (self._put,)
        for topic, message, seq in outputs:
            deliver(topic, message, seq, t_abs, origin, self.local_readers.get(topic, ()), sinks)

    def _put(self, topic: str, data: bytes, seq: int, t_abs: int, origin: int) -> None:
        self._publishers[topic].put(data, attachment=attachment(t_abs, seq, origin))

    def request_stop(self, node: str, ok: bool, reason: str) -> None:
        """Real time: ask the orchestrator to end the run."""
        self._request.put(json.dumps({"node": node, "ok": ok, "reason": reason}))

    def last_seqs(self) -> dict[str, int]:
        """Seq of the last message published per output topic of every node here."""
        seqs: dict[str, int] = {}
        for binding in self.bindings:
            seqs.update(binding.last_seqs())
        return seqs

    def final_ack(self) -> None:
        """Publish the last window's statistics, then tell the orchestrator what was sent."""
        for binding in self.bindings:
            final = binding.final_stats(self.stats_period_ns)
            if final is not None:
                self.publish(binding, [final], binding.epoch_ns + binding.last_step_ns)
        self._ack.put(json.dumps({"final": True, "seqs": self.last_seqs()}))

    def close(self) -> None:
        for binding in self.bindings:
            binding.node.close()
