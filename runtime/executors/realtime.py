"""Executor 3: real time over Zenoh (also warped): every node of a process steps in a thread of
its own on absolute deadlines ``epoch + k * period / warp`` (drift-free, never sleep(period)),
measures its lateness and counts the steps it had to skip as overruns."""

from __future__ import annotations

import threading
import time

from runtime.binding import Binding
from runtime.executors import EXIT_OK
from runtime.node import NS
from runtime.process import ProcessHost, query_info


def serve(host: ProcessHost, binding: Binding) -> None:
    """Step one node on its deadlines until the process is told to stop."""
    node = binding.node
    warp = float(host.info["warp"])
    epoch_wall = int(host.info["epoch_wall_ns"])
    period = binding.period_ns
    wall_period = period / warp
    now = time.time_ns()
    k = max(0, -(-(now - epoch_wall) * warp // period)) if now > epoch_wall else 0
    while not host.stop.is_set():
        deadline = epoch_wall + k * wall_period
        delay = (deadline - time.time_ns()) / NS
        if delay > 0 and host.stop.wait(delay):
            break
        lateness = (time.time_ns() - deadline) / NS
        host.step(binding, int(k * period), lateness)
        if node.stop_request:
            ok, reason = node.stop_request
            node.stop_request = None
            host.request_stop(node.name, ok, reason)
        k += 1
        behind = (time.time_ns() - (epoch_wall + k * wall_period)) / wall_period
        if behind >= 1:
            skipped = int(behind)
            binding.overruns += skipped
            k += skipped


def run(host: ProcessHost) -> int:
    """Say ready, wait for the epoch, run every node of the process until told to stop."""
    host.declare_tokens()
    timeout = host.stack.config["clock"]["start_timeout"]
    host.info = query_info(host.session, host.vehicle, until_started=True, timeout=timeout)
    for binding in host.bindings:
        binding.epoch_ns = int(host.info["epoch_ns"])
    if len(host.bindings) == 1:
        serve(host, host.bindings[0])
    else:
        failures: list[BaseException] = []

        def guarded(binding: Binding) -> None:
            try:
                serve(host, binding)
            except BaseException as error:  # a node's bug ends its process, as it would alone
                failures.append(error)
                host.halt()

        threads = [
            threading.Thread(target=guarded, args=(b,), name=b.node.name, daemon=True)
            for b in host.bindings
        ]
        for thread in threads:
            thread.start()
        for thread in threads:
            thread.join()
        if failures:
            raise failures[0]
    host.final_ack()
    return EXIT_OK
