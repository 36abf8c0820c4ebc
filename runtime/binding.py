"""What every executor does around a node: decode inputs, hold the latest before t, call
``step``, encode and sequence outputs, count rejects and time the loop.

Transport-free, so the in-process, lockstep and real-time executors share one behaviour.

A node may return ``Raw(data)`` instead of a payload for one of its outputs: those bytes go on
the wire as they are (attached and recorded like any message, but neither encoded nor
checked). It exists for fault injection ("garbage" on the wire); receivers' decoders reject such
a message, count it and keep going. A raw message takes no seq of its own: its attachment
carries the seq the next real message will have, so the lockstep barrier, which counts the
messages a reader decoded, never waits for one that no reader can decode.

In one process a message need not cross the wire: ``step_local`` returns each output as the
checked plain tree a reader would have decoded, and ``deliver`` hands it to the bindings of the
same process that read it (each its own copy) and encodes it once, only if a sink (the recorder,
the wire) takes bytes. From the wire, ``receiver`` checks each message as it arrives (rejects are
counted then) and keeps its bytes: a step decodes only the message it reads.
"""

from __future__ import annotations

import bisect
import logging
import math
import time
from collections import deque
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

from runtime import keys
from runtime.codec import (
    CHECK_ERRORS,
    MAX_PAYLOAD,
    Registry,
    Reject,
    decode_checked,
    encode_plain,
    private_copy,
)
from runtime.node import NS, Node

BURST_S = 1.0
"""Rejects on one topic within this many seconds of the last report are summarised, not logged."""

log = logging.getLogger("hil.binding")

perf_counter = time.perf_counter

Outgoing = tuple[str, bytes, int]
"""An encoded output: topic, payload bytes, seq."""

Local = tuple[str, "dict | bytes", int]
"""An output in process: topic, the checked plain message (or bytes the readers must decode:
a Raw output, or one that fails its schema), seq."""

Sink = Callable[[str, bytes, int, int, int], None]
"""Takes an encoded message: topic, data, seq, stamp [ns, absolute], origin [ns]."""


def percentiles(values: Sequence[float], qs: Sequence[float]) -> list[float]:
    """Percentiles ``qs`` [%] of ``values`` with linear interpolation (numpy's default); 0.0
    for no values. Plain Python: a stats window holds a few hundred values at most."""
    if not values:
        return [0.0 for _ in qs]
    ordered = sorted(values)
    last = len(ordered) - 1
    out = []
    for q in qs:
        pos = last * q / 100.0
        low = math.floor(pos)
        high = min(low + 1, last)
        out.append(ordered[low] + (ordered[high] - ordered[low]) * (pos - low))
    return out


@dataclass(frozen=True)
class Raw:
    """An output published as ``data``, unencoded and unchecked (see the module docstring)."""

    data: bytes


@dataclass
class RejectCounter:
    """Dropped messages per (topic, reason), logged once per burst with key and reason."""

    node: str
    counts: dict[tuple[str, str], int] = field(default_factory=dict)
    _last_log: dict[str, float] = field(default_factory=dict)
    _unlogged: dict[str, int] = field(default_factory=dict)

    @property
    def total(self) -> int:
        return sum(self.counts.values())

    def add(self, topic: str, reject: Reject) -> None:
        """Count one reject; log it unless this topic was reported less than a burst ago."""
        key = (topic, reject.reason)
        self.counts[key] = self.counts.get(key, 0) + 1
        now = time.monotonic()
        if now - self._last_log.get(topic, -1e9) >= BURST_S:
            extra = self._unlogged.pop(topic, 0)
            more = f" (+{extra} more since the last report)" if extra else ""
            log.warning(
                "%s: dropped %s message on %s: %s%s",
                self.node,
                reject.reason,
                topic,
                reject.detail,
                more,
            )
            self._last_log[topic] = now
        else:
            self._unlogged[topic] = self._unlogged.get(topic, 0) + 1

    def detail(self) -> list[dict]:
        return [{"topic": t, "reason": r, "count": n} for (t, r), n in sorted(self.counts.items())]


class InputBuffer:
    """Messages of one topic in arrival order; gives the latest stamped strictly before t.

    Each message keeps its ``origin``: the stamp of the freshest sensor sample behind it, so
    that a node can tell how old the data behind its outputs is. A message from the wire may
    be kept as its checked bytes (``keep``) and is decoded when first read: one that a newer
    message supersedes before any step reads it is never built.
    """

    def __init__(self) -> None:
        self._queue: deque[tuple[int, dict | bytes, int]] = deque()
        self.last_seq = -1
        self.origin: int | None = None
        """Origin of the message the last ``latest_before`` returned."""

    def push(self, message: dict, origin: int | None = None, stamp: int | None = None) -> None:
        """Keep ``message``; ``stamp`` [ns], when given, is its stamp (already known)."""
        if stamp is None:
            stamp = message["stamp"]
            stamp = stamp["sec"] * NS + stamp["nsec"]
        self.keep(message, stamp, message["seq"], origin)

    def keep(self, message: dict | bytes, stamp: int, seq: int, origin: int | None = None) -> None:
        """Keep ``message`` with this ``stamp`` [ns] and ``seq``: a plain message, or bytes a
        strict check accepted (``Registry.header_parts``), decoded (``decode_checked``) when
        ``latest_before`` first returns them."""
        entry = (stamp, message, stamp if origin is None else origin)
        queue = self._queue
        if not queue or stamp >= queue[-1][0]:
            queue.append(entry)
        else:  # out of stamp order (e.g. a foreign, future-stamped message): keep it sorted
            queue.insert(bisect.bisect_right([e[0] for e in queue], stamp), entry)
        if seq > self.last_seq:
            self.last_seq = seq

    def latest_before(self, t_ns: int) -> dict | None:
        """Latest message with stamp < t_ns; older ones are discarded, newer ones kept."""
        queue = self._queue
        while len(queue) > 1 and queue[1][0] < t_ns:
            queue.popleft()
        if queue and queue[0][0] < t_ns:
            stamp, message, origin = queue[0]
            if message.__class__ is bytes:
                message = decode_checked(message)
                queue[0] = (stamp, message, origin)
            self.origin = origin
            return message  # type: ignore[return-value]
        self.origin = None
        return None


class Binding:
    """One node under any executor, driven by one thread: the one that steps it also takes its
    inputs (``receive``, ``receiver``, ``accept``), so nothing here takes a lock."""

    def __init__(self, node: Node, registry: Registry, epoch_ns: int, clock: str) -> None:
        self.node = node
        self.registry = registry
        self._epoch_ns = epoch_ns
        node.epoch_ns = epoch_ns
        self.clock = clock
        self.period_ns = node.period_ns
        self.buffers = {topic: InputBuffer() for topic in node.inputs}
        self.types = {topic: port.type for topic, port in node.inputs.items()}
        self.out_types = {topic: port.type for topic, port in node.outputs.items()}
        self.seq = {topic: 0 for topic in node.outputs}
        self._checkers: dict[str, Callable[[dict, int, int], dict | None]] = {}
        self.wire_only: frozenset[str] = frozenset()
        """Output topics no reader of this process takes (set before the first step): for them
        ``step_local`` encodes straight, as ``step`` does, with nothing to check for a reader."""
        self.rejects = RejectCounter(node.name)
        self.steps = 0
        self.overruns = 0
        self.stats_topic = keys.stats(node.name)
        self._lateness: list[float] = []
        self._ages: list[float] = []
        self.origin = 0
        """Origin of the outputs of the last step (see InputBuffer)."""
        self._durations: list[float] = []
        self._window_steps = 0
        self._next_stats_ns = 0
        self.last_step_ns: int | None = None
        """Run time of the last step [ns]."""
        self._has_origin = False
        self.phase_s = 0.0
        """Wall time [s] from a tick's deadline to this node's own (real time: its phase in
        the process, see runtime/executors/realtime.py): its outputs leave that much later."""
        self._receivers = {topic: self._receiver(topic) for topic in self.buffers}

    @property
    def epoch_ns(self) -> int:
        """Absolute time of t = 0 [ns], shared with the node."""
        return self._epoch_ns

    @epoch_ns.setter
    def epoch_ns(self, value: int) -> None:
        self._epoch_ns = value
        self.node.epoch_ns = value

    def is_due(self, t_rel_ns: int) -> bool:
        return t_rel_ns % self.period_ns == 0

    def receive(self, topic: str, data: bytes, origin: int | None = None) -> dict | None:
        """Decode and buffer one input message; a bad one is counted and dropped."""
        receiver = self._receivers.get(topic)
        return receiver(data, origin) if receiver is not None else None

    def receiver(self, topic: str) -> Callable[[bytes, int | None], bool]:
        """What a transport callback calls per message of the input ``topic``: ``receive``'s
        checks and counts, but a valid message is kept as its bytes and decoded only if a step
        reads it (``InputBuffer.keep``); True when it was kept. KeyError when ``topic``
        is not an input."""
        type_name = self.types[topic]
        parts = self.registry.header_parts(type_name)
        if parts is None:
            receive = self._receivers[topic]
            return lambda data, origin=None: receive(data, origin) is not None
        strict_check, header = parts
        decode = self.registry.decoder(type_name)
        buffer = self.buffers[topic]
        push, keep_checked = buffer.push, buffer.keep
        rejects = self.rejects

        def keep(data: bytes, origin: int | None = None) -> bool:
            # Registry.header_checker in line (this runs for every message from the wire)
            if len(data) <= MAX_PAYLOAD:
                try:
                    sec, nsec, seq = header(strict_check(data))
                except CHECK_ERRORS:
                    pass
                else:
                    keep_checked(data, sec * NS + nsec, seq, origin)
                    return True
            verdict = decode(data)
            if verdict.__class__ is Reject:
                rejects.add(topic, verdict)  # type: ignore[arg-type]
                return False
            # only the reference accepted it: keep what it decoded
            push(verdict, origin)  # type: ignore[arg-type]
            return True

        return keep

    def _receiver(self, topic: str) -> Callable[[bytes, int | None], dict | None]:
        decode = self.registry.decoder(self.types[topic])
        push = self.buffers[topic].push
        rejects = self.rejects

        def receive(data: bytes, origin: int | None = None) -> dict | None:
            message = decode(data)
            if message.__class__ is Reject:
                rejects.add(topic, message)
                return None
            push(message, origin)
            return message

        return receive

    def accept(self, topic: str, message: dict, origin: int | None = None) -> None:
        """Buffer an input message that is already decoded and valid (read-only for the node)."""
        self.buffers[topic].push(message, origin)

    def step(self, t_rel_ns: int, lateness_s: float = 0.0) -> list[Outgoing]:
        """Run one step at run time ``t_rel_ns``; return (topic, bytes, seq) to publish."""
        t_abs, outputs, started = self._run(t_rel_ns)
        encoded = self._encode(outputs, t_abs)
        self._account(t_rel_ns, t_abs, lateness_s, started)
        return encoded

    def step_local(self, t_rel_ns: int, lateness_s: float = 0.0) -> list[Local]:
        """``step`` for delivery in process: outputs checked but not encoded (see ``deliver``)."""
        t_abs, outputs, started = self._run(t_rel_ns)
        local = self._check(outputs, t_abs)
        self._account(t_rel_ns, t_abs, lateness_s, started)
        return local

    def _run(self, t_rel_ns: int) -> tuple[int, dict, float]:
        t_abs = self._epoch_ns + t_rel_ns
        inputs = {}
        origin = None
        for topic, buf in self.buffers.items():
            inputs[topic] = buf.latest_before(t_abs)
            o = buf.origin
            if o is not None and (origin is None or o > origin):
                origin = o
        node = self.node
        started = perf_counter()
        outputs = node.step(t_rel_ns / 1e9, inputs)
        self.origin = t_abs if node.ORIGIN or origin is None else origin
        self._has_origin = origin is not None
        return t_abs, outputs, started

    def _account(self, t_rel_ns: int, t_abs: int, lateness_s: float, started: float) -> None:
        duration = perf_counter() - started
        self.steps += 1
        self._window_steps += 1
        self.last_step_ns = t_rel_ns
        self._lateness.append(lateness_s)
        self._durations.append(duration)
        if self._has_origin:
            self._ages.append((t_abs - self.origin) / NS + self.phase_s + lateness_s + duration)

    def _out_type(self, topic: str) -> str:
        type_name = self.out_types.get(topic)
        if type_name is None:
            raise KeyError(f"{self.node.name}: step returned undeclared output {topic!r}")
        return type_name

    def _checker(self, topic: str) -> Callable[[dict, int, int], dict | None]:
        type_name = self._out_type(topic)
        check = _unchecked if topic in self.wire_only else self.registry.checker(type_name)
        self._checkers[topic] = check
        return check

    def _encode(self, outputs: dict[str, dict | Raw], t_abs: int) -> list[Outgoing]:
        encoded = []
        for topic, payload in (outputs or {}).items():
            type_name = self._out_type(topic)
            if isinstance(payload, Raw):
                encoded.append((topic, bytes(payload.data), self.seq[topic]))
                continue
            try:
                data = self.registry.encode(type_name, payload, t_abs, self.seq[topic])
            except ValueError as error:
                self.rejects.add(f"out:{topic}", Reject("nonfinite", str(error)))
                continue
            encoded.append((topic, data, self.seq[topic]))
            self.seq[topic] += 1
        return encoded

    def _check(self, outputs: dict[str, dict | Raw], t_abs: int) -> list[Local]:
        """Outputs as ``Local``: what fails the fast check (and every ``wire_only`` output)
        takes the encoding path, so a non-finite value is counted here and a schema mismatch is
        bytes the readers reject."""
        local: list[Local] = []
        if not outputs:
            return local
        checkers = self._checkers
        seqs = self.seq
        for topic, payload in outputs.items():
            check = checkers.get(topic) or self._checker(topic)
            seq = seqs[topic]
            if isinstance(payload, Raw):
                local.append((topic, bytes(payload.data), seq))
                continue
            message = check(payload, t_abs, seq)
            if message is None:
                try:
                    message = self.registry.encode(self.out_types[topic], payload, t_abs, seq)
                except ValueError as error:
                    self.rejects.add(f"out:{topic}", Reject("nonfinite", str(error)))
                    continue
            local.append((topic, message, seq))
            seqs[topic] = seq + 1
        return local

    def last_seqs(self) -> dict[str, int]:
        """Seq of the last message published per output topic (-1: none yet)."""
        return {topic: n - 1 for topic, n in self.seq.items()}

    def stats_due(self, t_rel_ns: int, period_ns: int) -> bool:
        """True (once) when the stats period boundary has been reached."""
        if t_rel_ns >= self._next_stats_ns:
            self._next_stats_ns = (t_rel_ns // period_ns + 1) * period_ns
            return t_rel_ns > 0
        return False

    def final_stats(self, period_ns: int) -> Outgoing | None:
        """Statistics of the unfinished last window, so that the rejects and overruns of a run's
        last seconds reach the recording too (None when no step was taken since the last)."""
        if not self._window_steps or self.last_step_ns is None:
            return None
        window_start = self._next_stats_ns - period_ns
        window_s = max(self.last_step_ns - window_start, self.period_ns) / NS
        return self.stats(self.last_step_ns, window_s)

    def stats(self, t_rel_ns: int, window_s: float) -> Outgoing:
        """Encode this node's statistics for the last window and start a new one."""
        topic, message, seq = self.stats_local(t_rel_ns, window_s)
        data = message if isinstance(message, bytes) else encode_plain(message)
        return topic, data, seq

    def stats_local(self, t_rel_ns: int, window_s: float) -> Local:
        """``stats`` for delivery in process (see ``deliver``): checked, not encoded."""
        late50, late99 = percentiles(self._lateness, (50, 99))
        age50, age99 = percentiles(self._ages, (50, 99))
        (step99,) = percentiles(self._durations, (99,))
        payload = {
            "node": self.node.name,
            "clock": self.clock,
            "steps": self.steps,
            "rate_hz": self._window_steps / window_s,
            "period_hz": self.node.rate,
            "jitter_p50_s": late50,
            "jitter_p99_s": late99,
            "jitter_max_s": float(max(self._lateness, default=0.0)),
            "step_p99_s": step99,
            "age_p50_s": age50,
            "age_p99_s": age99,
            "phase_s": self.phase_s,
            "overruns": self.overruns,
            "rejects": self.rejects.total,
            "reject_detail": self.rejects.detail()[:256],
        }
        self._lateness.clear()
        self._durations.clear()
        self._ages.clear()
        self._window_steps = 0
        seq = self.seq.setdefault(self.stats_topic, 0)
        self.seq[self.stats_topic] = seq + 1
        t_abs = self.epoch_ns + t_rel_ns
        message = self.registry.checked("hil.NodeStats", payload, t_abs, seq)
        if message is None:
            message = self.registry.encode("hil.NodeStats", payload, t_abs, seq)
        return self.stats_topic, message, seq


def _unchecked(payload: dict, t_abs: int, seq: int) -> None:
    """The check of a ``wire_only`` output: none, so it is encoded (``Binding._check``)."""
    return None


def deliver_encoded(
    readers: Sequence[Binding], topic: str, data: bytes, origin: int | None = None
) -> None:
    """Hand encoded bytes (from another process, a Raw output, one that failed its check) to
    ``readers``: the first decodes, each other takes a private copy of what it decoded; a
    rejected message is counted by every reader, as in processes of their own."""
    if not readers:
        return
    message = readers[0].receive(topic, data, origin)
    if len(readers) == 1:
        return
    for reader in readers[1:]:
        if message is None:
            reader.receive(topic, data, origin)
        else:
            reader.accept(topic, private_copy(message), origin)


def deliver(
    topic: str,
    message: dict | bytes,
    seq: int,
    t_abs: int,
    origin: int,
    readers: Sequence[Binding] = (),
    sinks: Sequence[Sink] = (),
) -> bytes | None:
    """Hand one output to the ``readers`` of the same process and to the ``sinks``; return the
    bytes if any were needed.

    ``message`` is what ``step_local``/``stats_local`` returned. A checked message is encoded
    once, only when there is a sink, and never decoded: the first reader keeps it, each other
    reader gets its own copy, so no node can change what another sees. Bytes (a Raw output or
    one that fails its schema) go to the readers as ``deliver_encoded`` hands them.
    """
    if isinstance(message, bytes):
        for sink in sinks:
            sink(topic, message, seq, t_abs, origin)
        deliver_encoded(readers, topic, message, origin)
        return message
    data = None
    if sinks:
        data = encode_plain(message)
        for sink in sinks:
            sink(topic, data, seq, t_abs, origin)
    for i, reader in enumerate(readers):
        reader.accept(topic, message if i == 0 else private_copy(message), origin)
    return data
