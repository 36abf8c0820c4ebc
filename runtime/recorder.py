"""The recorder process: every message under ``hil/<vehicle>/**`` into one MCAP file.

A writer thread writes what arrives into the MCAP file; the transport never waits on disk. In
real time a Zenoh callback appends (key, bytes, receive time) to an unbounded queue that the
writer drains, so the receive time is taken on arrival. In lockstep the receive time is the
latest stamp seen, so arrival order is all that counts: the messages wait in a Zenoh FIFO that
the writer itself drains, every ``INBOX_POLL_S`` when it runs dry, with no Python thread woken
per message (``INBOX_CAPACITY`` of them; a full FIFO holds the transport back, it never drops).
Publishers use BLOCK congestion control, so nothing is dropped on the way. At the end the
orchestrator sends the last seq of every topic; the recorder drains until it has them, then
writes the seq-gap counts into the file's metadata and the summary.

The same ``Recorder`` runs in two places: in the ``hil record`` process of the primary, under
the identity ``recorder`` (its liveliness token, its acknowledgements, and the orchestrator's
``@clock/finish`` to end it), and inside a satellite's orchestrator with no identity
(``identity=None``), where it holds no token, sends no acknowledgement and is ended by
``close``: each host so keeps a file of what it saw, also while the link between them is cut.

A write that fails (no space, an I/O error, a read-only file system, the file deleted) stops the
recording, not the run: the recorder says so at once on its acknowledgement key (``recording``:
state ``failed``, the reason and the run time), which ``hil up`` shows on its status line, on
``health/nodes`` and on its stderr, then drains and drops what still arrives, so the transport
never waits on a dead disk, and closes the file as far as the disk allows (``McapLog``). A write
that takes longer than ``record.stall_s`` is reported as ``degraded`` while it lasts.
"""

from __future__ import annotations

import ctypes
import json
import logging
import platform
import queue
import signal
import socket
import sys
import threading
import time
from importlib.metadata import PackageNotFoundError, version
from pathlib import Path
from typing import Any

import zenoh

from runtime import keys, transport
from runtime.acl import RECORDER
from runtime.codec import Registry, parse_attachment, peek_header
from runtime.config import Stack
from runtime.executors import EXIT_RECORDING, realtime
from runtime.mcap_log import SplitLog, open_log
from runtime.process import query_info

log = logging.getLogger("hil.recorder")

INBOX_CAPACITY = 65536
"""Lockstep: messages the recorder's FIFO holds before the transport waits for the writer."""

INBOX_POLL_S = 0.002
"""Lockstep: the writer's sleep when its FIFO is empty [s]."""

BYTES_PER_MESSAGE = 64
"""What one message takes in a run file, for the estimate at start [bytes]: 53 measured on
``positioning`` under ``hil sim`` (zstd chunks), rounded up for real-time stamps."""

QUEUE_REPORT_S = 5.0
"""How often the recorder says how many messages wait for its writer [s of wall time]."""

FILE_OVERHEAD_BYTES = 1 << 20
"""Schemas, metadata, indexes and the summary of a run file, for the estimate [bytes]."""


M_MMAP_THRESHOLD = -3
"""glibc's ``mallopt`` parameter: blocks at least this large are mapped, not taken from the heap."""

MMAP_THRESHOLD_BYTES = 128 * 1024
"""glibc's own starting value, held fixed for the recorder's process (``steady_heap``)."""


def steady_heap() -> None:
    """Hold glibc's mmap threshold at 128 KiB in this process. Left to itself, glibc raises it
    to the size of each mapped block it frees (up to 32 MB): a chunk's buffers and zstd's
    context, a megabyte or so each second, then come from the heap, and the long-lived small
    blocks placed between them keep it from shrinking: a real-time recorder grew by about
    3 MB an hour so (bench/soak.py). Nothing happens where the C library is not glibc."""
    try:
        ctypes.CDLL(None).mallopt(M_MMAP_THRESHOLD, MMAP_THRESHOLD_BYTES)
    except (OSError, AttributeError):
        pass


def estimate_bytes(stack: Stack, duration_s: float) -> int:
    """The size of a run file of ``stack`` over ``duration_s``, from the graph's rates."""
    per_s = sum(port.rate or 0.0 for port in stack.topics().values())
    per_s += len(stack.nodes) / stack.config["clock"].get("stats_period", 1.0)
    return FILE_OVERHEAD_BYTES + round(per_s * duration_s * BYTES_PER_MESSAGE)


def room_warning(stack: Stack, path: Path, duration_s: float | None) -> str | None:
    """One line when the disk of ``path`` has less room than the run needs, else None."""
    if not duration_s:
        return None
    import shutil

    folder = path.parent if path.parent.exists() else Path(".")
    free = shutil.disk_usage(folder).free
    need = estimate_bytes(stack, duration_s)
    if free >= need:
        return None
    return (
        f"recording: {path} needs about {_mb(need)} for {duration_s:g} s of this stack, and "
        f"{folder} has {_mb(free)} free: the recording will stop when the disk is full"
    )


def _mb(size: int) -> str:
    return f"{size / 1e6:.1f} MB"


def versions() -> dict[str, str]:
    """Versions of the packages that shape a run."""
    out = {"python": platform.python_version()}
    for name in ("auv-hil", "eclipse-zenoh", "numpy", "mcap", "pyyaml"):
        try:
            out[name] = version(name)
        except PackageNotFoundError:
            out[name] = "unknown"
    return out


def run_metadata(stack: Stack, info: dict) -> dict[str, dict[str, Any]]:
    """The metadata records every run file carries: config, seed, clock, graph, versions, host."""
    return {
        "run": {
            "name": stack.name,
            "seed": str(stack.seed),
            "vehicle": stack.vehicle,
            "source": str(stack.source or ""),
            "clock_mode": info["mode"],
            "warp": str(info.get("warp", 0)),
            "epoch_ns": str(info["epoch_ns"]),
            "time_domain": "epoch_ns + run time (lockstep: epoch = wall time at start)",
            "argv": " ".join(sys.argv),
        },
        "config": {"yaml": json.dumps(stack.config, sort_keys=True)},
        "graph": {"json": json.dumps(stack.graph(), sort_keys=True)},
        "versions": versions(),
        "host": {"hostname": socket.gethostname(), "platform": platform.platform()},
    }


def topic_types(stack: Stack) -> dict[str, str]:
    """Message type of every topic the stack publishes, stats topics included."""
    types = {topic: port.type for topic, port in stack.topics().items()}
    types.update({keys.stats(name): "hil.NodeStats" for name in stack.nodes})
    return types


class Recorder:
    """Subscribes to a vehicle's data and writes it to ``path`` until finished.

    ``identity`` is the name of the token and acknowledgements (``recorder``, the one the
    primary waits for); ``None`` records silently, for an owner that calls ``close``.
    """

    def __init__(
        self,
        stack: Stack,
        path: Path,
        session: zenoh.Session,
        info: dict,
        identity: str | None = RECORDER,
    ) -> None:
        steady_heap()
        self.stack = stack
        self.vehicle = stack.vehicle
        self.info = info
        record = stack.config["record"]
        self.log = open_log(path, Registry(stack.schema_dirs()), self.vehicle, record)
        self.types = topic_types(stack)
        self.queue: queue.SimpleQueue = queue.SimpleQueue()
        self.unparsed = 0
        self.latest = int(info["epoch_ns"])
        self.lockstep = info["mode"] == "lockstep"
        self.warp = float(info.get("warp") or 1.0)
        self.epoch = int(info["epoch_ns"])
        self.finish_request: dict | None = None
        self.summary: dict[str, Any] = {}
        """What ``_close`` found: messages, seq gaps, what was missing at the end, the path."""
        self.done = threading.Event()
        self.stall_s = float(record.get("stall_s", 5.0))
        self.trouble = ""
        """What is wrong with the recording now ("" when nothing is)."""
        data = keys.all_data(self.vehicle)
        self._inbox: zenoh.Subscriber | None = None
        if self.lockstep:
            self._inbox = session.declare_subscriber(
                data, zenoh.handlers.FifoChannel(INBOX_CAPACITY)
            )
            self._subs = [self._inbox]
        else:
            self._subs = [session.declare_subscriber(data, self._on_data)]
        self._writer = threading.Thread(target=self._drain, name="mcap-writer", daemon=True)
        self._writer.start()
        self._ack: zenoh.Publisher | None = None
        self._token: zenoh.LivelinessToken | None = None
        if identity is not None:
            self._subs.append(
                session.declare_subscriber(keys.clock(self.vehicle, "finish"), self._on_finish)
            )
            self._ack = transport.reliable_publisher(session, keys.ack(self.vehicle, identity))
            self._token = session.liveliness().declare_token(
                keys.node_token(self.vehicle, identity)
            )
        self._watch = threading.Thread(target=self._watch_stalls, name="mcap-stall", daemon=True)
        self._watch.start()

    def now(self) -> int:
        """Receive time in the run's clock domain [ns]. In lockstep the run time is the latest
        stamp seen: every message of tick k is stamped t_k and arrives during tick k."""
        if self.lockstep:
            return self.latest
        return self.epoch + int((time.time_ns() - self.epoch) * self.warp)

    def _entry(self, sample: zenoh.Sample) -> tuple[str, bytes, int, tuple | None]:
        """(key, payload, receive time, attachment header) of one arriving message."""
        extra = sample.attachment
        header = parse_attachment(extra.to_bytes() if extra is not None else None)
        if header is not None and header[0] > self.latest:
            self.latest = header[0]
        return str(sample.key_expr), sample.payload.to_bytes(), self.now(), header

    def _on_data(self, sample: zenoh.Sample) -> None:
        self.queue.put(self._entry(sample))

    def _next(self, timeout: float) -> tuple[str, bytes, int, tuple | None]:
        """The next control request or message (control first); queue.Empty after ``timeout``
        [s] with neither."""
        inbox = self._inbox
        if inbox is None:
            return self.queue.get(timeout=timeout)
        deadline = time.monotonic() + timeout
        while True:
            if not self.queue.empty():
                return self.queue.get()
            sample = inbox.try_recv()
            if sample is not None:
                return self._entry(sample)
            if time.monotonic() >= deadline:
                raise queue.Empty
            time.sleep(INBOX_POLL_S)

    def start(self, info: dict) -> None:
        """The clock is known: set the time domain and write the run metadata first."""
        self.info = info
        self.epoch = int(info["epoch_ns"])
        self.queue.put(("@meta", json.dumps(info).encode(), 0, None))

    def _on_finish(self, sample: zenoh.Sample) -> None:
        self.queue.put(("@finish", sample.payload.to_bytes(), 0, None))

    def close(self, expect: dict[str, int], timeout: float) -> dict[str, Any]:
        """Drain until every topic of ``expect`` reached its last seq (or ``timeout`` [s] of
        wall time passed), finish the file and return the summary."""
        stop = json.dumps({"expect": expect, "timeout": timeout}).encode()
        self.queue.put(("@finish", stop, 0, None))
        self.done.wait()
        return self.summary

    def _drain(self) -> None:
        prefix = len(keys.ROOT) + len(self.vehicle) + 2
        log_ = self.log
        types = self.types
        expect: dict[str, int] | None = None
        deadline = 0.0
        while True:
            try:
                key, data, t_recv, header = self._next(timeout=0.2)
            except queue.Empty:
                self._guarded(log_.maybe_flush)
                if expect is not None and (self._caught_up(expect) or time.monotonic() > deadline):
                    break
                continue
            if key == "@meta":
                for name, values in run_metadata(self.stack, json.loads(data)).items():
                    self._guarded(log_.metadata, name, values)
                continue
            if key == "@finish":
                request = json.loads(data)
                expect = request.get("expect", {})
                deadline = time.monotonic() + float(request.get("timeout", 10.0))
                if self._caught_up(expect):
                    break
                continue
            topic = key[prefix:]
            if header is None:
                header = peek_header(data)
            try:
                if header is None:
                    self.unparsed += 1
                    log_.write(topic, None, data, t_recv, t_recv, 0)
                else:
                    type_name = types.get(topic) or keys.runtime_type(topic)
                    log_.write(topic, type_name, data, t_recv, *header[:2])
            except OSError:
                self._report_failure()
            if expect is not None and self._caught_up(expect):
                break
        self._close(expect or {})

    def _guarded(self, write: Any, *args: Any) -> None:
        """A write to the file; a failure is reported, never raised (the run goes on)."""
        try:
            write(*args)
        except OSError:
            self._report_failure()

    def _report_failure(self) -> None:
        """Say at once that the recording stopped, why and when (the file says the rest)."""
        failure = self.log.failure
        if failure is None:
            return
        t = max(0, failure.log_time - self.epoch) / 1e9
        self.trouble = f"recording stopped at t = {t:.1f} s: {failure.reason}"
        log.error("%s (%s)", self.trouble, self.log.path)
        self._tell({"state": "failed", "reason": failure.reason, "t": t})

    def _tell(self, recording: dict[str, Any]) -> None:
        """Publish the recording's state on the acknowledgement key (``hil up`` shows it)."""
        if self._ack is not None:
            recording["path"] = str(self.log.path)
            self._ack.put(json.dumps({"final": False, "recording": recording}))

    def _watch_stalls(self) -> None:
        """Report a write that takes longer than ``stall_s``, and its end; every
        ``QUEUE_REPORT_S`` the messages waiting for the writer (``queue``, on the
        acknowledgement key: a long run's soak reads it)."""
        stalled = False
        next_report = time.monotonic() + QUEUE_REPORT_S
        while not self.done.wait(min(0.5, self.stall_s / 4)):
            if self._ack is not None and time.monotonic() >= next_report:
                next_report += QUEUE_REPORT_S
                depth = {"queue": self.queue.qsize(), "messages": self.log.count}
                self._ack.put(json.dumps({"final": False, **depth}))
            since = self.log.busy_since()
            took = 0.0 if since is None else time.monotonic() - since
            if took > self.stall_s and not stalled and self.log.failure is None:
                stalled = True
                reason = f"a write has stalled for more than {self.stall_s:g} s"
                log.error("recording: %s (%s)", reason, self.log.path)
                self._tell({"state": "degraded", "reason": reason, "t": self._run_time()})
            elif stalled and since is None:
                stalled = False
                log.warning("recording: the stalled write went through (%s)", self.log.path)
                if self.log.failure is None:
                    self._tell({"state": "alive", "reason": "writing again", "t": self._run_time()})

    def _run_time(self) -> float:
        return max(0, self.now() - self.epoch) / 1e9

    def _caught_up(self, expect: dict[str, int]) -> bool:
        have = self.log.last_seqs()
        return all(have.get(topic, -1) >= seq for topic, seq in expect.items() if seq >= 0)

    def _close(self, expect: dict[str, int]) -> None:
        have = self.log.last_seqs()
        missing = {t: s - have.get(t, -1) for t, s in expect.items() if have.get(t, -1) < s}
        try:
            self.log.finish({"unparsed": self.unparsed, "missing_at_end": missing})
        except OSError:
            self._report_failure()
        failure = self.log.failure
        self.summary = {
            "final": True,
            "messages": self.log.count if failure is None else failure.kept,
            "seq_gaps": self.log.seq_gaps,
            "missing_at_end": missing,
            "path": str(self.log.path),
        }
        if isinstance(self.log, SplitLog):
            self.summary["files"] = [str(p) for p in self.log.paths]
        if failure is not None:
            t = max(0, failure.log_time - self.epoch) / 1e9
            kept = max(0, failure.kept_until - self.epoch) / 1e9 if failure.kept_until else None
            self.summary["failure"] = {**failure.as_dict(), "t": t, "t_kept": kept}
        if self._ack is not None:
            self._ack.put(json.dumps(self.summary))
        self.done.set()


def run_recorder(stack: Stack, path: Path, connect: list[str] | None = None) -> int:
    """Entry point of ``hil record``: record until the orchestrator finishes the run; exit 5
    when the recording stopped short (a write failed)."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    realtime.raise_transport(RECORDER, stack.config["clock"])  # its writer thread too
    with transport.client(stack.config["zenoh"], connect) as session:
        info = query_info(
            session,
            stack.vehicle,
            until_started=False,
            timeout=stack.config["clock"]["start_timeout"],
        )
        recorder = Recorder(stack, path, session, info)
        if info["mode"] != "lockstep":
            info = query_info(
                session,
                stack.vehicle,
                until_started=True,
                timeout=stack.config["clock"]["start_timeout"],
                stop=recorder.done,
            )
        if info is not None:  # None: finished before the start (the start failed)
            recorder.start(info)

        def on_term(signum: int, frame: Any) -> None:
            stop = json.dumps({"expect": {}, "timeout": 0}).encode()
            recorder.queue.put(("@finish", stop, 0, None))

        signal.signal(signal.SIGTERM, on_term)
        recorder.done.wait()
        time.sleep(0.05)
    return EXIT_RECORDING if recorder.log.failure is not None else 0
