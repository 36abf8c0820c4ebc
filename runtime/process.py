"""One node in its own process, on Zenoh: the lockstep and real-time loops.

Lockstep: the orchestrator publishes a tick ``{k, t, expect}``; a node that is due waits until it
holds every input message published before the tick (``expect`` gives the last seq per topic),
steps, publishes and acknowledges with the seq of what it published. Real time: the node steps
on absolute deadlines ``epoch + k * period / warp`` (drift-free), measures its lateness and
counts overruns. Both publish ``stats/<node>`` once per ``clock.stats_period`` of run time.
"""

from __future__ import annotations

import json
import logging
import queue
import signal
import threading
import time
from typing import Any

import zenoh

from runtime import keys, transport
from runtime.binding import Binding, Outgoing
from runtime.codec import Registry, attachment, parse_attachment
from runtime.config import Stack
from runtime.executors import EXIT_OK, EXIT_RUNTIME
from runtime.node import NS

log = logging.getLogger("hil.node")

INFO_POLL_S = 0.05


def query_info(session: zenoh.Session, vehicle: str, until_started: bool, timeout: float) -> dict:
    """Ask the orchestrator for the clock (mode, epoch, warp); wait until it answers."""
    deadline = time.monotonic() + timeout
    key = keys.clock(vehicle, "info")
    while time.monotonic() < deadline:
        for reply in session.get(key, timeout=1.0):
            if reply.ok is not None:
                info = json.loads(reply.ok.payload.to_bytes())
                if info.get("started") or not until_started:
                    return info
        time.sleep(INFO_POLL_S)
    raise TimeoutError(f"no clock from the orchestrator on {key} within {timeout:g} s")


class NodeProcess:
    """A node bound to a Zenoh session: inputs by callback, outputs by BLOCK publishers."""

    def __init__(self, stack: Stack, name: str, session: zenoh.Session, info: dict) -> None:
        self.stack = stack
        self.vehicle = stack.vehicle
        self.session = session
        self.info = info
        self.registry = Registry(stack.schema_dirs())
        node = stack.build(name)
        self.binding = Binding(node, self.registry, int(info["epoch_ns"]), info["mode"])
        self.stop = threading.Event()
        self.stats_period_ns = round(stack.config["clock"]["stats_period"] * NS)
        self._subscribers = [
            session.declare_subscriber(keys.data(self.vehicle, topic), self._on_data(topic))
            for topic in node.inputs
        ]
        self._publishers = {
            topic: transport.reliable_publisher(session, keys.data(self.vehicle, topic))
            for topic in [*node.outputs, self.binding.stats_topic]
        }
        self._ack = transport.reliable_publisher(session, keys.ack(self.vehicle, name))
        self._ticks: queue.SimpleQueue = queue.SimpleQueue()
        self._control = [
            session.declare_subscriber(keys.tick(self.vehicle, name), self._on_tick),
            session.declare_subscriber(keys.clock(self.vehicle, "stop"), self._on_stop),
        ]
        self._request = transport.reliable_publisher(session, keys.stop_request(self.vehicle, name))
        self._token = session.liveliness().declare_token(keys.node_token(self.vehicle, name))

    def _on_data(self, topic: str):
        receive = self.binding.receive

        def callback(sample: zenoh.Sample) -> None:
            extra = sample.attachment
            header = parse_attachment(extra.to_bytes() if extra is not None else None)
            receive(topic, sample.payload.to_bytes(), header[2] if header else None)

        return callback

    def _on_tick(self, sample: zenoh.Sample) -> None:
        self._ticks.put(sample.payload.to_bytes())

    def _on_stop(self, sample: zenoh.Sample) -> None:
        self.stop.set()
        self._ticks.put(None)

    def _publish(self, outputs: list[Outgoing], t_abs: int) -> None:
        origin = self.binding.origin
        for topic, data, seq in outputs:
            self._publishers[topic].put(data, attachment=attachment(t_abs, seq, origin))

    def _step(self, t_rel: int, lateness: float = 0.0) -> None:
        out = self.binding.step(t_rel, lateness)
        if self.binding.stats_due(t_rel, self.stats_period_ns):
            out.append(self.binding.stats(t_rel, self.stats_period_ns / NS))
        self._publish(out, self.binding.epoch_ns + t_rel)

    def _final_ack(self) -> None:
        """Publish the last window's statistics, then tell the orchestrator what was sent."""
        final = self.binding.final_stats(self.stats_period_ns)
        if final is not None:
            self._publish([final], self.binding.epoch_ns + self.binding.last_step_ns)
        self._ack.put(json.dumps({"final": True, "seqs": self.binding.last_seqs()}))

    def run_lockstep(self) -> int:
        """Serve ticks until the orchestrator says stop."""
        timeout = self.stack.config["clock"]["step_timeout"]
        binding = self.binding
        node = binding.node
        while not self.stop.is_set():
            data = self._ticks.get()
            if data is None:
                break
            tick = json.loads(data)
            t_rel = tick["t"]
            if not binding.is_due(t_rel):
                continue
            late = binding.wait_for(tick["expect"], timeout)
            if late:
                log.error(
                    "%s: tick %d: inputs %s never arrived within %g s",
                    node.name,
                    tick["k"],
                    late,
                    timeout,
                )
                return EXIT_RUNTIME
            self._step(t_rel)
            ack: dict[str, Any] = {"k": tick["k"], "seqs": binding.last_seqs()}
            if node.stop_request:
                ack["stop"] = list(node.stop_request)
                node.stop_request = None
            self._ack.put(json.dumps(ack))
        self._final_ack()
        return EXIT_OK

    def run_realtime(self) -> int:
        """Step on absolute deadlines until told to stop."""
        binding = self.binding
        node = binding.node
        warp = float(self.info["warp"])
        epoch_wall = int(self.info["epoch_wall_ns"])
        period = binding.period_ns
        wall_period = period / warp
        now = time.time_ns()
        k = max(0, -(-(now - epoch_wall) * warp // period)) if now > epoch_wall else 0
        while not self.stop.is_set():
            deadline = epoch_wall + k * wall_period
            delay = (deadline - time.time_ns()) / NS
            if delay > 0 and self.stop.wait(delay):
                break
            lateness = (time.time_ns() - deadline) / NS
            self._step(int(k * period), lateness)
            if node.stop_request:
                ok, reason = node.stop_request
                node.stop_request = None
                self._request.put(json.dumps({"node": node.name, "ok": ok, "reason": reason}))
            k += 1
            behind = (time.time_ns() - (epoch_wall + k * wall_period)) / wall_period
            if behind >= 1:
                skipped = int(behind)
                binding.overruns += skipped
                k += skipped
        self._final_ack()
        return EXIT_OK

    def close(self) -> None:
        self.binding.node.close()


def run_node(stack: Stack, name: str, connect: list[str] | None = None) -> int:
    """Entry point of ``hil node NAME``: connect, wait for the clock, serve until stopped."""
    if name not in stack.nodes:
        raise SystemExit(
            f"hil node: no node {name!r} in {stack.name} (have: {sorted(stack.nodes)})"
        )
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    stopping = threading.Event()
    with transport.client(stack.config["zenoh"], connect) as session:
        timeout = stack.config["clock"]["start_timeout"]
        info = query_info(session, stack.vehicle, until_started=False, timeout=timeout)
        proc = NodeProcess(stack, name, session, info)

        def on_term(signum: int, frame: Any) -> None:
            stopping.set()
            proc.stop.set()
            proc._ticks.put(None)

        signal.signal(signal.SIGTERM, on_term)
        try:
            if info["mode"] == "lockstep":
                return proc.run_lockstep()
            info = query_info(session, stack.vehicle, until_started=True, timeout=timeout)
            proc.info = info
            proc.binding.epoch_ns = int(info["epoch_ns"])
            return proc.run_realtime()
        finally:
            proc.close()
