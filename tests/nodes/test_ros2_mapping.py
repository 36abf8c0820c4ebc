"""The ROS 2 mapping as pure functions over the real message classes of the ROS 2 wheels
(no DDS, no node): values, frames and the yaw quaternion; commands refused for NaN/inf, wrong
length and range, and the allowed ones through the controller's allocation and saturation;
the mapping's config checked at load with key paths; lockstep and hil sim refused."""

from __future__ import annotations

import math

import pytest
from geometry_msgs.msg import WrenchStamped
from hil_testkit import run_hil
from std_msgs.msg import Float64MultiArray

from nodes.math import thrusters as thr
from nodes.ros2 import mapping
from runtime.config import ConfigError, find_stack, from_dict, load

M = mapping.messages()
PAIR = thr.ThrusterParams(thrust_max=1500.0, arm=0.6)
STAMP = {"sec": 12, "nsec": 340_000_000}


def route(topic: str) -> mapping.Route:
    stack = load(find_stack("ros2_waypoints"))
    return stack.nodes["controller"].routes["out"][topic]


def test_nav_state_becomes_odometry_in_enu_odom_and_flu_base_link():
    nav = {"stamp": STAMP, "seq": 3, "x": 1.5, "y": -2.0, "psi": 2.5, "u_r": 0.4, "v_r": -0.1,
           "r": 0.02}  # fmt: skip
    r = route("nav/state")
    assert (r.ros_topic, r.frame, r.child_frame) == ("/sirene/nav/odom", "sirene/odom",
                                                     "sirene/base_link")  # fmt: skip
    msg = mapping.to_ros("nav/state", nav, r, M)
    assert (msg.header.stamp.sec, msg.header.stamp.nanosec) == (12, 340_000_000)
    assert (msg.pose.pose.position.x, msg.pose.pose.position.y) == (1.5, -2.0)
    q = msg.pose.pose.orientation
    assert mapping.quaternion_yaw(q.x, q.y, q.z, q.w) == pytest.approx(2.5, abs=1e-12)
    assert (q.x, q.y) == (0.0, 0.0) and q.z == pytest.approx(math.sin(1.25))
    t = msg.twist.twist
    assert (t.linear.x, t.linear.y, t.angular.z) == (0.4, -0.1, 0.02)


def test_sensors_current_target_and_status_map_to_standard_messages():
    gyro = mapping.to_ros("sensors/gyro", {"stamp": STAMP, "seq": 0, "r": -0.3},
                          route("sensors/gyro"), M)  # fmt: skip
    assert gyro.angular_velocity.z == -0.3 and gyro.orientation_covariance[0] == -1.0
    heading = mapping.to_ros("sensors/heading", {"stamp": STAMP, "seq": 0, "psi": -1.0},
                             route("sensors/heading"), M)  # fmt: skip
    o = heading.orientation
    assert mapping.quaternion_yaw(o.x, o.y, o.z, o.w) == pytest.approx(-1.0)
    assert heading.angular_velocity_covariance[0] == -1.0
    vel = mapping.to_ros("sensors/velocity", {"stamp": STAMP, "seq": 0, "u_r": 0.5, "v_r": 0.1},
                         route("sensors/velocity"), M)  # fmt: skip
    assert (vel.twist.linear.x, vel.twist.linear.y) == (0.5, 0.1)
    assert vel.header.frame_id == "sirene/base_link"
    target = {"stamp": STAMP, "seq": 0, "sigma": 1, "n": 2, "p_sigma": [50.0, -3.0],
              "epsilon": 5.0, "mode": "transit", "U_d": 0.5}  # fmt: skip
    point = mapping.to_ros("mission/target", target, route("mission/target"), M)
    assert (point.point.x, point.point.y, point.header.frame_id) == (50.0, -3.0, "sirene/odom")
    status = {"stamp": STAMP, "seq": 0, "state": "failsafe", "reason": "controller: stale",
              "sigma": 0, "distance": 7.5, "reached": []}  # fmt: skip
    diag = mapping.to_ros("mission/status", status, route("mission/status"), M)
    (one,) = diag.status
    assert one.level == b"\x02" and one.message == "controller: stale"
    assert {kv.key: kv.value for kv in one.values}["distance"] == "7.5"


def wrench(fx: float, tz: float, **other: float) -> WrenchStamped:
    msg = WrenchStamped()
    msg.wrench.force.x, msg.wrench.torque.z = fx, tz
    for name, value in other.items():
        part, axis = name.split("_")
        setattr(getattr(msg.wrench, part), axis, value)
    msg.header.stamp.sec, msg.header.stamp.nanosec = 5, 1
    return msg


def test_a_wrench_goes_through_the_controllers_allocation_and_saturation():
    cmd = mapping.from_wrench(wrench(2000.0, 800.0), PAIR)
    F_l, F_r, tau_u, tau_r = thr.deliverable(2000.0, 800.0, PAIR)
    assert cmd.thrust == (F_l, F_r) and (cmd.tau_u, cmd.tau_r) == (tau_u, tau_r)
    assert max(abs(F_l), abs(F_r)) == 1500.0  # saturated, as the controller's command is
    assert cmd.stamp_ns == 5 * 10**9 + 1
    assert cmd.payload() == {"tau_u": tau_u, "tau_r": tau_r, "thrust": [F_l, F_r],
                             "failsafe": False}  # fmt: skip


@pytest.mark.parametrize(
    ("msg", "reason"),
    [
        (wrench(math.nan, 0.0), "nonfinite"),
        (wrench(0.0, math.inf), "nonfinite"),
        (wrench(10.0, 0.0, force_y=math.nan), "nonfinite"),
        (wrench(3000.1, 0.0), "range"),
        (wrench(0.0, -1800.1), "range"),
    ],
)
def test_a_bad_wrench_is_refused_with_its_reason(msg, reason):
    with pytest.raises(mapping.Refused) as refused:
        mapping.from_wrench(msg, PAIR)
    assert refused.value.reason == reason


@pytest.mark.parametrize(
    ("data", "reason"),
    [([1.0], "length"), ([1.0, 2.0, 3.0], "length"), ([math.nan, 0.0], "nonfinite"),
     ([0.0, 1500.5], "range")],
)  # fmt: skip
def test_a_bad_thrust_array_is_refused_with_its_reason(data, reason):
    with pytest.raises(mapping.Refused) as refused:
        mapping.from_thrust(Float64MultiArray(data=data), PAIR)
    assert refused.value.reason == reason


def test_a_thrust_array_maps_to_tau_by_the_thrusters_forward_map():
    cmd = mapping.from_thrust(Float64MultiArray(data=[100.0, -200.0]), PAIR)
    assert cmd.thrust == (100.0, -200.0)
    assert (cmd.tau_u, cmd.tau_r) == thr.forces_to_tau(100.0, -200.0, PAIR)
    assert cmd.stamp_ns == 0


def stack(**bridge: object) -> dict:
    return {
        "name": "t",
        "clock": {"mode": "realtime"},
        "nodes": {"ros2": {"type": "ros2", **bridge}},
    }


@pytest.mark.parametrize(
    ("section", "message"),
    [
        ({"out": {"nav/state": {"topic": "nav odom"}}},
         "nodes.ros2.out.nav/state.topic: 'nav odom' is not a ROS 2 name"),
        ({"out": {"nav/state": {"qos": {"depth": 0}}}}, "nodes.ros2.out.nav/state.qos.depth"),
        ({"out": {"nav/state": {"qos": {"reliability": "sometimes"}}}},
         "nodes.ros2.out.nav/state.qos.reliability"),
        ({"out": {"nav/stat": {}}}, "nodes.ros2.out.nav/stat"),
        ({"in": {"thrusters/cmd": {"frame": "x"}}}, "nodes.ros2.in.thrusters/cmd.frame"),
        ({"node_name": "a/b"}, "nodes.ros2.node_name: 'a/b': a ROS 2 node name has no /"),
        ({"out": {"truth/state": {"child_frame": "9x"}}},
         "nodes.ros2.out.truth/state.child_frame: '9x' is not a frame name"),
    ],
)  # fmt: skip
def test_the_mapping_is_checked_at_load_with_key_paths(section, message):
    with pytest.raises(ConfigError) as error:
        from_dict(stack(**section))
    assert str(error.value).startswith(message), error.value


def test_the_defaults_and_an_absolute_override():
    s = from_dict(stack(out={"nav/state": {"topic": "/odom", "frame": "/map"}}))
    routes = s.nodes["ros2"].routes
    assert routes["out"]["nav/state"].ros_topic == "/odom"
    assert routes["out"]["nav/state"].frame == "map"
    assert routes["out"]["truth/state"].ros_topic == "/sirene/truth/odom"
    assert routes["in"]["thrusters/cmd"].ros_topic == "/sirene/wrench_cmd"
    assert routes["in"]["thrusters/thrust"].ros_topic == "/sirene/thrust_cmd"
    assert routes["clock"]["clock"].ros_topic == "/clock"
    assert routes["out"]["nav/state"].depth == 10 and routes["out"]["nav/state"].reliable


def test_lockstep_is_refused_at_load_in_one_sentence():
    with pytest.raises(ConfigError) as error:
        from_dict({**stack(), "clock": {"mode": "lockstep"}})
    text = str(error.value)
    assert "clock.mode is 'lockstep'" in text and "--clock realtime" in text
    assert "\n" not in text


@pytest.mark.parametrize("command", [("sim",), ("up", "--clock", "lockstep")])
def test_hil_sim_and_lockstep_refuse_the_shipped_stack_with_one_line(tmp_path, command):
    done = run_hil(command[0], "ros2_waypoints", *command[1:], cwd=tmp_path, timeout=60)
    assert done.returncode != 0
    lines = done.stderr.strip().splitlines()
    assert len(lines) == 1 and "the ros2 bridge exchanges messages with ROS 2" in lines[0], lines


def test_warp_is_accepted():
    s = from_dict({**stack(), "clock": {"mode": "warp=8"}})
    assert "ros2" in s.nodes


def test_the_acl_lets_the_bridges_identity_put_only_the_topics_it_owns():
    from runtime import acl

    policy = acl.policy(load(find_stack("ros2_waypoints")))
    bridge = acl.allowed_puts(policy, "controller")  # the process that hosts the bridge
    for topic in ("thrusters/cmd", "ros2/status", "stats/controller"):
        assert acl.may_put(bridge, f"hil/sirene/{topic}"), topic
    for topic in ("nav/state", "mission/status", "control/debug", "thrusters/state"):
        assert not acl.may_put(bridge, f"hil/sirene/{topic}"), topic
    assert not acl.may_put(bridge, "hil/sirene/@clock/ack/plant")


def test_the_example_controller_imports_rclpy_standard_messages_and_the_standard_library():
    import ast
    import sys
    from pathlib import Path

    source = Path(__file__).resolve().parents[2] / "examples" / "ros2_controller" / "controller.py"
    tree = ast.parse(source.read_text())
    roots = {a.name.split(".")[0] for n in ast.walk(tree) if isinstance(n, ast.Import)
             for a in n.names}  # fmt: skip
    roots |= {n.module.split(".")[0] for n in ast.walk(tree)
              if isinstance(n, ast.ImportFrom) and n.module}  # fmt: skip
    ros = {"rclpy", "nav_msgs", "geometry_msgs", "diagnostic_msgs", "rosgraph_msgs"}
    others = roots - ros - set(sys.stdlib_module_names) - {"__future__"}
    assert not others, others
