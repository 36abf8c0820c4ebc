"""The ROS 2 bridge node (type ``ros2``): the stack seen and driven from ROS 2 over DDS.

A node like the others: each step (the run's time ``t`` passed in) it sends every new message
of its mapped inputs to ROS 2 as a standard message (nodes/ros2/mapping.py), publishes
``/clock`` with the run's time, and forwards at most one new command from ROS 2 to
``thrusters/cmd``. The rclpy node lives in the same process, spun by a thread of its own, and
is started at the first step, so that loading a stack (``hil acl``, the orchestrator building
every node once) opens no DDS participant.

Commands (``/<vehicle>/wrench_cmd``, WrenchStamped; ``/<vehicle>/thrust_cmd``,
Float64MultiArray) are checked as they arrive: NaN or inf, a wrong length, a value out of
range is dropped, counted on ``ros2/status`` and logged once per burst, and never forwarded.
A command is forwarded once, at the first step after it arrived, and only while its header
stamp is within ``stale`` of the step's time; a command that is not renewed is not repeated,
so the thrusters' watchdog zeroes thrust when the ROS 2 side goes quiet.

DDS runs on wall time, so the bridge runs under ``hil up --clock realtime`` or ``warp=N``
only; lockstep and ``hil sim`` are refused at load (ROS 2 nodes with ``use_sim_time`` follow
``/clock``, which carries the run's time, under any warp).
"""

from __future__ import annotations

import logging
import os
import threading
from collections.abc import Mapping
from typing import Any

from nodes.common import clip_words, number, rate, vehicle_params
from nodes.math import thrusters as thr
from nodes.ros2 import mapping
from runtime.binding import RejectCounter
from runtime.codec import Reject
from runtime.config import parse_clock
from runtime.node import NS, Node, NodeSpec

log = logging.getLogger("hil.ros2")

DROP_REASONS = ("nonfinite", "length", "range", "stale")


def check_clock(stack: Mapping[str, Any]) -> None:
    """Refuse a clock the bridge cannot follow, in one sentence: DDS delivers on wall time."""
    mode = stack.get("clock", {}).get("mode", "lockstep")
    if mode == "inprocess" or parse_clock(mode)[0] != "realtime":
        raise ValueError(
            f"the ros2 bridge exchanges messages with ROS 2 over DDS, on the wall clock, but "
            f"clock.mode is {mode!r}: run it under hil up --clock realtime or --clock warp=N"
        )


class Ros2Bridge(Node):
    """Maps the stack's topics to standard ROS 2 messages and ROS 2 commands to
    ``thrusters/cmd`` (through the controller's allocation and saturation).

    ``thrusters/cmd`` has no nominal rate: it comes once per command from ROS 2, at the ROS 2
    controller's rate. ``ros2/status`` comes at ``status_rate`` on the run's grid.
    """

    PARAMS = {
        "type": "object",
        "properties": {
            "rate": rate(50),
            "node_name": {"type": "string", "maxLength": 100, "default": "auv_hil_bridge"},
            "domain_id": {
                "type": "integer",
                "minimum": 0,
                "maximum": 232,
                "description": "DDS domain (default: ROS_DOMAIN_ID, else 0)",
            },
            "discovery": {
                "type": "string",
                "enum": ["localhost", "subnet", "system_default"],
                "default": "localhost",
                "description": "ROS_AUTOMATIC_DISCOVERY_RANGE of the bridge's participant",
            },
            "stale": number(
                "largest age of a command's header stamp that is still forwarded [s]",
                0.12,
                exclusive_minimum=0,
            ),
            "status_rate": number("ros2/status rate [Hz]", 1, exclusive_minimum=0),
            **mapping.MAPPING_SCHEMA,
        },
    }

    def __init__(self, spec: NodeSpec) -> None:
        super().__init__(spec)
        p = self.params
        check_clock(spec.stack)
        self.declare_rate(p["rate"])
        where = f"nodes.{spec.name}"
        if "/" in p["node_name"]:
            raise ValueError(f"{where}.node_name: {p['node_name']!r}: a ROS 2 node name has no /")
        mapping.resolve_name(p["node_name"], "x", f"{where}.node_name")
        self.routes = mapping.routes(p, spec.vehicle, where)
        for topic in self.routes["out"]:
            self.declare_input(topic, mapping.STACK_TYPES[topic])
        if self.routes["in"]:
            self.declare_output("thrusters/cmd", "auv.ThrusterCmd")
        self.declare_output("ros2/status", "auv.Ros2Status", rate=p["status_rate"])
        model = vehicle_params(spec.stack)
        self.thruster = thr.ThrusterParams(thrust_max=model.thrust_max, arm=model.thruster_arm)
        self.stale_ns = round(p["stale"] * NS)
        # declared state
        self.sent: dict[str, tuple[int, int]] = {}
        """(stamp, seq) of the last message sent to ROS 2, per stack topic."""
        self.counts = dict.fromkeys(("received", "forwarded", "superseded", "published"), 0)
        self.drops = dict.fromkeys(DROP_REASONS, 0)
        self.rejects = RejectCounter(spec.name)
        self.pending: mapping.Command | None = None
        """The newest valid command not yet forwarded (set by the DDS thread)."""
        self.last_forward_ns: int | None = None
        self.state = "waiting"
        self.reason = "no command from ROS 2 yet"
        self.next_status_ns = 0
        self.lock = threading.Lock()
        self.ros: _RosSide | None = None

    # the DDS side: callbacks on the spinning thread ------------------------------------------

    def take(self, topic: str, msg: Any) -> None:
        """A command from ROS 2 (``topic``: thrusters/cmd for the wrench, thrusters/thrust):
        checked now, kept until the next step if valid, else dropped and counted."""
        try:
            command = mapping.FROM_ROS[topic](msg, self.thruster)
        except mapping.Refused as refused:
            self.drop(self.routes["in"][topic].ros_topic, refused.reason, refused.detail)
            return
        with self.lock:
            self.counts["received"] += 1
            if self.pending is not None:
                self.counts["superseded"] += 1
            self.pending = command

    def drop(self, where: str, reason: str, detail: str) -> None:
        with self.lock:
            self.counts["received"] += 1
            self.drops[reason] += 1
            self.rejects.add(where, Reject(reason, detail))

    # the stack side: the step ----------------------------------------------------------------

    def step(self, t: float, inputs: Mapping[str, dict | None]) -> dict[str, dict]:
        t_ns = self.epoch_ns + round(t * NS)
        ros = self.ros
        if ros is None:
            ros = self.ros = _RosSide(self)
        ros.clock(t_ns)
        for topic, route in self.routes["out"].items():
            message = inputs.get(topic)
            if message is None:
                continue
            key = (mapping.stamp_ns(message), message["seq"])
            if self.sent.get(topic) == key:
                continue
            self.sent[topic] = key
            ros.publish(topic, mapping.to_ros(topic, message, route, ros.m))
            self.counts["published"] += 1
        out: dict[str, dict] = {}
        with self.lock:
            command, self.pending = self.pending, None
        if command is not None:
            if command.stamp_ns and t_ns - command.stamp_ns > self.stale_ns:
                age = (t_ns - command.stamp_ns) / NS
                self.drop("thrusters/cmd", "stale", f"command stamped {age:.3f} s before t")
            else:
                out["thrusters/cmd"] = command.payload()
                self.counts["forwarded"] += 1
                self.last_forward_ns = t_ns
        self._judge(t_ns, ros)
        if t_ns >= self.next_status_ns:  # on the grid, and not lost to a skipped step
            every = round(NS / self.params["status_rate"])
            self.next_status_ns = (t_ns // every + 1) * every
            out["ros2/status"] = self._status(t_ns, ros)
        return out

    def _judge(self, t_ns: int, ros: _RosSide) -> None:
        """Update the state (waiting, commanding, silent) and its reason."""
        if self.last_forward_ns is None:
            self.state, self.reason = "waiting", "no command from ROS 2 yet"
        elif t_ns - self.last_forward_ns <= self.stale_ns:
            self.state, self.reason = "commanding", "commands from ROS 2 arrive"
        else:
            age = (t_ns - self.last_forward_ns) / NS
            self.state = "silent"
            self.reason = clip_words(
                f"no command from ROS 2 for {age:.2f} s ({ros.command_publishers()} publishers "
                f"on {', '.join(r.ros_topic for r in self.routes['in'].values())}): thrusters/cmd "
                f"is not repeated, the thrusters' watchdog holds zero thrust"
            )

    def _status(self, t_ns: int, ros: _RosSide) -> dict:
        with self.lock:
            counts, drops = dict(self.counts), dict(self.drops)
        age = -1.0 if self.last_forward_ns is None else (t_ns - self.last_forward_ns) / NS
        return {
            "state": self.state,
            "reason": self.reason,
            **counts,
            "dropped": sum(drops.values()),
            **{f"dropped_{k}": v for k, v in drops.items()},
            "command_publishers": ros.command_publishers(),
            "command_age": min(age, 1e9),
        }

    def close(self) -> None:
        if self.ros is not None:
            self.ros.close()
            self.ros = None


class _RosSide:
    """The rclpy node of a bridge: its own context, publishers, subscriptions, spin thread."""

    def __init__(self, bridge: Ros2Bridge) -> None:
        p = bridge.params
        self.m = mapping.messages()
        import rclpy
        from rclpy.executors import SingleThreadedExecutor
        from rclpy.qos import QoSProfile, ReliabilityPolicy

        def qos(route: mapping.Route) -> QoSProfile:
            reliability = (
                ReliabilityPolicy.RELIABLE if route.reliable else (ReliabilityPolicy.BEST_EFFORT)
            )
            return QoSProfile(depth=route.depth, reliability=reliability)

        if p["discovery"] != "system_default":
            os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = p["discovery"].upper()
        domain = p.get("domain_id")
        if domain is None:
            domain = int(os.environ.get("ROS_DOMAIN_ID", "0") or 0)
        self.context = rclpy.Context()
        rclpy.init(context=self.context, domain_id=domain)
        self.node = rclpy.create_node(p["node_name"], context=self.context)
        self.publishers = {
            topic: self.node.create_publisher(
                mapping.ros_class(mapping.OUT_TYPES[topic], self.m), route.ros_topic, qos(route)
            )
            for topic, route in bridge.routes["out"].items()
        }
        clock = bridge.routes["clock"].get("clock")
        self.clock_pub = (
            self.node.create_publisher(self.m.Clock, clock.ros_topic, qos(clock)) if clock else None
        )
        self.subscriptions = [
            self.node.create_subscription(
                mapping.ros_class(mapping.IN_TYPES[topic], self.m),
                route.ros_topic,
                lambda msg, topic=topic: bridge.take(topic, msg),
                qos(route),
            )
            for topic, route in bridge.routes["in"].items()
        ]
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self.running = True
        self.thread = threading.Thread(target=self._spin, name="ros2-spin", daemon=True)
        self.thread.start()
        log.info(
            "%s: ROS 2 node /%s on domain %d, %d topics out, %d in",
            bridge.name, p["node_name"], domain, len(self.publishers), len(self.subscriptions),
        )  # fmt: skip

    def _spin(self) -> None:
        while self.running and self.context.ok():
            try:
                self.executor.spin_once(timeout_sec=0.05)
            except Exception:  # the context shut down under the spin: the bridge is closing
                if self.running:
                    log.exception("ros2: the spin thread failed")
                return

    def clock(self, t_ns: int) -> None:
        if self.clock_pub is not None:
            self.clock_pub.publish(self.m.Clock(clock=mapping.ros_time(t_ns, self.m)))

    def publish(self, topic: str, msg: Any) -> None:
        self.publishers[topic].publish(msg)

    def command_publishers(self) -> int:
        return sum(s.get_publisher_count() for s in self.subscriptions)

    def close(self) -> None:
        self.running = False
        self.thread.join(timeout=1.0)
        self.executor.shutdown(timeout_sec=0.5)
        self.node.destroy_node()
        if self.context.ok():
            self.context.shutdown()
