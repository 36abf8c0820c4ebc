"""Executor 1: every node in one process, no Zenoh, deterministic. The reference output.

Ticks advance on the stack's base period; at each tick every due node steps, in config order,
and what it publishes is delivered at once (readers only see messages stamped before their t,
so the order of nodes within a tick cannot change the result).
"""

from __future__ import annotations

import logging
from collections.abc import Callable

from runtime.binding import Binding
from runtime.codec import Registry
from runtime.config import Stack
from runtime.executors import EXIT_MISSION_FAILED, EXIT_OK, RunResult
from runtime.mcap_log import McapLog
from runtime.node import NS

log = logging.getLogger("hil.sim")

Progress = Callable[[float], None]


def run(
    stack: Stack,
    duration: float | None = None,
    recorder: McapLog | None = None,
    epoch_ns: int = 0,
    progress: Progress | None = None,
) -> RunResult:
    """Run ``stack`` until a node asks to stop or ``duration`` [s] of run time has passed."""
    registry = Registry(stack.schema_dirs())
    bindings = [Binding(stack.build(name), registry, epoch_ns, "inprocess") for name in stack.nodes]
    readers: dict[str, list[Binding]] = {}
    for binding in bindings:
        for topic in binding.buffers:
            readers.setdefault(topic, []).append(binding)
    types = {topic: port.type for topic, port in stack.topics().items()}
    base = stack.base_period_ns()
    stats_period = round(stack.config["clock"]["stats_period"] * NS)
    end_ns = round(duration * NS) if duration else None
    messages = 0
    t_ns = 0
    stop: tuple[bool, str] | None = None
    next_progress = 0
    try:
        while end_ns is None or t_ns < end_ns:
            for binding in bindings:
                if not binding.is_due(t_ns):
                    continue
                out = binding.step(t_ns)
                if binding.stats_due(t_ns, stats_period):
                    out.append(binding.stats(t_ns, stats_period / NS))
                for topic, data, seq in out:
                    messages += 1
                    targets = readers.get(topic)
                    if targets:
                        message = targets[0].receive(topic, data, binding.origin)
                        for reader in targets[1:]:
                            if message is not None:
                                reader.accept(topic, message, binding.origin)
                    if recorder is not None:
                        t_abs = epoch_ns + t_ns
                        recorder.write(
                            topic, types.get(topic, "hil.NodeStats"), data, t_abs, t_abs, seq
                        )
                if binding.node.stop_request and stop is None:
                    stop = binding.node.stop_request
                    log.info(
                        "%s asked to stop at t=%.2f s: %s", binding.node.name, t_ns / NS, stop[1]
                    )
            if stop is not None:
                break
            if progress is not None and t_ns >= next_progress:
                progress(t_ns / NS)
                next_progress += 10 * NS
            t_ns += base
        for binding in bindings:
            final = binding.final_stats(stats_period)
            if final is not None and recorder is not None:
                topic, data, seq = final
                t_abs = epoch_ns + binding.last_step_ns
                recorder.write(topic, "hil.NodeStats", data, t_abs, t_abs, seq)
    finally:
        for binding in bindings:
            binding.node.close()
    t_end = t_ns / NS
    if stop is None:
        return RunResult(EXIT_OK, f"duration {duration:g} s reached", t_end, messages)
    ok, reason = stop
    return RunResult(EXIT_OK if ok else EXIT_MISSION_FAILED, reason, t_end, messages)
