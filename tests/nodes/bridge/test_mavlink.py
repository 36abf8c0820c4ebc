"""The MAVLink backend against an ArduSub-like peer on UDP loopback."""

from __future__ import annotations

import socket
import time

import pytest
from ardusub_peer import ArduSubPeer
from bridge_kit import Driver, bridge_stack

from nodes.bridge.thrustmap import ThrustMap

MAP = ThrustMap.from_config({"map": "t200", "scale": 30.0})


def free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as sock:
        sock.bind(("127.0.0.1", 0))
        return sock.getsockname()[1]


def test_arm_override_matching_the_map_and_disarm_at_shutdown():
    port = free_udp_port()
    driver = Driver(bridge_stack("mavlink", mavlink={"connection": f"udpin:127.0.0.1:{port}"}))
    peer = ArduSubPeer(port)
    thrust = [300.0, -450.0]
    try:
        driver.run(0.6, lambda d: d.command(thrust))
        status = driver.status()
        assert status["connected"] and status["state"] == "disarmed", status
        assert peer.events("arm") == []
        assert peer.gcs_heartbeats >= 1
        overrides = peer.events("override")
        assert overrides and all(v[:2] == [1500, 1500] for v in overrides)  # disarmed: neutral
        assert all(set(v[2:8]) == {65535} for v in overrides)  # other channels left alone

        driver.arm()
        state = driver.run(1.0, lambda d: d.command(thrust))["thrusters/state"]
        assert peer.events("arm") == [1.0] and peer.armed
        assert driver.status()["state"] == "armed"
        expected = [MAP.setpoint(F, "pwm") for F in thrust]
        assert peer.events("override")[-1][:2] == expected
        # thrusters/state from SERVO_OUTPUT_RAW through the inverse map (1 µs ~ 8 N here)
        assert state["thrust"] == pytest.approx(thrust, abs=8.0)
    finally:
        driver.close()
        time.sleep(0.3)
        peer.close()
    kinds = [kind for _, kind, _ in peer.log]
    assert kinds[-1] == "disarm" and not peer.armed  # disarmed at shutdown ...
    assert kinds[-2] == "override" and peer.events("override")[-1][:2] == [1500, 1500]
    # ... after a neutral override; the only other disarm is the one sent on connecting
    assert peer.events("disarm") == [0.0, 0.0] and kinds.index("disarm") < kinds.index("arm")


def test_link_loss_disarms_and_heartbeats_back_stay_disarmed():
    port = free_udp_port()
    driver = Driver(
        bridge_stack(
            "mavlink", mavlink={"connection": f"udpin:127.0.0.1:{port}", "link_timeout": 0.4}
        )
    )
    peer = ArduSubPeer(port)
    try:
        driver.run(0.4, lambda d: d.command([200.0, 200.0]))
        driver.arm()
        driver.run(0.5, lambda d: d.command([200.0, 200.0]))
        assert driver.status()["state"] == "armed"
        peer.heartbeat_period = 10.0  # the autopilot goes quiet
        driver.run(0.8, lambda d: d.command([200.0, 200.0]))
        assert driver.status()["state"] == "disconnected"
        assert driver.status()["reason"] == "device link lost"
        peer.heartbeat_period = 0.1
        driver.run(0.6, lambda d: d.command([200.0, 200.0]))
        status = driver.status()
        assert status["connected"] and status["state"] == "disarmed", status
        assert peer.events("disarm")  # disarmed on the autopilot too
        assert not peer.armed
    finally:
        driver.close()
        peer.close()
