"""``hil up``: start one process per node (and the recorder), own the clock, watch health.

The orchestrator opens the router-mode Zenoh session that every process connects to, answers
the ``@clock/info`` query (mode, epoch, warp), waits for every node's liveliness token, then
either drives lockstep ticks or lets real-time nodes run on their deadlines. It stops cleanly
on Ctrl-C, on ``--duration``, when a node asks to end the run, or when a node dies.
"""

from __future__ import annotations

import json
import logging
import os
import queue
import subprocess
import sys
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import zenoh

from runtime import keys, transport
from runtime.config import ConfigError, Stack, parse_clock
from runtime.executors import (
    EXIT_INTERRUPTED,
    EXIT_MISSION_FAILED,
    EXIT_OK,
    EXIT_RUNTIME,
    RunResult,
)
from runtime.node import NS
from runtime.recorder import RECORDER
from runtime.status import StatusBoard

log = logging.getLogger("hil.up")

START_MARGIN_S = 0.3
"""Real time: the epoch is set this far after every node is ready, so all start at t = 0."""


@dataclass
class Child:
    """A process the orchestrator started, and where its output goes."""

    name: str
    popen: subprocess.Popen
    log_path: Path

    def tail(self, lines: int = 15) -> str:
        try:
            text = self.log_path.read_text(errors="replace").splitlines()
        except OSError:
            return ""
        return "\n".join(text[-lines:])


@dataclass
class UpOptions:
    """What ``hil up`` was asked to do."""

    clock: str = "lockstep"
    duration: float | None = None
    record: Path | None = None
    only: list[str] | None = None
    connect: list[str] | None = None
    epoch_ns: int | None = None
    status_period: float = 1.0
    log_dir: Path | None = None
    extra_env: dict[str, str] = field(default_factory=dict)
    session_hooks: list[Callable[[zenoh.Session, str], Any]] = field(default_factory=list)
    """Called with the orchestrator's session and the vehicle id before any node starts (the
    Foxglove bridge attaches here); whatever each returns is ``close()``d after the run."""


class Orchestrator:
    """Runs one stack as separate processes over Zenoh."""

    def __init__(self, stack: Stack, options: UpOptions) -> None:
        self.stack = stack
        self.options = options
        self.vehicle = stack.vehicle
        self.mode, self.warp = parse_clock(options.clock)
        self.satellite = bool(options.connect)
        self.local = options.only or list(stack.nodes)
        unknown = sorted(set(self.local) - set(stack.nodes))
        if unknown:
            raise ConfigError(
                f"--only: no node(s) {unknown} in {stack.name} (have {sorted(stack.nodes)})"
            )
        self.expected = set(self.local) if self.satellite else set(stack.nodes)
        self.record = None if self.satellite else options.record
        if self.record is not None:
            self.expected.add(RECORDER)
        self.alive: set[str] = set()
        self.deaths: list[tuple[str, float]] = []
        self.children: dict[str, Child] = {}
        self.acks: queue.SimpleQueue = queue.SimpleQueue()
        self.requests: queue.SimpleQueue = queue.SimpleQueue()
        self.interrupted = threading.Event()
        self.status = StatusBoard(list(stack.nodes), period=options.status_period)
        epoch = options.epoch_ns
        if epoch is None:
            epoch = stack.config["clock"].get("epoch_ns", time.time_ns())
        self.info = {
            "mode": self.mode,
            "warp": self.warp,
            "epoch_ns": int(epoch),
            "epoch_wall_ns": int(epoch),
            "started": self.mode == "lockstep",
            "base_period_ns": stack.base_period_ns(),
        }
        self.log_dir = options.log_dir or Path(
            str(self.record or Path(stack.config["record"]["dir"]) / f"{stack.name}-{os.getpid()}")
            + ".logs"
        )

    # --- Zenoh callbacks (transport threads) ---
    def _on_token(self, sample: zenoh.Sample) -> None:
        name = keys.node_of_token(str(sample.key_expr))
        if sample.kind == zenoh.SampleKind.PUT:
            self.alive.add(name)
            self.status.set_state(name, "alive")
        else:
            self.alive.discard(name)
            self.deaths.append((name, time.monotonic()))
            self.status.set_state(name, "DEAD")

    def _on_ack(self, sample: zenoh.Sample) -> None:
        self.acks.put((keys.node_of_token(str(sample.key_expr)), sample.payload.to_bytes()))

    def _on_request(self, sample: zenoh.Sample) -> None:
        self.requests.put(json.loads(sample.payload.to_bytes()))

    def _on_info(self, query: zenoh.Query) -> None:
        query.reply(keys.clock(self.vehicle, "info"), json.dumps(self.info))

    def _on_stats(self, sample: zenoh.Sample) -> None:
        try:
            self.status.update(json.loads(sample.payload.to_bytes()))
        except (ValueError, KeyError, TypeError):
            pass

    # --- processes ---
    def _spawn(self, name: str, argv: list[str]) -> None:
        self.log_dir.mkdir(parents=True, exist_ok=True)
        log_path = self.log_dir / f"{name}.log"
        env = dict(os.environ, PYTHONUNBUFFERED="1", **self.options.extra_env)
        with open(log_path, "wb") as out:
            popen = subprocess.Popen(
                [sys.executable, "-m", "runtime.cli", *argv],
                stdout=out,
                stderr=subprocess.STDOUT,
                stdin=subprocess.DEVNULL,
                env=env,
                start_new_session=True,
            )
        self.children[name] = Child(name, popen, log_path)

    def _spawn_all(self, stack_file: Path, connect: list[str]) -> None:
        ep = ["--connect", ",".join(connect)]
        if self.record is not None:
            self._spawn(RECORDER, ["record", str(stack_file), "--out", str(self.record), *ep])
        for name in self.local:
            self._spawn(name, ["node", name, "--config", str(stack_file), *ep])

    def _exited(self) -> list[Child]:
        return [c for c in self.children.values() if c.popen.poll() is not None]

    def _check_health(self) -> str | None:
        """A reason to abort, or None when every expected process is alive."""
        for child in self._exited():
            return f"{child.name} exited with code {child.popen.returncode}"
        if self.deaths:
            name, _ = self.deaths[0]
            return f"{name} lost (liveliness token gone)"
        return None

    def _wait_ready(self) -> str | None:
        deadline = time.monotonic() + self.stack.config["clock"]["start_timeout"]
        while time.monotonic() < deadline and not self.interrupted.is_set():
            if self.expected <= self.alive:
                return None
            exited = self._exited()
            if exited:
                child = exited[0]
                return f"{child.name} exited with code {child.popen.returncode} before it was ready"
            time.sleep(0.02)
        missing = sorted(self.expected - self.alive)
        return (
            "interrupted" if self.interrupted.is_set() else f"not ready within timeout: {missing}"
        )

    # --- clocks ---
    def _lockstep(self, session: zenoh.Session) -> tuple[int, str, float]:
        stack = self.stack
        periods = {name: node.period_ns for name, node in stack.nodes.items()}
        base = stack.base_period_ns()
        end_ns = round(self.options.duration * NS) if self.options.duration else None
        step_timeout = stack.config["clock"]["step_timeout"]
        ticks = {
            name: transport.reliable_publisher(session, keys.tick(self.vehicle, name))
            for name in stack.nodes
        }
        expect: dict[str, int] = {}
        k = 0
        t = 0
        while True:
            t = k * base
            if end_ns is not None and t >= end_ns:
                return EXIT_OK, f"duration {self.options.duration:g} s reached", t / NS
            if self.interrupted.is_set():
                return EXIT_INTERRUPTED, "interrupted", t / NS
            due = {name for name, p in periods.items() if t % p == 0}
            k += 1
            if not due:
                continue
            tick = json.dumps({"k": k, "t": t, "expect": expect}, separators=(",", ":"))
            for name in due:
                ticks[name].put(tick)
            self.status.sim_time = t / NS
            stop = None
            waited = 0.0
            while due:
                try:
                    name, data = self.acks.get(timeout=0.25)
                except queue.Empty:
                    waited += 0.25
                    reason = self._check_health()
                    if reason:
                        return EXIT_RUNTIME, reason, t / NS
                    if self.interrupted.is_set():
                        return EXIT_INTERRUPTED, "interrupted", t / NS
                    if waited > step_timeout:
                        return (
                            EXIT_RUNTIME,
                            f"tick {k}: no acknowledgement from {sorted(due)}",
                            t / NS,
                        )
                    continue
                ack = json.loads(data)
                if ack.get("final"):
                    continue
                due.discard(name)
                expect.update(ack["seqs"])
                if "stop" in ack and stop is None:
                    stop = ack["stop"]
            self.expect = expect
            if stop is not None:
                ok, reason = stop
                return (EXIT_OK if ok else EXIT_MISSION_FAILED), reason, t / NS

    def _realtime(self) -> tuple[int, str, float]:
        epoch = time.time_ns() + int(START_MARGIN_S * NS)
        self.info.update(epoch_ns=epoch, epoch_wall_ns=epoch, started=True)
        duration = self.options.duration
        while True:
            now = time.time_ns()
            t = max(0.0, (now - epoch) * self.warp / NS)
            self.status.sim_time = t
            if duration is not None and t >= duration:
                return EXIT_OK, f"duration {duration:g} s reached", t
            if self.interrupted.is_set():
                return EXIT_INTERRUPTED, "interrupted", t
            reason = self._check_health()
            if reason:
                return EXIT_RUNTIME, reason, t
            try:
                request = self.requests.get(timeout=0.05)
            except queue.Empty:
                continue
            return (EXIT_OK if request["ok"] else EXIT_MISSION_FAILED), request["reason"], t

    # --- the run ---
    def run(self, stack_file: Path) -> RunResult:
        """Start everything, run the clock, stop everything; never leaves a process behind."""
        zsec = self.stack.config["zenoh"]
        self.expect: dict[str, int] = {}
        session = (
            transport.client(zsec, self.options.connect)
            if self.satellite
            else transport.router(zsec)
        )
        with session:
            live = session.liveliness().declare_subscriber(
                keys.node_tokens(self.vehicle), self._on_token, history=True
            )
            subs = [
                live,
                session.declare_subscriber(keys.acks(self.vehicle), self._on_ack),
                session.declare_subscriber(keys.clock(self.vehicle, "request"), self._on_request),
                session.declare_subscriber(keys.data(self.vehicle, "stats/*"), self._on_stats),
            ]
            if not self.satellite:
                subs.append(
                    session.declare_queryable(keys.clock(self.vehicle, "info"), self._on_info)
                )
            attached = [hook(session, self.vehicle) for hook in self.options.session_hooks]
            stop_pub = transport.reliable_publisher(session, keys.clock(self.vehicle, "stop"))
            finish_pub = transport.reliable_publisher(session, keys.clock(self.vehicle, "finish"))
            connect = self.options.connect or transport.connect_endpoints(zsec)
            self._spawn_all(stack_file, connect)
            self.status.start()
            try:
                failure = self._wait_ready()
                if failure:
                    code, reason, t_end = EXIT_RUNTIME, failure, 0.0
                elif self.satellite:
                    code, reason, t_end = self._satellite()
                elif self.mode == "lockstep":
                    code, reason, t_end = self._lockstep(session)
                else:
                    code, reason, t_end = self._realtime()
                if code == EXIT_INTERRUPTED:
                    log.warning("interrupted: stopping every node")
            finally:
                self.status.stop()
                details = self._shutdown(stop_pub, finish_pub)
                for thing in attached:
                    thing.close()
            del subs
        if code == EXIT_RUNTIME:
            for name, child in self.children.items():
                if child.popen.returncode not in (0, None) or name in reason:
                    details.setdefault("logs", {})[name] = child.tail()
        return RunResult(
            code, reason, t_end, details.get("recorder", {}).get("messages", 0), details
        )

    def _satellite(self) -> tuple[int, str, float]:
        while True:
            if self.interrupted.is_set():
                return EXIT_INTERRUPTED, "interrupted", self.status.sim_time
            exited = self._exited()
            if exited and len(exited) == len(self.children):
                return EXIT_OK, "the primary stopped the run", self.status.sim_time
            reason = self._check_health()
            if reason and not self.alive:
                return EXIT_OK, "the primary stopped the run", self.status.sim_time
            time.sleep(0.1)

    def _shutdown(self, stop_pub: zenoh.Publisher, finish_pub: zenoh.Publisher) -> dict:
        details: dict = {}
        if not self.satellite:
            stop_pub.put(b"{}")
        finals: dict[str, dict] = {}
        nodes = {
            n for n in self.local if n in self.children and self.children[n].popen.poll() is None
        }
        deadline = time.monotonic() + 5.0
        while nodes - set(finals) and time.monotonic() < deadline:
            try:
                name, data = self.acks.get(timeout=0.1)
            except queue.Empty:
                nodes = {n for n in nodes if self.children[n].popen.poll() is None}
                continue
            ack = json.loads(data)
            if ack.get("final") and name != RECORDER:
                finals[name] = ack
        expect = dict(self.expect)
        for ack in finals.values():
            expect.update(ack["seqs"])
        if self.record is not None and RECORDER in self.children:
            finish_pub.put(json.dumps({"expect": expect, "timeout": 10.0}))
            deadline = time.monotonic() + 15.0
            while time.monotonic() < deadline:
                try:
                    name, data = self.acks.get(timeout=0.1)
                except queue.Empty:
                    if self.children[RECORDER].popen.poll() is not None:
                        break
                    continue
                ack = json.loads(data)
                if name == RECORDER and ack.get("final"):
                    details["recorder"] = ack
                    break
        for child in self.children.values():
            try:
                child.popen.wait(timeout=5.0)
            except subprocess.TimeoutExpired:
                child.popen.terminate()
                try:
                    child.popen.wait(timeout=2.0)
                except subprocess.TimeoutExpired:
                    child.popen.kill()
                    child.popen.wait()
        details["exit_codes"] = {n: c.popen.returncode for n, c in self.children.items()}
        return details
