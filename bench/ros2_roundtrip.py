"""Round trip nav/state -> ROS 2 controller -> thrusters/cmd through the ros2 bridge, at 50 Hz.

Runs ``hil up`` of ``configs/ros2_waypoints.yaml`` under ``--clock realtime`` and, in this
process, an rclpy node that answers each ``/<vehicle>/nav/odom`` with a WrenchStamped whose
force.x encodes the odometry's stamp (its milliseconds modulo 2,000: unique over 2 s of a
50 Hz stream, and passed exactly through the allocation and saturation); a Zenoh session of
this process sees ``nav/state`` arrive and the ``thrusters/cmd`` that answers it, so the round
trip is measured on one clock: the router -> bridge -> DDS -> controller -> DDS -> the bridge's
next step -> the router. Prints its median, p99 and count, the bridge process's CPU, and, for
comparison, the data age the in-stack controller reports (``stats/controller``, age_p50/p99)
in a run of ``waypoints_current`` of the same length.

DDS stays on loopback: the script re-executes itself inside ``unshare -n`` (as root) with only
``lo`` up. Not part of the test suite.

    python bench/ros2_roundtrip.py [--duration 100] [--json]
"""

from __future__ import annotations

import argparse
import json
import os
import socket
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

from _common import ROOT, _label, bare_config, free_port, load_text, pct, process_tree, say

NS = 1_000_000_000
CODE_MS = 2000


def in_private_network() -> bool:
    return [name for _, name in socket.if_nameindex()] == ["lo"]


def hil() -> list[str]:
    script = Path(sys.executable).with_name("hil")
    return [str(script)] if script.exists() else [sys.executable, "-m", "runtime.cli"]


def cpu_s(pid: int) -> float:
    """User + system CPU time of a process so far [s]."""
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def node_pid(process: str, parent: int) -> int | None:
    """The pid of the ``hil node --process PROCESS`` that ``hil up`` (``parent``) started:
    its fork server's child, named by its title (runtime/forkserver.py)."""
    return next((pid for pid in process_tree(parent)[1:] if _label(pid) == process), None)


def stack(folder: Path, base: str, port: int, duration: float) -> Path:
    path = folder / f"{base}.yaml"
    path.write_text(
        f"extends: {base}\n"
        f"clock: {{mode: realtime, duration: {duration}}}\n"
        f'zenoh: {{listen: ["tcp/127.0.0.1:{port}"]}}\n'
    )
    return path


def zenoh_session(port: int):
    import zenoh

    return zenoh.open(bare_config("client", connect=f"tcp/127.0.0.1:{port}"))


def stamp_of(payload: bytes) -> tuple[int, dict]:
    message = json.loads(payload)
    return message["stamp"]["sec"] * NS + message["stamp"]["nsec"], message


def ros2_run(folder: Path, duration: float) -> dict:
    import rclpy
    from geometry_msgs.msg import WrenchStamped
    from nav_msgs.msg import Odometry

    port = free_port()
    config = stack(folder, "ros2_waypoints", port, duration)
    up = subprocess.Popen([*hil(), "up", str(config), "--no-record"], stdout=subprocess.DEVNULL,
                          stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL)  # fmt: skip
    say("ros2 run: hil up", config.name)
    rclpy.init()
    node = rclpy.create_node("roundtrip_echo")
    pub = node.create_publisher(WrenchStamped, "/sirene/wrench_cmd", 10)

    def echo(odom: Odometry) -> None:
        msg = WrenchStamped()
        msg.header.stamp = odom.header.stamp
        stamp = odom.header.stamp.sec * NS + odom.header.stamp.nanosec
        msg.wrench.force.x = float((stamp // 1_000_000) % CODE_MS)
        pub.publish(msg)

    node.create_subscription(Odometry, "/sirene/nav/odom", echo, 10)
    spin = threading.Thread(target=rclpy.spin, args=(node,), daemon=True)
    spin.start()
    arrivals: dict[int, int] = {}
    trips: list[float] = []
    lock = threading.Lock()

    def on_nav(sample) -> None:
        now = time.time_ns()
        stamp, _ = stamp_of(sample.payload.to_bytes())
        with lock:
            arrivals[(stamp // 1_000_000) % CODE_MS] = now

    def on_cmd(sample) -> None:
        now = time.time_ns()
        _, message = stamp_of(sample.payload.to_bytes())
        code = round(message["tau_u"])
        with lock:
            sent = arrivals.pop(code, None)
        if sent is not None:
            trips.append((now - sent) / NS)

    session = None
    deadline = time.monotonic() + 60
    while session is None and time.monotonic() < deadline:
        try:
            session = zenoh_session(port)
        except Exception:
            time.sleep(0.2)
    subs = [
        session.declare_subscriber("hil/sirene/nav/state", on_nav),
        session.declare_subscriber("hil/sirene/thrusters/cmd", on_cmd),
    ]
    pid = None
    while pid is None and up.poll() is None:
        pid = node_pid("controller", up.pid)
        time.sleep(0.1)
    if pid is None:
        raise SystemExit(f"hil up ended early (exit {up.returncode})")
    say("bridge process", pid)
    cpu0, wall0 = cpu_s(pid), time.monotonic()
    cpu1, wall1 = cpu0, wall0
    while up.poll() is None:
        time.sleep(0.2)
        try:
            cpu1, wall1 = cpu_s(pid), time.monotonic()
        except OSError:
            break
    say("ros2 run: done,", len(trips), "round trips")
    for sub in subs:
        sub.undeclare()
    session.close()
    node.destroy_node()
    rclpy.shutdown()
    spin.join(timeout=2.0)
    return {"trips": trips, "bridge_cpu_pct": 100.0 * (cpu1 - cpu0) / (wall1 - wall0)}


def in_stack_run(folder: Path, duration: float) -> dict:
    port = free_port()
    config = stack(folder, "waypoints_current", port, duration)
    up = subprocess.Popen([*hil(), "up", str(config), "--no-record"], stdout=subprocess.DEVNULL,
                          stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL)  # fmt: skip
    ages: list[tuple[float, float]] = []
    session = None
    deadline = time.monotonic() + 60
    while session is None and time.monotonic() < deadline:
        try:
            session = zenoh_session(port)
        except Exception:
            time.sleep(0.2)

    def on_stats(sample) -> None:
        _, message = stamp_of(sample.payload.to_bytes())
        if message.get("age_p99_s"):
            ages.append((message["age_p50_s"], message["age_p99_s"]))

    say("in-stack run: hil up", config.name)
    sub = session.declare_subscriber("hil/sirene/stats/controller", on_stats)
    up.wait()
    sub.undeclare()
    session.close()
    return {"ages": ages}


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--duration", type=float, default=100.0, help="run time of each run [s]")
    parser.add_argument("--json", action="store_true", help="print the figures as JSON")
    args = parser.parse_args()
    if not in_private_network():
        argv = " ".join(f"'{a}'" for a in [sys.executable, *sys.argv])
        return subprocess.call(["unshare", "-n", "sh", "-c", f"ip link set lo up && exec {argv}"])
    os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    load_before = load_text()
    with tempfile.TemporaryDirectory() as tmp:
        ros = ros2_run(Path(tmp), args.duration)
        ours = in_stack_run(Path(tmp), args.duration)
    trips = ros["trips"]
    ages = ours["ages"][1:]  # the first window holds the start
    figures = {
        "samples": len(trips),
        "roundtrip_p50_ms": round(1e3 * pct(trips, 50), 2),
        "roundtrip_p99_ms": round(1e3 * pct(trips, 99), 2),
        "bridge_cpu_pct": round(ros["bridge_cpu_pct"], 1),
        "in_stack_age_p50_ms": round(1e3 * sorted(a[0] for a in ages)[len(ages) // 2], 2),
        "in_stack_age_p99_ms": round(1e3 * max(a[1] for a in ages), 2),
        "load_before": load_before,
        "load_after": load_text(),
    }
    if args.json:
        print(json.dumps(figures))
        return 0
    print("ROS 2 round trip nav/state -> ROS 2 controller -> thrusters/cmd (50 Hz, realtime)")
    for key, value in figures.items():
        print(f"  {key:22s} {value}")
    return 0


if __name__ == "__main__":
    sys.path.insert(0, str(ROOT))
    sys.exit(main())
