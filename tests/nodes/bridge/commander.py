"""A stand-in controller process: publishes ``thrusters/cmd`` at 25 Hz on Zenoh until killed.

Not a node of the run (no liveliness token), so killing it leaves the run going and the bridge's
watchdog, not the orchestrator's shutdown, is what zeroes the thrust.
Usage: python commander.py ENDPOINT F_LEFT F_RIGHT, or ENDPOINT - to read "F_LEFT F_RIGHT"
lines from standard input (starting at zero thrust), each taking over at once.
"""

from __future__ import annotations

import sys
import threading
import time

from runtime import keys, transport
from runtime.codec import Registry

PERIOD_NS = 40_000_000


def command(left: float, right: float) -> dict:
    return {"tau_u": left + right, "tau_r": 0.0, "thrust": [left, right], "failsafe": False}


def follow_stdin(current: list[dict]) -> None:
    for line in sys.stdin:
        left, right = map(float, line.split())
        current[0] = command(left, right)


def main() -> None:
    endpoint = sys.argv[1]
    current = [command(0.0, 0.0) if sys.argv[2] == "-" else command(*map(float, sys.argv[2:4]))]
    if sys.argv[2] == "-":
        threading.Thread(target=follow_stdin, args=(current,), daemon=True).start()
    registry = Registry()
    with transport.client({"listen": [endpoint]}) as session:
        pub = transport.reliable_publisher(session, keys.data("sirene", "thrusters/cmd"))
        seq = 0
        deadline = time.time_ns()
        while True:
            pub.put(registry.encode("auv.ThrusterCmd", current[0], time.time_ns(), seq))
            seq += 1
            deadline += PERIOD_NS
            time.sleep(max(0.0, (deadline - time.time_ns()) / 1e9))


if __name__ == "__main__":
    main()
