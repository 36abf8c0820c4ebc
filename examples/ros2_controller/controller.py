"""A ROS 2 controller for the stack, through the ros2 bridge: rclpy and standard messages only.

Not a port of the paper's adaptive law: a simpler one that completes the missions of
``configs/ros2_waypoints.yaml`` (and positioning runs): head for the way-point, surge at U_d
slowed near it and while the heading is off, and a damped heading loop (tau_r from the heading
error and r). It reads ``/<vehicle>/nav/odom`` (nav_msgs/Odometry), ``/<vehicle>/mission/target``
(geometry_msgs/PointStamped) and ``/<vehicle>/mission/status`` (diagnostic_msgs/DiagnosticArray),
and publishes ``/<vehicle>/wrench_cmd`` (geometry_msgs/WrenchStamped: force.x = tau_u [N],
torque.z = tau_r [N m]) at 25 Hz of ROS time. With ``use_sim_time`` (the default here) ROS
time is the run's time on ``/clock``, so the loop follows ``hil up --clock warp=N``.

It commands zero (and says so) while a state, a target or the mission's ``running`` or
``positioning`` state is missing or older than 0.5 s of ROS time. It exits once the mission is
complete or aborted, when ``/clock`` has been silent for 5 s of wall time, or on Ctrl-C
(SIGINT), and prints one JSON line of counts.

    python controller.py [--vehicle sirene] [--U-d 0.5] [--domain-id N]
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
import time

import rclpy
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import PointStamped, WrenchStamped
from nav_msgs.msg import Odometry
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node
from rclpy.parameter import Parameter
from rosgraph_msgs.msg import Clock

RATE_HZ = 25.0
K_PSI, K_R, K_U, SLOW_DOWN = 1500.0, 6000.0, 3000.0, 3.0
STALE_S = 0.5
ACTIVE = ("running", "positioning")


def wrap(angle: float) -> float:
    return math.remainder(angle, math.tau)


def yaw(q) -> float:
    return math.atan2(2.0 * (q.w * q.z + q.x * q.y), 1.0 - 2.0 * (q.y * q.y + q.z * q.z))


def law(x: float, y: float, psi: float, u_r: float, r: float, px: float, py: float, U_d: float):
    """(tau_u [N], tau_r [N m]): heading for (px, py), surge ramped down near it."""
    dx, dy = px - x, py - y
    heading_error = wrap(math.atan2(dy, dx) - psi)
    ramp = min(1.0, math.hypot(dx, dy) / SLOW_DOWN)
    u_d = U_d * ramp * max(0.0, math.cos(heading_error))
    return K_U * (u_d - u_r), K_PSI * heading_error - K_R * r


class WaypointController(Node):
    def __init__(self, vehicle: str, U_d: float) -> None:
        super().__init__(
            "waypoint_controller", parameter_overrides=[Parameter("use_sim_time", value=True)]
        )
        self.U_d = U_d
        self.odom: Odometry | None = None
        self.target: PointStamped | None = None
        self.state, self.state_ns = "", 0
        self.counts = {"steps": 0, "commands": 0, "zero": 0, "odom": 0}
        self.done = ""
        self.last_clock_wall = time.monotonic()
        self.seen_clock = False
        self.create_subscription(Odometry, f"/{vehicle}/nav/odom", self.on_odom, 10)
        self.create_subscription(PointStamped, f"/{vehicle}/mission/target", self.on_target, 10)
        self.create_subscription(DiagnosticArray, f"/{vehicle}/mission/status", self.on_status, 10)
        self.create_subscription(Clock, "/clock", self.on_clock, 1)
        self.pub = self.create_publisher(WrenchStamped, f"/{vehicle}/wrench_cmd", 10)
        self.create_timer(1.0 / RATE_HZ, self.tick)

    def on_odom(self, msg: Odometry) -> None:
        self.odom = msg
        self.counts["odom"] += 1

    def on_target(self, msg: PointStamped) -> None:
        self.target = msg

    def on_status(self, msg: DiagnosticArray) -> None:
        for status in msg.status:
            values = {kv.key: kv.value for kv in status.values}
            self.state = values.get("state", "")
            self.state_ns = msg.header.stamp.sec * 10**9 + msg.header.stamp.nanosec
            if self.state in ("complete", "aborted"):
                self.done = f"{self.state}: {status.message}"

    def on_clock(self, msg: Clock) -> None:
        self.last_clock_wall = time.monotonic()
        self.seen_clock = True

    def fresh(self, stamp) -> bool:
        now = self.get_clock().now().nanoseconds
        return now - (stamp.sec * 10**9 + stamp.nanosec) <= STALE_S * 1e9

    def tick(self) -> None:
        self.counts["steps"] += 1
        msg = WrenchStamped()
        msg.header.stamp = self.get_clock().now().to_msg()
        msg.header.frame_id = f"{self.get_namespace().strip('/') or 'sirene'}/base_link"
        odom, target = self.odom, self.target
        now = self.get_clock().now().nanoseconds
        active = self.state in ACTIVE and now - self.state_ns <= 2.0 * 1e9
        if (
            odom is None
            or target is None
            or not active
            or not (self.fresh(odom.header.stamp) and self.fresh(target.header.stamp))
        ):
            self.counts["zero"] += 1
        else:
            p, t = odom.pose.pose, odom.twist.twist
            tau_u, tau_r = law(
                p.position.x, p.position.y, yaw(p.orientation), t.linear.x, t.angular.z,
                target.point.x, target.point.y, self.U_d,
            )  # fmt: skip
            msg.wrench.force.x, msg.wrench.torque.z = tau_u, tau_r
            self.counts["commands"] += 1
        self.pub.publish(msg)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--vehicle", default="sirene")
    parser.add_argument("--U-d", type=float, default=0.5, dest="U_d", help="surge speed [m/s]")
    parser.add_argument("--domain-id", type=int, default=None)
    args = parser.parse_args()
    os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    rclpy.init(domain_id=args.domain_id)
    node = WaypointController(args.vehicle, args.U_d)
    try:
        while rclpy.ok() and not node.done:
            rclpy.spin_once(node, timeout_sec=0.1)
            if node.seen_clock and time.monotonic() - node.last_clock_wall > 5.0:
                node.done = "the run's /clock stopped"
    except (KeyboardInterrupt, ExternalShutdownException):  # Ctrl-C: rclpy shuts down first
        node.done = "interrupted"
    print(json.dumps({**node.counts, "done": node.done}), flush=True)
    node.destroy_node()
    rclpy.try_shutdown()
    return 0


if __name__ == "__main__":
    sys.exit(main())
