"""One run of a stack with its ros2 bridge and the example ROS 2 controller, inside a
loopback-only network namespace (DDS discovery never leaves the machine):

    unshare -n sh -c 'ip link set lo up && exec python ros2_scenario.py STACK --out r.json ...'

Starts ``hil up STACK --clock warp=N --record RUN.mcap`` and
``examples/ros2_controller/controller.py`` as two processes, and, in this process, an rclpy
node that watches ``/clock`` and, as asked, kills the controller (SIGKILL) once the run's
clock passes ``--kill-at`` seconds and, with ``--restart-at``, starts a new controller process
once the clock passes that (the first one killed), or floods the bridge with garbage commands
(NaN and inf wrenches, wrenches out of range, thrust arrays of the wrong length or out of
range) from ``--garbage-from`` seconds on. Waits for matching (publisher and subscription
counts), never for a fixed time. Writes one JSON object: the exit codes and outputs of the
processes, the run time of the kill and of the restart, the garbage sent by kind (in all, and
as it went).

A restarted controller is still running when ``hil up`` ends (its mission is not over): it is
stopped with SIGINT, as Ctrl-C would, and prints its counts.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import rclpy
from geometry_msgs.msg import WrenchStamped
from rosgraph_msgs.msg import Clock
from std_msgs.msg import Float64MultiArray

ROOT = Path(__file__).resolve().parents[2]
CONTROLLER = ROOT / "examples" / "ros2_controller" / "controller.py"
NS = 1_000_000_000


def in_private_network() -> bool:
    """True inside a network namespace whose only interface is the loopback."""
    return [name for _, name in socket.if_nameindex()] == ["lo"]


def hil() -> list[str]:
    script = Path(sys.executable).with_name("hil")
    return [str(script)] if script.exists() else [sys.executable, "-m", "runtime.cli"]


def garbage(k: int) -> tuple[str, object]:
    """The k-th garbage command: (kind, message), cycling through five kinds."""
    kind = ("nan", "inf", "range", "length", "thrust_range")[k % 5]
    if kind in ("length", "thrust_range"):
        data = [1.0, 2.0, 3.0] if kind == "length" else [0.0, 1e6]
        return kind, Float64MultiArray(data=data)
    msg = WrenchStamped()
    msg.wrench.force.x = {"nan": math.nan, "inf": 1.0, "range": 1e9}[kind]
    msg.wrench.torque.z = {"nan": 0.0, "inf": math.inf, "range": 0.0}[kind]
    return kind, msg


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("stack")
    parser.add_argument("--out", type=Path, required=True)
    parser.add_argument("--record", type=Path, required=True)
    parser.add_argument("--warp", type=float, default=4.0)
    parser.add_argument("--vehicle", default="sirene")
    parser.add_argument("--kill-at", type=float, default=None, help="run time [s]")
    parser.add_argument("--restart-at", type=float, default=None, help="run time [s]")
    parser.add_argument("--garbage-from", type=float, default=None, help="run time [s]")
    parser.add_argument("--garbage-every", type=int, default=1, help="per /clock message")
    args = parser.parse_args()
    if not in_private_network():
        parser.error("run inside `unshare -n` with lo up (DDS stays on loopback)")
    os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    up_log = args.out.with_suffix(".up.log").open("w+")
    ctl_log = args.out.with_suffix(".controller.log").open("w+")
    up = subprocess.Popen(
        [*hil(), "up", args.stack, "--clock", f"warp={args.warp:g}", "--record", str(args.record)],
        stdout=up_log, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL, text=True,
    )  # fmt: skip

    def start_controller() -> subprocess.Popen:
        return subprocess.Popen(
            [sys.executable, str(CONTROLLER), "--vehicle", args.vehicle],
            stdout=subprocess.PIPE, stderr=ctl_log, stdin=subprocess.DEVNULL, text=True,
        )  # fmt: skip

    controller = start_controller()
    restarted: subprocess.Popen | None = None
    rclpy.init()
    node = rclpy.create_node("ros2_scenario")
    clock = {"ns": 0, "first_ns": 0, "ticks": 0}

    def on_clock(msg: Clock) -> None:
        clock["ns"] = msg.clock.sec * NS + msg.clock.nanosec
        clock["first_ns"] = clock["first_ns"] or clock["ns"]
        clock["ticks"] += 1

    node.create_subscription(Clock, "/clock", on_clock, 10)
    wrenches = node.create_publisher(WrenchStamped, f"/{args.vehicle}/wrench_cmd", 100)
    thrusts = node.create_publisher(Float64MultiArray, f"/{args.vehicle}/thrust_cmd", 100)
    sent: dict[str, int] = {}
    series: list[tuple[int, dict[str, int]]] = []
    """(the run's clock [ns], garbage sent so far by kind) after each burst."""
    killed_at = restarted_at = None
    seen_ticks = 0
    while up.poll() is None:
        rclpy.spin_once(node, timeout_sec=0.05)
        if not clock["first_ns"]:
            continue
        t = (clock["ns"] - clock["first_ns"]) / NS
        if args.kill_at is not None and killed_at is None and t >= args.kill_at:
            controller.send_signal(signal.SIGKILL)
            killed_at = clock["ns"]
        restart = args.restart_at is not None and killed_at is not None and restarted is None
        if restart and t >= args.restart_at:
            restarted, restarted_at = start_controller(), clock["ns"]
        flooding = args.garbage_from is not None and t >= args.garbage_from
        if flooding and wrenches.get_subscription_count() and thrusts.get_subscription_count():
            while seen_ticks < clock["ticks"]:  # a burst for every /clock message
                seen_ticks += 1
                for _ in range(args.garbage_every):
                    kind, msg = garbage(sum(sent.values()))
                    (thrusts if isinstance(msg, Float64MultiArray) else wrenches).publish(msg)
                    sent[kind] = sent.get(kind, 0) + 1
                series.append((clock["ns"], dict(sent)))
    up_log.seek(0)
    up_text = up_log.read()
    deadline = time.monotonic() + 30.0
    while controller.poll() is None and time.monotonic() < deadline:
        time.sleep(0.1)
    if controller.poll() is None:
        controller.kill()
    out, _ = controller.communicate()
    again = ""
    if restarted is not None:
        restarted.send_signal(signal.SIGINT)
        try:
            again, _ = restarted.communicate(timeout=30.0)
        except subprocess.TimeoutExpired:
            restarted.kill()
            again, _ = restarted.communicate()
    ctl_log.seek(0)
    err = ctl_log.read()
    node.destroy_node()
    rclpy.try_shutdown()
    result = {
        "up_code": up.returncode,
        "up": up_text,
        "controller_code": controller.returncode,
        "controller": out.strip().splitlines()[-1] if out.strip() else "",
        "controller_stderr": err[-2000:],
        "killed_at_ns": killed_at,
        "restarted_at_ns": restarted_at,
        "restarted_code": None if restarted is None else restarted.returncode,
        "restarted": again.strip().splitlines()[-1] if again.strip() else "",
        "garbage": sent,
        "garbage_series": series,
    }
    args.out.write_text(json.dumps(result, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
