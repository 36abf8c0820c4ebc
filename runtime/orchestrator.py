"""``hil up``: start one process per ``processes:`` group (and the recorder), watch, stop, judge.

The orchestrator opens the router-mode Zenoh session that every process connects to, answers
the ``@clock/info`` query (mode, epoch, warp, end of the run), waits for every node's liveliness
token, then starts the run: lockstep processes step on their own as their inputs arrive
(``runtime/executors/lockstep.py``; the orchestrator only follows their progress markers for
the status line, the end and a stall), real-time nodes on their deadlines. It stops cleanly on
Ctrl-C, on ``--duration``, when a node asks to end the run, or when a node dies and its
``on_failure`` policy says abort. A process hosts one or more nodes: when it dies, each of its
nodes is dead, and a restart starts the whole process again.

Rooms: the clock loops live in ``runtime/executors/``, with what ``hil up`` watches of each
(``lockstep.follow``: the progress markers, the end, a stall; ``realtime.follow``: the epoch,
the duration, stop requests), health and restarts in ``runtime/health.py`` (every
death, restart and return is logged on stderr and, in real time, published on ``health/nodes``,
which the recorder keeps and the supervisor reads; lockstep restarts nothing and publishes no
health topic, which keeps its stream equal to the in-process one). The orchestrator composes
them with placement (which processes to start), the fault queryable and satellites.

Satellites: ``hil up --only NODES --connect PRIMARY`` owns neither clock nor run. It opens a
router of its own on ``--listen`` (default: a free loopback port), linked router-to-router to
the primary's and re-dialling it for ever (``transport.ROUTER_RETRY``); its nodes are clients
of that local router, so a cut link leaves each host its local traffic. With ``--record PATH``
it writes its own MCAP in-process (a ``Recorder`` with no identity: the primary waits for one
recorder only). It ends when its nodes have stopped (``@clock/stop`` from the primary), or
``SATELLITE_GRACE_S`` after the end of the run (``--duration``) if the primary is still out of
reach then. Real time survives a partition: each side runs on, the thrusters' watchdog zeroes
thrust, the primary counts the remote nodes "lost" against their ``on_failure`` policy and
"back" when the link heals. Lockstep does not: no process steps past what it has not heard
from across a cut link, and the run ends after ``clock.step_timeout``.

Faults: the ``@fault`` queryable takes ``hil fault`` requests, checks them against
``hil.FaultCommand`` and hands them to the node on ``faults/inject/<node>`` (recorded).
"""

from __future__ import annotations

import json
import logging
import os
import queue
import subprocess
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import zenoh

from runtime import acl, keys, lifeline, transport
from runtime.codec import Registry, Reject, attachment
from runtime.config import ConfigError, Stack, parse_clock
from runtime.executors import (
    EXIT_INTERRUPTED,
    EXIT_OK,
    EXIT_RECORDING,
    EXIT_RUNTIME,
    RunResult,
    Watch,
    lockstep,
    realtime,
)
from runtime.forkserver import Forked, ForkServer
from runtime.health import Health, NodeHealth
from runtime.node import NS, TYPES_ENV, registered_types
from runtime.process import query_info
from runtime.recorder import RECORDER, Recorder, room_warning
from runtime.schema import Check, Invalid, compile_schema
from runtime.status import StatusBoard

log = logging.getLogger("hil.up")

CHILD_ENV_DEFAULTS = {"OPENBLAS_NUM_THREADS": "1"}
"""What a child's environment holds unless the user's says otherwise: a node's numpy works on
vectors of two to six entries, where a BLAS thread pool is only start-up cost (0.1 s of CPU
per process here) and threads beside a real-time loop."""

SATELLITE_GRACE_S = 10.0
"""A satellite whose primary is out of reach this long [s of run time] after the end of the
run (``--duration``) stops its own nodes: nobody is left to say stop."""


_SEQS = {"type": "object", "additionalProperties": True}
_ACK = compile_schema(
    {
        "type": "object",
        "properties": {
            "final": {"type": "boolean"},
            "seqs": _SEQS,
        },
    },
    "ack",
)
_REQUEST = compile_schema(
    {
        "type": "object",
        "properties": {
            "node": {"type": "string"},
            "ok": {"type": "boolean"},
            "reason": {"type": "string", "maxLength": 500},
        },
        "required": ["ok", "reason"],
    },
    "request",
)


def _plumbing(sample: zenoh.Sample, check: Check, what: str) -> dict | None:
    """A runtime control message (final acknowledgement, stop request) parsed and checked, or
    None: anyone on the network can publish on these keys, so a malformed one is logged and
    dropped, never raised."""
    try:
        message = json.loads(sample.payload.to_bytes())
        check(message, "")
        seqs = message.get("seqs", {})
        if not all(isinstance(k, str) and type(v) is int for k, v in seqs.items()):
            raise Invalid("seqs", "expected topic -> integer")
    except (ValueError, UnicodeDecodeError, AttributeError) as error:
        log.warning("dropped a malformed %s on %s: %s", what, sample.key_expr, error)
        return None
    return message


@dataclass
class Child:
    """A process the orchestrator started, and where its output goes."""

    name: str
    process: Forked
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
    listen: list[str] | None = None
    """Satellite: where its local router listens (default: a free loopback port)."""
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
        self.processes = {
            name: [n for n in members if n in self.local]
            for name, members in stack.processes().items()
            if any(n in self.local for n in members)
        }
        """The processes this orchestrator starts (``--only``: the listed nodes of each)."""
        self.process_of = {n: name for name, members in self.processes.items() for n in members}
        self.expected = set(self.local) if self.satellite else set(stack.nodes)
        self.record = options.record
        if self.record is not None and not self.satellite:
            self.expected.add(RECORDER)
        self.recorder: Recorder | None = None
        """A satellite's in-process recorder (the primary's is a process of its own)."""
        self.registry = Registry(stack.schema_dirs())
        self.seq: dict[str, int] = {}
        self.faults: queue.SimpleQueue = queue.SimpleQueue()
        self._inject_pubs: dict[str, zenoh.Publisher] = {}
        self.session: zenoh.Session | None = None
        self.acks: queue.Queue = queue.Queue()
        """Nodes' acknowledgements, awaited with a timeout in the main thread at shutdown: a
        ``queue.Queue`` (as ``requests``), never a ``SimpleQueue`` there."""
        self.recording_news: queue.SimpleQueue = queue.SimpleQueue()
        """The recorder's word on its recording while the run goes on (``_on_ack``)."""
        self.markers = lockstep.MarkerInbox()
        self.frontier = lockstep.Frontier({name: i for i, name in enumerate(stack.nodes)})
        """Lockstep: every node's progress as the markers tell it."""
        self.requests: queue.Queue = queue.Queue()
        """Nodes' stop requests, awaited with a timeout by the main loop where Ctrl-C lands. A
        ``queue.Queue``: ``SimpleQueue.get(timeout)`` interrupted by a signal after its deadline
        waits on until the next put (CPython 3.11), so a Ctrl-C at the wrong moment of the wait
        left ``hil up`` waiting forever, its interrupt set and never looked at
        (tests/runtime/test_signal_waits.py)."""
        self.interrupted = threading.Event()
        self._argv: dict[str, list[str]] = {}
        self._types = json.dumps(registered_types())
        """The registered node types, handed to every process this starts (``TYPES_ENV``)."""
        self.children: dict[str, Child] = {}
        self.status = StatusBoard(
            list(stack.nodes), period=options.status_period, duration=options.duration
        )
        self.health = Health(
            {
                name: NodeHealth.of(name, stack.config["nodes"][name], name in self.local)
                for name in (self.local if self.satellite else stack.nodes)
            },
            mode=self.mode,
            satellite=self.satellite,
            processes=self.processes,
            expected=self.expected,
            children=self.children,
            respawn=lambda process: self._spawn(process, self._argv[process]),
            run_time=self._run_time,
            status=self.status,
        )
        epoch = options.epoch_ns
        if epoch is None:
            epoch = stack.config["clock"].get("epoch_ns", time.time_ns())
        self.info = {
            "mode": self.mode,
            "warp": self.warp,
            "epoch_ns": int(epoch),
            "epoch_wall_ns": int(epoch),
            "started": False,
            "base_period_ns": stack.base_period_ns(),
            "processes": list(stack.processes()),
        }
        if options.duration:
            self.info["end_ns"] = round(options.duration * NS)
        self.log_dir = options.log_dir or Path(
            str(self.record or Path(stack.config["record"]["dir"]) / f"{stack.name}-{os.getpid()}")
            + ".logs"
        )

    # --- Zenoh callbacks (transport threads) ---
    def _on_fault(self, query: zenoh.Query) -> None:
        """``hil fault``: check the request, queue it for the main loop, say what happened."""
        try:
            request = json.loads(query.payload.to_bytes() if query.payload else b"")
            node = request["node"]
            fault = dict(request["fault"])
        except (ValueError, KeyError, TypeError, AttributeError):
            query.reply(
                keys.fault_request(self.vehicle), json.dumps({"ok": False, "reason": "bad request"})
            )
            return
        reply = self._check_fault(node, fault)
        if reply["ok"]:
            self.faults.put((node, fault))
        query.reply(keys.fault_request(self.vehicle), json.dumps(reply))

    def _check_fault(self, node: str, fault: dict) -> dict:
        if node not in self.stack.nodes:
            return {"ok": False, "reason": f"no node {node!r} (have {sorted(self.stack.nodes)})"}
        topic = keys.fault_inject(node)
        if topic not in self.stack.nodes[node].inputs:
            return {"ok": False, "reason": f"{node} takes no faults (it reads no {topic})"}
        fault.setdefault("start", round(self._run_time(), 6))
        data = self.registry.encode("hil.FaultCommand", {"node": node, "fault": fault}, 0, 0)
        checked = self.registry.decode("hil.FaultCommand", data)
        if isinstance(checked, Reject):
            return {"ok": False, "reason": checked.detail}
        return {"ok": True, "reason": f"{fault['type']} on {node}/{fault['target']} "
                f"from t = {fault['start']:g} s", "fault": fault}  # fmt: skip

    def _on_ack(self, sample: zenoh.Sample) -> None:
        name = keys.node_of_token(str(sample.key_expr))
        ack = _plumbing(sample, _ACK, f"acknowledgement from {name}")
        known = name in self.stack.nodes or name in self.stack.processes()
        if ack is None or not (name == RECORDER or (known and "seqs" in ack)):
            return
        news = ack.get("recording")
        if name == RECORDER and not ack.get("final"):  # news, or its queue depth (for a soak)
            if isinstance(news, dict) and news.get("state") in ("failed", "degraded", "alive"):
                self.recording_news.put(news)
            return
        self.acks.put((name, ack))

    def _on_request(self, sample: zenoh.Sample) -> None:
        name = keys.node_of_token(str(sample.key_expr))
        request = _plumbing(sample, _REQUEST, f"stop request from {name}")
        if request is not None and request.get("node") in self.stack.processes().get(name, ()):
            self.requests.put(request)

    def _on_info(self, query: zenoh.Query) -> None:
        query.reply(keys.clock(self.vehicle, "info"), json.dumps(self.info))

    def _on_stats(self, sample: zenoh.Sample) -> None:
        try:
            self.status.update(json.loads(sample.payload.to_bytes()))
        except (ValueError, KeyError, TypeError):
            pass

    # --- processes ---
    def _child_env(self) -> dict[str, str]:
        """The environment of every process this starts (and of the fork server)."""
        env = {**CHILD_ENV_DEFAULTS, **os.environ, "PYTHONUNBUFFERED": "1", **lifeline.env(),
               TYPES_ENV: self._types}  # fmt: skip
        env.update(self.options.extra_env)
        return env

    def _preload(self) -> list[str]:
        """The modules the fork server imports for this run: its node types', the recorder's."""
        modules = {cls.__module__ for name, cls in self.stack.classes.items() if name in self.local}
        if self.record is not None and not self.satellite:
            modules.add("runtime.recorder")
        return sorted(modules)

    def _spawn(self, name: str, argv: list[str]) -> None:
        self.log_dir.mkdir(parents=True, exist_ok=True)
        log_path = self.log_dir / f"{name}.log"
        process = self.forks.spawn(argv, self._child_env(), log_path)
        self.children[name] = Child(name, process, log_path)

    def _spawn_all(self, stack_file: Path, connect: list[str]) -> None:
        ep = ["--connect", ",".join(connect)]
        if self.record is not None and not self.satellite:  # a satellite records in-process
            self._spawn(RECORDER, ["record", str(stack_file), "--out", str(self.record), *ep])
        for name, members in self.processes.items():
            if members == [name]:
                self._argv[name] = ["node", name, "--config", str(stack_file), *ep]
            else:  # a group, or the listed nodes of one (--only)
                extra = ["--set", f"processes.{name}={json.dumps(members)}"]
                self._argv[name] = ["node", "--process", name, "--config", str(stack_file), *ep]
                if members != self.stack.processes()[name]:
                    self._argv[name] += extra
            self._spawn(name, self._argv[name])

    # --- health ---
    def _run_time(self) -> float:
        """Run time now [s]: the current tick in lockstep, the scaled wall clock in real time."""
        if self.mode == "lockstep" or not self.info["started"]:
            return self.status.sim_time
        return max(0.0, (time.time_ns() - self.info["epoch_wall_ns"]) * self.warp / NS)

    def _publish_health(self, pub: zenoh.Publisher, payload: dict) -> bool:
        """``health/nodes`` (real time, once started), stamped with the run time."""
        if not self.info["started"]:
            return False
        self._put(pub, keys.HEALTH, "hil.NodeHealth", payload)
        return True

    def _put(self, pub: zenoh.Publisher, topic: str, type_name: str, payload: dict) -> None:
        seq = self.seq.get(topic, 0)
        self.seq[topic] = seq + 1
        t_abs = self.info["epoch_ns"] + round(self._run_time() * NS)
        data = self.registry.encode(type_name, payload, t_abs, seq)
        pub.put(data, attachment=attachment(t_abs, seq, t_abs))

    def _hear_recorder(self) -> None:
        """What the recorder said of its recording since the last look (``Health``)."""
        while True:
            try:
                news = self.recording_news.get_nowait()
            except queue.Empty:
                return
            self.health.recording_news(news)

    def _serve(self) -> None:
        """Main-loop chores: hand queued fault requests to their nodes, publish health."""
        self._hear_recorder()
        while True:
            try:
                node, fault = self.faults.get_nowait()
            except queue.Empty:
                break
            topic = keys.fault_inject(node)
            pub = self._inject_pubs.get(topic)
            if pub is None:
                pub = transport.reliable_publisher(self.session, keys.data(self.vehicle, topic))
                self._inject_pubs[topic] = pub
            log.warning("fault request for %s: %s", node, json.dumps(fault, sort_keys=True))
            self._put(pub, topic, "hil.FaultCommand", {"node": node, "fault": fault})
        if time.monotonic() >= self.health.next_publish:
            self.health.publish()

    def _wait_ready(self) -> str | None:
        deadline = time.monotonic() + self.stack.config["clock"]["start_timeout"]
        while time.monotonic() < deadline and not self.interrupted.is_set():
            if self.expected <= self.health.alive:
                return None
            exited = self.health.exited()
            if exited:
                child = exited[0]
                return (
                    f"{child.name} exited with code {child.process.returncode} before it was ready"
                )
            time.sleep(0.02)
        missing = sorted(self.expected - self.health.alive)
        return (
            "interrupted" if self.interrupted.is_set() else f"not ready within timeout: {missing}"
        )

    # --- clocks ---
    def _watch(self, chores: Callable[[], None]) -> Watch:
        def set_time(t: float) -> None:
            self.status.sim_time = t

        return Watch(self.interrupted, self.health.check, chores, set_time)

    def _serve_faults(self) -> None:
        """Lockstep's chores: queued fault requests and the recorder's news (lockstep publishes
        no health)."""
        if not self.faults.empty() or not self.recording_news.empty():
            self._serve()

    def _lockstep(self) -> tuple[int, str, float]:
        """Start the data-driven lockstep and follow it (``lockstep.follow``)."""
        self.info["started"] = True
        self.expect = self.frontier.seqs
        watch = self._watch(self._serve_faults)
        return lockstep.follow(self.stack, self.info, self.frontier, self.markers, watch)

    def _realtime(self) -> tuple[int, str, float]:
        """Set the epoch and follow the real-time run (``realtime.follow``)."""
        watch = self._watch(self._serve)
        return realtime.follow(self.info, self.options.duration, self.requests, watch)

    # --- the run ---
    def run(self, stack_file: Path) -> RunResult:
        """Start everything, run the clock, stop everything; never leaves a process behind."""
        self.forks = ForkServer(self._preload(), self._child_env())  # before any session
        try:
            return self._run(stack_file)
        finally:
            self.forks.close()

    def _run(self, stack_file: Path) -> RunResult:
        zsec = self.stack.config["zenoh"]
        self.expect: dict[str, int] = {}
        local = None
        if self.satellite:
            local = self.options.listen or [transport.free_local_endpoint()]
        if self.satellite:
            policy, warnings = acl.for_satellite(self.stack, self.options.connect, local)
        else:
            policy, warnings = acl.for_run(self.stack)
        for warning in warnings:
            log.warning("%s", warning)
        raised = realtime.raise_transport("hil up", self.stack.config["clock"])
        try:
            session = transport.router(
                zsec, listen=local, connect=self.options.connect, access_control=policy
            )
        finally:
            if raised:  # the router's threads keep it; the node processes start ordinary
                realtime.ordinary()
        with session:
            live = session.liveliness().declare_subscriber(
                keys.node_tokens(self.vehicle), self.health.on_token, history=True
            )
            subs = [
                live,
                session.declare_subscriber(keys.acks(self.vehicle), self._on_ack),
                session.declare_subscriber(keys.stop_requests(self.vehicle), self._on_request),
                session.declare_subscriber(keys.data(self.vehicle, "stats/*"), self._on_stats),
            ]
            self.session = session
            if self.mode == "lockstep" and not self.satellite:
                subs.append(self.markers.declare(session, keys.progresses(self.vehicle)))
            if not self.satellite:
                subs.append(
                    session.declare_queryable(keys.clock(self.vehicle, "info"), self._on_info)
                )
                subs.append(
                    session.declare_queryable(keys.fault_request(self.vehicle), self._on_fault)
                )
                health_pub = transport.reliable_publisher(
                    session, keys.data(self.vehicle, keys.HEALTH)
                )
                self.health.sink = lambda payload: self._publish_health(health_pub, payload)
            attached = [hook(session, self.vehicle) for hook in self.options.session_hooks]
            stop_pub = transport.reliable_publisher(session, keys.clock(self.vehicle, "stop"))
            finish_pub = transport.reliable_publisher(session, keys.clock(self.vehicle, "finish"))
            connect = transport.connect_endpoints({"listen": local} if local else zsec)
            if self.record is not None:
                short = room_warning(self.stack, self.record, self.options.duration)
                if short:
                    log.warning("%s", short)
            self._spawn_all(stack_file, connect)
            self.status.start()
            try:
                failure = self._wait_ready()
                if failure:
                    code, reason, t_end = EXIT_RUNTIME, failure, 0.0
                elif self.satellite:
                    code, reason, t_end = self._satellite(session)
                elif self.mode == "lockstep":
                    code, reason, t_end = self._lockstep()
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
        self.health.sink = None  # the session is closed: news of the shutdown is only logged
        self._hear_recorder()
        if code == EXIT_RUNTIME:
            for name, child in self.children.items():
                if child.process.returncode not in (0, None) or name in reason:
                    details.setdefault("logs", {})[name] = child.tail()
        if code == EXIT_OK and details.get("recorder", {}).get("failure"):
            code = EXIT_RECORDING
        return RunResult(
            code, reason, t_end, details.get("recorder", {}).get("messages", 0), details
        )

    def _satellite(self, session: zenoh.Session) -> tuple[int, str, float]:
        """Watch the local nodes until the primary stops them (or is gone past the end)."""
        timeout = self.stack.config["clock"]["start_timeout"]
        try:
            info = query_info(session, self.vehicle, until_started=False, timeout=timeout)
            if self.record is not None:
                self.recorder = Recorder(self.stack, self.record, session, info, identity=None)
            if info["mode"] != "lockstep":
                info = query_info(session, self.vehicle, until_started=True, timeout=timeout)
        except TimeoutError as error:
            return EXIT_RUNTIME, str(error), 0.0
        self.info = info
        if self.recorder is not None:
            self.recorder.start(info)
        remote = set(self.stack.nodes) - set(self.local)
        duration = self.options.duration
        while True:
            t = self.status.sim_time = self._run_time()
            if self.interrupted.is_set():
                return EXIT_INTERRUPTED, "interrupted", t
            exited = self.health.exited()
            if exited and len(exited) == len(self.children):
                return EXIT_OK, "the primary stopped the run", t
            reason = self.health.check()
            if reason and not self.health.alive:
                return EXIT_OK, "the primary stopped the run", t
            overdue = duration is not None and t > duration + SATELLITE_GRACE_S
            if overdue and not remote & self.health.alive:
                for child in self.children.values():
                    if child.process.poll() is None:
                        child.process.terminate()  # a node stops cleanly on SIGTERM
                return (
                    EXIT_RUNTIME,
                    f"the primary is out of reach {SATELLITE_GRACE_S:g} s after the end of the "
                    f"run ({duration:g} s): stopped the local nodes",
                    t,
                )
            time.sleep(0.1)

    def _shutdown(self, stop_pub: zenoh.Publisher, finish_pub: zenoh.Publisher) -> dict:
        details: dict = {}
        if not self.satellite:
            stop_pub.put(b"{}")
        finals: dict[str, dict] = {}
        nodes = {n for n, c in self.children.items() if n != RECORDER and c.process.poll() is None}
        if not self.info["started"]:  # the start failed: no step to finish, no final ack to come
            for name in nodes:
                self.children[name].process.terminate()  # a node stops cleanly on SIGTERM
            nodes = set()
        for name in {self.process_of.get(n) for n in self.frontier.stalled} & nodes:
            self.children[name].process.kill()  # hung or frozen past clock.step_timeout: it would
            nodes.discard(name)  # send no final ack, and a frozen one takes no SIGTERM
        deadline = time.monotonic() + 5.0
        while nodes - set(finals) and time.monotonic() < deadline:
            try:
                name, data = self.acks.get(timeout=0.1)
            except queue.Empty:
                nodes = {n for n in nodes if self.children[n].process.poll() is None}
                continue
            ack = data
            if ack.get("final") and name != RECORDER:
                finals[name] = ack
        while True:  # final acks of nodes that had exited before the loop above looked
            try:
                name, data = self.acks.get_nowait()
            except queue.Empty:
                break
            ack = data
            if ack.get("final") and name != RECORDER:
                finals[name] = ack
        expect = dict(self.expect)
        for ack in finals.values():
            expect.update(ack["seqs"])
        if self.record is not None and RECORDER in self.children:
            deadline = time.monotonic() + 15.0
            recorder = self.children[RECORDER].process
            while RECORDER not in self.health.alive and recorder.poll() is None:
                if time.monotonic() >= deadline:  # its token comes after its finish subscriber:
                    break  # a finish sent before it would be lost (a start that failed early)
                time.sleep(0.02)
            finish_pub.put(json.dumps({"expect": expect, "timeout": 10.0}))
            while time.monotonic() < deadline:
                try:
                    name, data = self.acks.get(timeout=0.1)
                except queue.Empty:
                    if self.children[RECORDER].process.poll() is not None:
                        break
                    continue
                ack = data
                if name == RECORDER and ack.get("final"):
                    details["recorder"] = ack
                    break
        for grace_s, then in ((5.0, "terminate"), (2.0, "kill")):
            deadline = time.monotonic() + grace_s  # one grace for all, not one each
            for child in self.children.values():
                try:
                    child.process.wait(timeout=max(0.0, deadline - time.monotonic()))
                except subprocess.TimeoutExpired:
                    getattr(child.process, then)()
        for child in self.children.values():
            child.process.wait()
        if self.recorder is not None:
            details["recorder"] = self.recorder.close(expect, timeout=5.0)
        details["exit_codes"] = {n: c.process.returncode for n, c in self.children.items()}
        return details
