"""A stand-in controller process: publishes ``thrusters/cmd`` at 25 Hz on Zenoh until killed.

Not a node of the run (no liveliness token), so killing it leaves the run going and the bridge's
watchdog, not the orchestrator's shutdown, is what zeroes the thrust.
Usage: python commander.py ENDPOINT F_LEFT F_RIGHT
"""

from __future__ import annotations

import sys
import time

from runtime import keys, transport
from runtime.codec import Registry

PERIOD_NS = 40_000_000


def main() -> None:
    endpoint, left, right = sys.argv[1], float(sys.argv[2]), float(sys.argv[3])
    registry = Registry()
    with transport.client({"listen": [endpoint]}) as session:
        pub = transport.reliable_publisher(session, keys.data("sirene", "thrusters/cmd"))
        payload = {"tau_u": left + right, "tau_r": 0.0, "thrust": [left, right], "failsafe": False}
        seq = 0
        deadline = time.time_ns()
        while True:
            pub.put(registry.encode("auv.ThrusterCmd", payload, time.time_ns(), seq))
            seq += 1
            deadline += PERIOD_NS
            time.sleep(max(0.0, (deadline - time.time_ns()) / 1e9))


if __name__ == "__main__":
    main()
