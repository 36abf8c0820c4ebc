"""``hil export RUN.mcap --ros2 OUT``: a run recorded by ``hil sim`` becomes a rosbag2 (MCAP
storage) written by rosbags; every message of the bag is read back and decoded by real rclpy
(``rclpy.serialization.deserialize_message``, no DDS involved) and compared with the source
run: values, header stamps and bag times."""

from __future__ import annotations

import importlib
import json
import math

import pytest
from hil_testkit import read_mcap, run_hil
from rclpy.serialization import deserialize_message
from rosbags.rosbag2 import Reader

from nodes.ros2.mapping import quaternion_yaw

NS = 1_000_000_000


def ros_class(type_name: str) -> type:
    package, _, name = type_name.split("/")
    return getattr(importlib.import_module(f"{package}.msg"), name)


@pytest.fixture(scope="module")
def exported(tmp_path_factory):
    folder = tmp_path_factory.mktemp("export")
    record, bag = folder / "run.mcap", folder / "bag"
    sim = run_hil("sim", "positioning_current", "--duration", "12", "--record", str(record),
                  "--quiet", cwd=folder)  # fmt: skip
    assert sim.returncode in (0, 2), sim.stderr
    done = run_hil("export", str(record), "--ros2", str(bag), cwd=folder)
    assert done.returncode == 0, done.stderr
    decoded: dict[str, list] = {}
    with Reader(bag) as reader:
        for connection, timestamp, raw in reader.messages():
            msg = deserialize_message(raw, ros_class(connection.msgtype))
            decoded.setdefault(connection.topic, []).append((timestamp, msg))
    assert "storage_identifier: mcap" in (bag / "metadata.yaml").read_text()
    assert [p.suffix for p in bag.iterdir() if p.name != "metadata.yaml"] == [".mcap"]
    return read_mcap(record), decoded, done.stdout


def stamp_ns(message: dict) -> int:
    return message["stamp"]["sec"] * NS + message["stamp"]["nsec"]


def header_ns(msg) -> int:
    return msg.header.stamp.sec * NS + msg.header.stamp.nanosec


def test_every_mapped_topic_is_in_the_bag_with_every_message(exported):
    rec, bag, text = exported
    expected = {
        "/sirene/nav/odom": "nav/state", "/sirene/truth/odom": "truth/state",
        "/sirene/sensors/imu": "sensors/gyro", "/sirene/sensors/heading": "sensors/heading",
        "/sirene/sensors/velocity": "sensors/velocity",
        "/sirene/sensors/position": "sensors/position", "/sirene/nav/current": "nav/current",
        "/sirene/mission/target": "mission/target", "/sirene/mission/status": "mission/status",
        "/sirene/bridge/status": "bridge/status", "/sirene/wrench_cmd": "thrusters/cmd",
    }  # fmt: skip
    for ros_topic, topic in expected.items():
        source = list(rec.decoded(topic))
        assert source, topic
        assert len(bag[ros_topic]) == len(source), (ros_topic, text)
        for (timestamp, msg), message in zip(bag[ros_topic], source, strict=True):
            assert timestamp == stamp_ns(message) == header_ns(msg)


def test_odometry_carries_the_runs_values(exported):
    rec, bag, _ = exported
    for topic, ros_topic in (
        ("nav/state", "/sirene/nav/odom"),
        ("truth/state", "/sirene/truth/odom"),
    ):
        for (_, msg), m in zip(bag[ros_topic], rec.decoded(topic), strict=True):
            p, q, t = msg.pose.pose.position, msg.pose.pose.orientation, msg.twist.twist
            assert (p.x, p.y) == (m["x"], m["y"])
            yaw = quaternion_yaw(q.x, q.y, q.z, q.w)
            assert abs(math.remainder(yaw - m["psi"], math.tau)) < 1e-12
            assert (t.linear.x, t.linear.y, t.angular.z) == (m["u_r"], m["v_r"], m["r"])
            assert (msg.header.frame_id, msg.child_frame_id) == ("sirene/odom", "sirene/base_link")


def test_sensors_commands_and_status_carry_the_runs_values(exported):
    rec, bag, _ = exported
    for (_, msg), m in zip(bag["/sirene/sensors/imu"], rec.decoded("sensors/gyro"), strict=True):
        assert msg.angular_velocity.z == m["r"]
    pairs = zip(bag["/sirene/sensors/position"], rec.decoded("sensors/position"), strict=True)
    for (_, msg), m in pairs:
        assert (msg.point.x, msg.point.y) == (m["x"], m["y"])
    for (_, msg), m in zip(bag["/sirene/nav/current"], rec.decoded("nav/current"), strict=True):
        assert (msg.vector.x, msg.vector.y) == (m["vcx"], m["vcy"])
    for (_, msg), m in zip(bag["/sirene/wrench_cmd"], rec.decoded("thrusters/cmd"), strict=True):
        assert (msg.wrench.force.x, msg.wrench.torque.z) == (m["tau_u"], m["tau_r"])
    pairs = zip(bag["/sirene/mission/status"], rec.decoded("mission/status"), strict=True)
    for (_, msg), m in pairs:
        (status,) = msg.status
        values = {kv.key: kv.value for kv in status.values}
        assert values["state"] == m["state"] and status.message == m["reason"]
        assert json.loads(values["distance"]) == m["distance"]


def test_an_existing_output_is_refused_in_one_sentence(tmp_path, exported):
    (tmp_path / "bag").mkdir()
    done = run_hil("export", "nothing.mcap", "--ros2", str(tmp_path / "bag"), cwd=tmp_path)
    assert done.returncode == 1
    assert done.stderr.strip().count("\n") == 0 and "exists" in done.stderr
