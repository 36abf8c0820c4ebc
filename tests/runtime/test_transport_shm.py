"""Zenoh's shared-memory transport is off in the stack's sessions unless ``zenoh.config`` turns
it on: a message over its 3 kB threshold (``viz/scene`` is about 55 kB) then goes over the link,
and no session reserves or maps a 16 MB pool in /dev/shm. Real sessions on loopback, each case
in a fresh process so that what it maps is its own."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

from hil_testkit import REPO, pick_port

EXCHANGE = """
import json, sys, threading
from runtime import transport
section = json.loads(sys.argv[1])
got = threading.Event()
with transport.router(section) as router, transport.client(section) as client:
    sub = router.declare_subscriber("hil/test/viz/scene", lambda sample: got.set())
    pub = transport.reliable_publisher(client, "hil/test/viz/scene")
    for _ in range(50):
        pub.put(b"x" * 60_000)
        if got.wait(0.1):
            break
    maps = open("/proc/self/maps").read()
    print(json.dumps({"received": got.is_set(),
                      "pools": sorted({line.split()[-1] for line in maps.splitlines()
                                       if line.endswith(".zenoh")})}))
"""


def exchange(config: dict) -> dict:
    """In a fresh process: a client sends a 60 kB message to a router's subscriber; what came
    and which Zenoh shared-memory pools the process mapped."""
    endpoint = f"tcp/127.0.0.1:{pick_port()}"
    section = {"listen": [endpoint], "connect": [endpoint], "config": config}
    shm = Path("/dev/shm")
    before = set(shm.glob("*.zenoh"))
    try:
        done = subprocess.run(
            [sys.executable, "-c", EXCHANGE, json.dumps(section)],
            capture_output=True, text=True, timeout=60, cwd=REPO,
        )  # fmt: skip
    finally:  # Zenoh leaves its pools behind when the process ends: 16 MB each
        for pool in set(shm.glob("*.zenoh")) - before:
            pool.unlink(missing_ok=True)
    assert done.returncode == 0, done.stderr
    return json.loads(done.stdout.strip().splitlines()[-1])


def test_a_large_message_goes_over_the_link_and_no_pool_is_mapped():
    off = exchange({})
    assert off == {"received": True, "pools": []}


def test_zenoh_config_can_turn_shared_memory_back_on():
    on = exchange({"transport": {"shared_memory": {"enabled": True}}})
    assert on["received"] and on["pools"], on
