"""One process of a stack on Zenoh, as ``hil node`` runs it: connect, ask the orchestrator for
the clock, and hand the process's nodes (a ``ProcessHost``) to the executor that clock names.

The host (runtime/process.py) is what the executors drive, and the executors
(runtime/executors/lockstep.py, realtime.py) import it; the choice between them lives here,
so neither the host nor an executor imports the other's room.
"""

from __future__ import annotations

import signal

from runtime import transport
from runtime.config import Stack
from runtime.executors import lockstep, realtime
from runtime.process import ProcessHost, query_info


def run_process(stack: Stack, name: str, nodes: list[str], connect: list[str] | None = None) -> int:
    """Entry point of ``hil node``: connect, wait for the clock, serve until stopped."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    with transport.client(stack.config["zenoh"], connect) as session:
        timeout = stack.config["clock"]["start_timeout"]
        info = query_info(session, stack.vehicle, until_started=False, timeout=timeout)
        host = ProcessHost(stack, name, nodes, session, info)
        signal.signal(signal.SIGTERM, lambda signum, frame: host.halt())
        try:
            if info["mode"] == "lockstep":
                return lockstep.run(host)
            return realtime.run(host)
        finally:
            host.close()
