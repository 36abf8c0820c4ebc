"""The ROS 2 mapping: the stack's messages as standard ROS 2 messages, and ROS 2 commands back.

Pure functions over the message classes of the ROS 2 wheels (nav_msgs, geometry_msgs,
sensor_msgs, std_msgs, diagnostic_msgs, rosgraph_msgs), with no DDS: a message class is plain
Python, so each conversion is tested with a fixed stamp and no node. The module imports the
message packages when first used (``messages()``), so that a stack without a ``ros2`` node,
or ``hil acl``, never needs the ``ros2`` extra.

Frames (docs/ros2.md): the paper's horizontal frame (x, y, psi, with psi counter-clockwise
from x and a positive tau_r turning the nose to port, nodes/math/thrusters.py) is right-handed
with z up, so it is REP 103's ENU when x points east: ``<vehicle>/odom`` is that frame and
``<vehicle>/base_link`` is the body's FLU (x forward, y to port, z up). No sign changes.
"""

from __future__ import annotations

import math
import re
from collections.abc import Mapping
from dataclasses import dataclass
from types import SimpleNamespace
from typing import Any

from nodes.math import thrusters as thr

NS = 1_000_000_000

OUT_TYPES = {
    "nav/state": "nav_msgs/msg/Odometry",
    "truth/state": "nav_msgs/msg/Odometry",
    "sensors/gyro": "sensor_msgs/msg/Imu",
    "sensors/heading": "sensor_msgs/msg/Imu",
    "sensors/velocity": "geometry_msgs/msg/TwistStamped",
    "sensors/position": "geometry_msgs/msg/PointStamped",
    "nav/current": "geometry_msgs/msg/Vector3Stamped",
    "mission/target": "geometry_msgs/msg/PointStamped",
    "mission/status": "diagnostic_msgs/msg/DiagnosticArray",
    "bridge/status": "diagnostic_msgs/msg/DiagnosticArray",
}
"""Each stack topic the bridge sends to ROS 2, and the one standard message it becomes."""

IN_TYPES = {
    "thrusters/cmd": "geometry_msgs/msg/WrenchStamped",
    "thrusters/thrust": "std_msgs/msg/Float64MultiArray",
}
"""The two commands the bridge takes from ROS 2 (both become ``thrusters/cmd``)."""

STACK_TYPES = {
    "nav/state": "auv.NavState",
    "truth/state": "auv.TruthState",
    "sensors/gyro": "auv.Gyro",
    "sensors/heading": "auv.Heading",
    "sensors/velocity": "auv.Velocity",
    "sensors/position": "auv.Position",
    "nav/current": "auv.Current",
    "mission/target": "auv.MissionTarget",
    "mission/status": "auv.MissionStatus",
    "bridge/status": "auv.BridgeStatus",
}

# the defaults: (ROS 2 topic relative to /<vehicle>/, frame, child frame)
DEFAULT_OUT = {
    "nav/state": ("nav/odom", "odom", "base_link"),
    "truth/state": ("truth/odom", "odom", "base_link"),
    "sensors/gyro": ("sensors/imu", "base_link", ""),
    "sensors/heading": ("sensors/heading", "base_link", ""),
    "sensors/velocity": ("sensors/velocity", "base_link", ""),
    "sensors/position": ("sensors/position", "odom", ""),
    "nav/current": ("nav/current", "odom", ""),
    "mission/target": ("mission/target", "odom", ""),
    "mission/status": ("mission/status", "", ""),
    "bridge/status": ("bridge/status", "", ""),
}
DEFAULT_IN = {"thrusters/cmd": "wrench_cmd", "thrusters/thrust": "thrust_cmd"}

_NAME = re.compile(r"^/?[A-Za-z][A-Za-z0-9_]*(/[A-Za-z][A-Za-z0-9_]*)*$")
"""A ROS 2 topic or frame name: tokens of letters, digits and underscores, starting with a
letter, separated by single slashes (rcl's rules, less the ``~`` and ``{}`` substitutions)."""

QOS_SCHEMA = {
    "type": "object",
    "default": {},
    "properties": {
        "depth": {"type": "integer", "minimum": 1, "maximum": 1000, "default": 10},
        "reliability": {
            "type": "string",
            "enum": ["reliable", "best_effort"],
            "default": "reliable",
        },
    },
}


def _entry(topic: str, frame: str, child: str) -> dict:
    props: dict[str, Any] = {
        "enabled": {"type": "boolean", "default": True},
        "topic": {
            "type": "string",
            "maxLength": 200,
            "default": topic,
            "description": "ROS 2 topic; a relative name is under /<vehicle>/",
        },
        "qos": {**QOS_SCHEMA, "default": {}},
    }
    if frame:
        props["frame"] = {
            "type": "string",
            "maxLength": 200,
            "default": frame,
            "description": "header.frame_id; a relative name is prefixed <vehicle>/",
        }
    if child:
        props["child_frame"] = {"type": "string", "maxLength": 200, "default": child}
    return {"type": "object", "default": {}, "properties": props}


MAPPING_SCHEMA = {
    "out": {
        "type": "object",
        "default": {},
        "description": "stack topic -> ROS 2 topic, frames and QoS (the message type is fixed)",
        "properties": {t: _entry(*DEFAULT_OUT[t]) for t in OUT_TYPES},
    },
    "in": {
        "type": "object",
        "default": {},
        "description": "commands from ROS 2: WrenchStamped and per-thruster Float64MultiArray",
        "properties": {t: _entry(DEFAULT_IN[t], "", "") for t in IN_TYPES},
    },
    "clock": {
        "type": "object",
        "default": {},
        "description": "/clock (rosgraph_msgs/Clock) carrying the run's time, every step",
        "properties": {
            "enabled": {"type": "boolean", "default": True},
            "topic": {"type": "string", "maxLength": 200, "default": "/clock"},
            "qos": {**QOS_SCHEMA, "default": {"depth": 1}},
        },
    },
}


@dataclass(frozen=True)
class Route:
    """One mapped topic: stack topic, absolute ROS 2 name, frames, QoS depth and reliability."""

    topic: str
    ros_topic: str
    frame: str
    child_frame: str
    depth: int
    reliable: bool


def resolve_name(name: str, vehicle: str, where: str) -> str:
    """``name`` made absolute under ``/<vehicle>/`` unless it starts with ``/``; refused with
    ``where`` unless it is a legal ROS 2 name."""
    if not _NAME.match(name):
        raise ValueError(f"{where}: {name!r} is not a ROS 2 name (letters, digits, _ and /)")
    return name if name.startswith("/") else f"/{vehicle}/{name}"


def resolve_frame(frame: str, vehicle: str, where: str) -> str:
    """A frame id: ``<vehicle>/<frame>`` for a relative one, the name without ``/`` else."""
    if not _NAME.match(frame):
        raise ValueError(f"{where}: {frame!r} is not a frame name (letters, digits, _ and /)")
    return frame[1:] if frame.startswith("/") else f"{vehicle}/{frame}"


def routes(params: Mapping[str, Any], vehicle: str, where: str) -> dict[str, dict[str, Route]]:
    """The enabled routes of a checked config section, by direction (out, in, clock)."""
    out: dict[str, dict[str, Route]] = {"out": {}, "in": {}, "clock": {}}
    for direction in ("out", "in", "clock"):
        section = params[direction]
        items = {"clock": section}.items() if direction == "clock" else section.items()
        for topic, entry in items:
            if not entry["enabled"]:
                continue
            here = f"{where}.{direction}" + ("" if direction == "clock" else f".{topic}")
            frame = entry.get("frame", "")
            child = entry.get("child_frame", "")
            out[direction][topic] = Route(
                topic,
                resolve_name(entry["topic"], vehicle, f"{here}.topic"),
                resolve_frame(frame, vehicle, f"{here}.frame") if frame else "",
                resolve_frame(child, vehicle, f"{here}.child_frame") if child else "",
                entry["qos"]["depth"],
                entry["qos"]["reliability"] == "reliable",
            )
    return out


def messages() -> SimpleNamespace:
    """The ROS 2 message classes the mapping uses (imported here: the ``ros2`` extra)."""
    try:
        from builtin_interfaces.msg import Time
        from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
        from geometry_msgs.msg import PointStamped, TwistStamped, Vector3Stamped, WrenchStamped
        from nav_msgs.msg import Odometry
        from rosgraph_msgs.msg import Clock
        from sensor_msgs.msg import Imu
        from std_msgs.msg import Float64MultiArray
    except ImportError as error:
        raise ImportError(
            f"the ros2 node needs ROS 2's wheels ({error}): pip install 'auv-hil[ros2]'"
        ) from None
    return SimpleNamespace(**{c.__name__: c for c in (
        Time, DiagnosticArray, DiagnosticStatus, KeyValue, PointStamped, TwistStamped,
        Vector3Stamped, WrenchStamped, Odometry, Clock, Imu, Float64MultiArray,
    )})  # fmt: skip


def ros_time(stamp_ns: int, m: SimpleNamespace) -> Any:
    """builtin_interfaces/Time of an absolute stamp [ns]."""
    return m.Time(sec=stamp_ns // NS, nanosec=stamp_ns % NS)


def stamp_ns(message: Mapping[str, Any]) -> int:
    """The absolute stamp [ns] of a stack message."""
    return message["stamp"]["sec"] * NS + message["stamp"]["nsec"]


def yaw_quaternion(psi: float) -> tuple[float, float, float, float]:
    """(x, y, z, w) of a rotation by psi [rad] about z (the body's heading in ENU)."""
    return 0.0, 0.0, math.sin(0.5 * psi), math.cos(0.5 * psi)


def quaternion_yaw(x: float, y: float, z: float, w: float) -> float:
    """The yaw [rad] of a quaternion (the inverse of ``yaw_quaternion`` for rotations about z)."""
    return math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))


def _header(msg: Any, message: Mapping[str, Any], route: Route, m: SimpleNamespace) -> None:
    msg.header.stamp = ros_time(stamp_ns(message), m)
    msg.header.frame_id = route.frame


def _orientation(target: Any, psi: float) -> None:
    target.x, target.y, target.z, target.w = yaw_quaternion(psi)


def to_odometry(message: Mapping[str, Any], route: Route, m: SimpleNamespace) -> Any:
    """nav/state or truth/state -> nav_msgs/Odometry: pose (x, y, yaw psi) in the odom frame,
    twist (u_r, v_r, r) in base_link. The twist is relative to the water, as in the paper."""
    msg = m.Odometry()
    _header(msg, message, route, m)
    msg.child_frame_id = route.child_frame
    msg.pose.pose.position.x = float(message["x"])
    msg.pose.pose.position.y = float(message["y"])
    _orientation(msg.pose.pose.orientation, float(message["psi"]))
    msg.twist.twist.linear.x = float(message["u_r"])
    msg.twist.twist.linear.y = float(message["v_r"])
    msg.twist.twist.angular.z = float(message["r"])
    return msg


def to_imu(message: Mapping[str, Any], route: Route, m: SimpleNamespace) -> Any:
    """sensors/gyro (angular_velocity.z = r) or sensors/heading (orientation from psi) ->
    sensor_msgs/Imu; what a message does not carry has covariance[0] = -1 (REP 145)."""
    msg = m.Imu()
    _header(msg, message, route, m)
    msg.linear_acceleration_covariance[0] = -1.0
    if "r" in message:
        msg.angular_velocity.z = float(message["r"])
        msg.orientation_covariance[0] = -1.0
    else:
        _orientation(msg.orientation, float(message["psi"]))
        msg.angular_velocity_covariance[0] = -1.0
    return msg


def to_twist(message: Mapping[str, Any], route: Route, m: SimpleNamespace) -> Any:
    """sensors/velocity -> geometry_msgs/TwistStamped (u_r, v_r in base_link)."""
    msg = m.TwistStamped()
    _header(msg, message, route, m)
    msg.twist.linear.x = float(message["u_r"])
    msg.twist.linear.y = float(message["v_r"])
    return msg


def to_point(message: Mapping[str, Any], route: Route, m: SimpleNamespace) -> Any:
    """sensors/position (x, y) or mission/target (p_sigma) -> geometry_msgs/PointStamped."""
    msg = m.PointStamped()
    _header(msg, message, route, m)
    x, y = message["p_sigma"] if "p_sigma" in message else (message["x"], message["y"])
    msg.point.x, msg.point.y = float(x), float(y)
    return msg


def to_vector(message: Mapping[str, Any], route: Route, m: SimpleNamespace) -> Any:
    """nav/current -> geometry_msgs/Vector3Stamped (v^cx, v^cy) [m/s] in the odom frame."""
    msg = m.Vector3Stamped()
    _header(msg, message, route, m)
    msg.vector.x, msg.vector.y = float(message["vcx"]), float(message["vcy"])
    return msg


DIAGNOSTIC_LEVELS = {
    "running": 0, "positioning": 0, "complete": 0, "armed": 0,
    "idle": 1, "disarmed": 1, "arming": 1, "failsafe": 2, "aborted": 2,
    "disconnected": 2, "estop": 2,
}  # fmt: skip
"""DiagnosticStatus level of each state: OK 0, WARN 1, ERROR 2."""


def to_diagnostics(message: Mapping[str, Any], route: Route, m: SimpleNamespace) -> Any:
    """mission/status or bridge/status -> diagnostic_msgs/DiagnosticArray of one status: name
    ``<topic>``, level by state, message the reason, every scalar field as a key-value."""
    msg = m.DiagnosticArray()
    msg.header.stamp = ros_time(stamp_ns(message), m)
    state = str(message.get("state", ""))
    status = m.DiagnosticStatus(
        level=DIAGNOSTIC_LEVELS.get(state, 1).to_bytes(1, "little"),
        name=route.topic,
        message=str(message.get("reason", "")),
        hardware_id=route.ros_topic.split("/")[1],
    )
    status.values = [
        m.KeyValue(key=key, value=_text(value))
        for key, value in message.items()
        if key not in ("stamp",) and not isinstance(value, dict | list)
    ]
    msg.status = [status]
    return msg


def _text(value: Any) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    return str(value)


CONVERTERS = {
    "nav_msgs/msg/Odometry": to_odometry,
    "sensor_msgs/msg/Imu": to_imu,
    "geometry_msgs/msg/TwistStamped": to_twist,
    "geometry_msgs/msg/PointStamped": to_point,
    "geometry_msgs/msg/Vector3Stamped": to_vector,
    "diagnostic_msgs/msg/DiagnosticArray": to_diagnostics,
}


def to_ros(topic: str, message: Mapping[str, Any], route: Route, m: SimpleNamespace) -> Any:
    """The ROS 2 message of the stack message ``message`` on ``topic``."""
    return CONVERTERS[OUT_TYPES[topic]](message, route, m)


def ros_class(type_name: str, m: SimpleNamespace) -> type:
    """The message class of ``pkg/msg/Name``."""
    return getattr(m, type_name.rsplit("/", 1)[1])


@dataclass(frozen=True)
class Command:
    """A command from ROS 2 checked and turned into ``thrusters/cmd`` fields.

    ``stamp_ns`` is the header's stamp (0 when the message has none: Float64MultiArray).
    """

    tau_u: float
    tau_r: float
    thrust: tuple[float, float]
    stamp_ns: int = 0

    def payload(self) -> dict:
        return {
            "tau_u": self.tau_u,
            "tau_r": self.tau_r,
            "thrust": list(self.thrust),
            "failsafe": False,
        }


class Refused(ValueError):
    """A ROS 2 command that is not forwarded: ``reason`` (nonfinite, length, range) and why."""

    def __init__(self, reason: str, detail: str) -> None:
        super().__init__(f"{reason}: {detail}")
        self.reason = reason
        self.detail = detail


def from_wrench(msg: Any, params: thr.ThrusterParams) -> Command:
    """WrenchStamped (force.x = tau_u [N], torque.z = tau_r [N m]) -> the command, through the
    allocation and saturation of the paper's controller (``thr.deliverable``).

    The other four components are what an underactuated pair cannot make: they must be finite
    and are otherwise ignored. A wrench beyond what the pair can make at all (|tau_u| > 2
    F_max, |tau_r| > 2 arm F_max) is refused, not saturated: such a number is a fault upstream.
    """
    force, torque = msg.wrench.force, msg.wrench.torque
    values = (force.x, force.y, force.z, torque.x, torque.y, torque.z)
    if not all(math.isfinite(v) for v in values):
        raise Refused("nonfinite", f"wrench {values}")
    tau_u, tau_r = float(force.x), float(torque.z)
    if abs(tau_u) > 2.0 * params.thrust_max:
        raise Refused("range", f"force.x {tau_u} N beyond +-{2.0 * params.thrust_max} N")
    r_max = 2.0 * params.arm * params.thrust_max
    if abs(tau_r) > r_max:
        raise Refused("range", f"torque.z {tau_r} N m beyond +-{r_max} N m")
    F_l, F_r, tau_u, tau_r = thr.deliverable(tau_u, tau_r, params)
    stamp = msg.header.stamp.sec * NS + msg.header.stamp.nanosec
    return Command(tau_u, tau_r, (F_l, F_r), stamp)


def from_thrust(msg: Any, params: thr.ThrusterParams) -> Command:
    """Float64MultiArray [left, right] [N] -> the command; each within +-thrust_max."""
    data = [float(v) for v in msg.data]
    if len(data) != 2:
        raise Refused("length", f"{len(data)} thrusts, expected 2 (left, right)")
    if not all(math.isfinite(v) for v in data):
        raise Refused("nonfinite", f"thrust {data}")
    if any(abs(v) > params.thrust_max for v in data):
        raise Refused("range", f"thrust {data} beyond +-{params.thrust_max} N")
    tau_u, tau_r = thr.forces_to_tau(data[0], data[1], params)
    return Command(tau_u, tau_r, (data[0], data[1]))


FROM_ROS = {"thrusters/cmd": from_wrench, "thrusters/thrust": from_thrust}
