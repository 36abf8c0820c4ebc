"""Executor 1: every node in one process, no Zenoh, deterministic. The reference output.

Ticks advance on the stack's base period; at each tick every due node steps, in config order,
and what it publishes is delivered at once (readers only see messages stamped before their t,
so the order of nodes within a tick cannot change the result). Delivery is
``binding.deliver``'s: no reader decodes, and a message is encoded only for the recorder. For
a checked message (the common case) it is done here in line, with what one thread allows: the
message goes straight into each reader's input buffer (no lock, nobody waits on one) and,
encoded, into the tick's batch for ``McapLog.write_many``; bytes (a Raw output, or one that
failed its check) go through ``deliver``, whose sink puts them in the same batch, in order.
"""

from __future__ import annotations

import logging
import time
from collections.abc import Callable

from runtime.binding import Binding, InputBuffer, Sink, deliver
from runtime.codec import Registry, encode_plain, private_copy
from runtime.config import Stack
from runtime.executors import EXIT_MISSION_FAILED, EXIT_OK, RunResult
from runtime.mcap_log import Record, RunLog
from runtime.node import NS

log = logging.getLogger("hil.sim")

Progress = Callable[[float], None]

PROGRESS_EVERY_S = 10.0
"""Run time between two calls of the progress callback [s], by default."""


def run(
    stack: Stack,
    duration: float | None = None,
    recorder: RunLog | None = None,
    epoch_ns: int = 0,
    progress: Progress | None = None,
    progress_every: float = PROGRESS_EVERY_S,
) -> RunResult:
    """Run ``stack`` until a node asks to stop or ``duration`` [s] of run time has passed;
    ``progress`` is called with the run time [s] at its start and every ``progress_every`` [s].
    ``details["timing"]`` gives the wall time of building the nodes and of stepping them [s]."""
    begin = time.perf_counter()
    registry = Registry(stack.schema_dirs())
    bindings = [Binding(stack.build(name), registry, epoch_ns, "inprocess") for name in stack.nodes]
    readers: dict[str, list[Binding]] = {}
    for binding in bindings:
        for topic in binding.buffers:
            readers.setdefault(topic, []).append(binding)
    inboxes: dict[str, list[InputBuffer]] = {
        topic: [reader.buffers[topic] for reader in group] for topic, group in readers.items()
    }
    types = {topic: port.type for topic, port in stack.topics().items()}
    type_of = types.get
    sinks: list[Sink] = []
    batch: list[Record] | None = None
    """This tick's messages for the recorder, written at the end of the tick in one call."""
    if recorder is not None:
        batch = []
        keep = batch.append

        def record(topic: str, data: bytes, seq: int, t_abs: int, origin: int) -> None:
            keep((topic, type_of(topic, "hil.NodeStats"), data, t_abs, t_abs, seq))

        sinks.append(record)
    base = stack.base_period_ns()
    stats_period = round(stack.config["clock"]["stats_period"] * NS)
    stats_window = stats_period / NS
    end_ns = round(duration * NS) if duration else None
    messages = 0
    t_ns = 0
    stop: tuple[bool, str] | None = None
    next_progress = 0
    progress_every_ns = max(1, round(progress_every * NS))
    nobody: list[Binding] = []
    built = time.perf_counter()
    try:
        while end_ns is None or t_ns < end_ns:
            t_abs = epoch_ns + t_ns
            for binding in bindings:
                if t_ns % binding.period_ns:
                    continue
                out = binding.step_local(t_ns)
                if binding.stats_due(t_ns, stats_period):
                    out.append(binding.stats_local(t_ns, stats_window))
                origin = binding.origin
                for topic, message, seq in out:
                    if isinstance(message, bytes):
                        group = readers.get(topic, nobody)
                        deliver(topic, message, seq, t_abs, origin, group, sinks)
                        continue
                    if batch is not None:
                        data = encode_plain(message)
                        keep((topic, type_of(topic, "hil.NodeStats"), data, t_abs, t_abs, seq))
                    inbox = inboxes.get(topic)
                    if inbox:
                        inbox[0].push(message, origin, t_abs)
                        for buffer in inbox[1:]:
                            buffer.push(private_copy(message), origin, t_abs)
                messages += len(out)
                if binding.node.stop_request and stop is None:
                    stop = binding.node.stop_request
                    log.info(
                        "%s asked to stop at t=%.2f s: %s", binding.node.name, t_ns / NS, stop[1]
                    )
            if batch:
                done = batch.copy()  # cleared first: a failed write is not written again
                batch.clear()
                recorder.write_many(done)  # type: ignore[union-attr]
            if stop is not None:
                break
            if progress is not None and t_ns >= next_progress:
                progress(t_ns / NS)
                next_progress += progress_every_ns
            t_ns += base
        for binding in bindings:
            final = binding.final_stats(stats_period)
            if final is not None and recorder is not None:
                topic, data, seq = final
                t_abs = epoch_ns + binding.last_step_ns
                recorder.write(topic, "hil.NodeStats", data, t_abs, t_abs, seq)
    finally:
        if batch:  # a step raised mid-tick: what the tick published so far is recorded
            recorder.write_many(batch)  # type: ignore[union-attr]
        for binding in bindings:
            binding.node.close()
    t_end = t_ns / NS
    timing = {"build_s": built - begin, "stepping_s": time.perf_counter() - built}
    if stop is None:
        reason, code = f"duration {duration:g} s reached", EXIT_OK
    else:
        reason, code = stop[1], EXIT_OK if stop[0] else EXIT_MISSION_FAILED
    return RunResult(code, reason, t_end, messages, {"timing": timing})
