"""Hosts on one machine for the tests: network namespaces joined by a veth pair on a private
/30, nothing else reachable (the ``pair`` fixture of tests/runtime/conftest.py builds one)."""

from __future__ import annotations

import os
import shutil
import signal
import subprocess
from dataclasses import dataclass


def skip_reason() -> str | None:
    """Why namespaces cannot be made here (not root, no iproute2), or None."""
    if os.geteuid() != 0:
        return "needs root (ip netns, veth)"
    if shutil.which("ip") is None:
        return "needs iproute2 (the ip command)"
    probe = subprocess.run(["ip", "netns", "list"], capture_output=True, text=True)
    if probe.returncode != 0:
        return f"ip netns does not work here: {probe.stderr.strip()}"
    return None


def ip(*args: str) -> None:
    """Run ``ip ARGS``; fail the test with its stderr if it fails."""
    done = subprocess.run(["ip", *args], capture_output=True, text=True)
    assert done.returncode == 0, f"ip {' '.join(args)}: {done.stderr}"


@dataclass
class Pair:
    """Two namespaces joined by a veth pair on a private /30, nothing else reachable."""

    a: str
    b: str
    veth_a: str
    veth_b: str
    addr_a: str
    addr_b: str

    def cut(self) -> None:
        ip("-n", self.b, "link", "set", self.veth_b, "down")

    def restore(self) -> None:
        ip("-n", self.b, "link", "set", self.veth_b, "up")


def remove(ns: str) -> None:
    """Kill what still runs in ``ns`` (only processes this test started there), delete it."""
    pids = subprocess.run(["ip", "netns", "pids", ns], capture_output=True, text=True)
    for pid in pids.stdout.split():
        try:
            os.kill(int(pid), signal.SIGKILL)
        except (ProcessLookupError, ValueError):
            pass
    subprocess.run(["ip", "netns", "del", ns], capture_output=True)


def make_pair(a: str, b: str, net: str) -> Pair:
    """Namespaces ``a`` and ``b`` joined by a veth pair on the /30 at ``net``; the caller
    removes them (``remove``), pass or fail."""
    base, last = net.rsplit(".", 1)
    p = Pair(a=a, b=b, veth_a=f"v{a}", veth_b=f"v{b}", addr_a=f"{base}.{int(last) + 1}",
             addr_b=f"{base}.{int(last) + 2}")  # fmt: skip
    ip("netns", "add", p.a)
    ip("netns", "add", p.b)
    ip("link", "add", p.veth_a, "netns", p.a, "type", "veth", "peer", "name", p.veth_b,
       "netns", p.b)  # fmt: skip
    ip("-n", p.a, "addr", "add", f"{p.addr_a}/30", "dev", p.veth_a)
    ip("-n", p.b, "addr", "add", f"{p.addr_b}/30", "dev", p.veth_b)
    for ns, dev in ((p.a, p.veth_a), (p.b, p.veth_b)):
        ip("-n", ns, "link", "set", "lo", "up")
        ip("-n", ns, "link", "set", dev, "up")
    return p
