"""Executor 3: real time over Zenoh (also warped): a process steps on absolute deadlines
``epoch + k * base / warp`` (drift-free, never sleep(period)), where ``base`` is the greatest
common divisor of its nodes' periods; at each deadline its due nodes step one after the other in
config order (the order of ``hil sim``), in one thread, so nodes of one process never contend
for the interpreter. Each node measures its own lateness against the deadline; ticks a process
had to skip are counted as overruns of every node that was due in them."""

from __future__ import annotations

import math
import time

from runtime.executors import EXIT_OK
from runtime.node import NS
from runtime.process import ProcessHost, query_info


def due_in(first: int, count: int, every: int) -> int:
    """How many of the ticks ``first .. first + count - 1`` are multiples of ``every``."""
    return (first + count - 1) // every - (first - 1) // every if count > 0 else 0


def serve(host: ProcessHost) -> None:
    """Step the process's nodes on their deadlines until the process is told to stop."""
    bindings = host.bindings
    warp = float(host.info["warp"])
    epoch_wall = int(host.info["epoch_wall_ns"])
    base = math.gcd(*(b.period_ns for b in bindings))
    every = [b.period_ns // base for b in bindings]
    wall_base = base / warp
    now = time.time_ns()
    k = max(0, int(-(-(now - epoch_wall) * warp // base))) if now > epoch_wall else 0
    while not host.stop.is_set():
        deadline = epoch_wall + k * wall_base
        delay = (deadline - time.time_ns()) / NS
        if delay > 0 and host.stop.wait(delay):
            break
        for binding, n in zip(bindings, every, strict=True):
            if k % n:
                continue
            lateness = (time.time_ns() - deadline) / NS
            host.step(binding, int(k * base), lateness)
            node = binding.node
            if node.stop_request:
                ok, reason = node.stop_request
                node.stop_request = None
                host.request_stop(node.name, ok, reason)
        k += 1
        behind = (time.time_ns() - (epoch_wall + k * wall_base)) / wall_base
        if behind >= 1:
            skipped = int(behind)
            for binding, n in zip(bindings, every, strict=True):
                binding.overruns += due_in(k, skipped, n)
            k += skipped


def run(host: ProcessHost) -> int:
    """Say ready, wait for the epoch, run the process's nodes until told to stop."""
    host.declare_tokens()
    timeout = host.stack.config["clock"]["start_timeout"]
    host.info = query_info(host.session, host.vehicle, until_started=True, timeout=timeout)
    for binding in host.bindings:
        binding.epoch_ns = int(host.info["epoch_ns"])
    serve(host)
    host.final_ack()
    return EXIT_OK
