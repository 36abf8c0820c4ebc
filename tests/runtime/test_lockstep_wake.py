"""A lockstep process told to stop while it is blocked on a marker that never comes closes its
Zenoh session cleanly: no wake-up sample is put on the session while it is being closed (Zenoh
refuses to close a session another thread is using: "Already borrowed", which made the nodes
of a run whose node was killed end with a bug and no final acknowledgement)."""

from __future__ import annotations

import threading
import time

from hil_testkit import DEMO

from runtime import keys, transport
from runtime.config import load
from runtime.executors import EXIT_OK
from runtime.executors import lockstep as lockstep_mod
from runtime.process import ProcessHost

ROUNDS = 60
HALTERS = 4
"""Threads told to stop the process at once (the stop callback, SIGTERM, the watchdog)."""


def serve_blocked_sink(endpoint: str, results: list, ready: threading.Event) -> None:
    """Run the sink alone, as ``hil node`` does; its filter never says it stepped."""
    stack = load(DEMO)
    info = {"mode": "lockstep", "warp": 0.0, "epoch_ns": 0, "started": True}
    try:
        with transport.client({"listen": [endpoint]}, connect=[endpoint]) as session:
            host = ProcessHost(stack, "sink", ["sink"], session, info)
            results.append(host)
            ready.set()
            results.append(lockstep_mod.Lockstep(host).run())
    except BaseException as error:  # what the thread's owner must see
        results.append(error)
    finally:
        ready.set()


def test_a_stop_while_blocked_never_races_the_session_close(monkeypatch):
    monkeypatch.setattr(lockstep_mod, "NUDGE_S", 0.0005)  # the watchdog nudges all the time
    endpoint = transport.free_local_endpoint()
    with transport.router({"listen": [endpoint]}) as router:
        acks = router.declare_subscriber(keys.ack("demo", "sink"), lambda sample: None)
        for _ in range(ROUNDS):
            results: list = []
            ready = threading.Event()
            thread = threading.Thread(target=serve_blocked_sink, args=(endpoint, results, ready))
            thread.start()
            assert ready.wait(20)
            host = results[0]
            assert isinstance(host, ProcessHost), results
            time.sleep(0.02)  # blocked on the filter's inbox, nudged by the watchdog
            halters = [threading.Thread(target=host.halt) for _ in range(HALTERS)]
            for halter in halters:
                halter.start()
            for halter in halters:
                halter.join()
            thread.join(20)
            assert not thread.is_alive()
            assert results[1:] == [EXIT_OK], results
        acks.undeclare()
