"""The MAVLink backend against the ArduSub peer (held to real ArduSub traces) on UDP loopback."""

from __future__ import annotations

import time

import pytest
from ardusub_peer import PASSTHROUGH, SIMPLEROV, ArduSubPeer
from bridge_kit import PREARM, Driver, bridge_stack, free_udp_port

from nodes.bridge.thrustmap import ThrustMap

pytestmark = pytest.mark.cores(0.5)  # the peer and the bridge wait on 50 Hz loops (0.14 cores)

MAP = ThrustMap.from_config({"map": "t200", "scale": 30.0})


def passthrough_peer(port: int, params: dict | None = None, **kw) -> ArduSubPeer:
    """ArduSub with the documented pass-through layout and an RC receiver (the set-up where
    pass-through is safe)."""
    return ArduSubPeer(port, params={**PASSTHROUGH, **(params or {})}, receiver=True, **kw)


def manual_peer(port: int, params: dict | None = None, **kw) -> ArduSubPeer:
    """ArduSub with the documented manual_control layout (SimpleROV-3, full pilot gain)."""
    return ArduSubPeer(port, params={**SIMPLEROV, **(params or {})}, **kw)


def test_arm_override_matching_the_map_and_disarm_at_shutdown():
    port = free_udp_port()
    driver = mavlink_driver(port, output="passthrough")
    peer = passthrough_peer(port)
    thrust = [300.0, -450.0]
    try:
        driver.run_until(Driver.checked, 10.0, lambda d: d.command(thrust))
        driver.run(0.2, lambda d: d.command(thrust))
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
    driver = mavlink_driver(port, link_timeout=0.4)
    peer = manual_peer(port)
    try:
        driver.run_until(Driver.checked, 10.0, lambda d: d.command([200.0, 200.0]))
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


WATCHDOG = 0.12  # s: three periods of a 25 Hz controller, the default


def mavlink_driver(port: int, **mavlink) -> Driver:
    return Driver(
        bridge_stack("mavlink", mavlink={"connection": f"udpin:127.0.0.1:{port}", **mavlink})
    )


def connect_and_arm(driver: Driver, thrust: list[float]) -> dict:
    """Connect (parameter checks included), ask to arm, and return the last status."""
    driver.run_until(Driver.checked, 10.0, lambda d: d.command(thrust))
    driver.arm()
    driver.run(0.5, lambda d: d.command(thrust))
    return driver.status()


@pytest.mark.parametrize("thrust", [[300.0, -300.0], [-300.0, 300.0], [400.0, 400.0]])
def test_a_yaw_or_surge_command_moves_the_two_thrusters_and_nothing_else(thrust):
    port = free_udp_port()
    driver = mavlink_driver(port, output="passthrough")
    peer = passthrough_peer(port)
    try:
        assert connect_and_arm(driver, thrust)["state"] == "armed", driver.status()
        driver.run(0.4, lambda d: d.command(thrust))
        expected = [MAP.setpoint(F, "pwm") for F in thrust]
        assert peer.armed and peer.outputs[-1][1][:2] == tuple(expected)
        # from connect to full thrust, armed, motors 3-6 (ArduSub's mixer) never left neutral
        changes = peer.output_changes()
        assert len(changes) > 2 and all(out[2:6] == (1500,) * 4 for _, out in changes)
        # the parameters the bridge set at connect: the autopilot's timeouts are its watchdog
        assert peer.params["RC_OVERRIDE_TIME"] == pytest.approx(WATCHDOG)
        assert peer.params["FS_PILOT_TIMEOUT"] == pytest.approx(WATCHDOG)
    finally:
        driver.close()
        peer.close()


def test_the_default_pilot_map_would_roll_the_vehicle_so_the_bridge_refuses_to_arm():
    port = free_udp_port()
    driver = mavlink_driver(port, output="passthrough")
    peer = passthrough_peer(port, params={"RCMAP_PITCH": 1, "RCMAP_ROLL": 2})  # the defaults
    try:
        status = connect_and_arm(driver, [300.0, -300.0])
        assert status["state"] == "disarmed"
        assert "RCMAP_PITCH is 1: that channel carries a thruster" in status["reason"]
        assert "RCMAP_ROLL is 2" in status["reason"]
        assert peer.events("arm") == [] and not peer.armed
    finally:
        driver.close()
        peer.close()


SETUPS = {  # output mode, receiver: the peer's parameters and the failsafe texts after death
    ("passthrough", True): (PASSTHROUGH, ["Disarming motors"]),  # the GCS failsafe: no text
    ("manual_control", True): (SIMPLEROV, ["Disarming motors"]),  # in the first 30 s of a boot
    ("manual_control", False): (SIMPLEROV, ["Lost manual control", "Disarming motors"]),
}


@pytest.mark.timing
@pytest.mark.parametrize(("output", "receiver"), list(SETUPS))
def test_a_dead_bridge_stops_the_thrust_at_the_motors_within_the_watchdog(output, receiver):
    port = free_udp_port()
    driver = mavlink_driver(port, output=output)
    params, texts = SETUPS[output, receiver]
    peer = ArduSubPeer(port, params={**params, "FS_GCS_TIMEOUT": 1.5}, receiver=receiver)
    thrust = [500.0, -500.0]
    try:
        assert connect_and_arm(driver, thrust)["state"] == "armed", driver.status()
        driver.run(0.3, lambda d: d.command(thrust))
        left, right = driver.node.backend.params["servo_outputs"]
        assert peer.outputs[-1][1][left - 1] > 1500 > peer.outputs[-1][1][right - 1]
        # the bridge process dies: no close, no neutral, no disarm; nothing more is sent
        last = max(t for t, kind, _ in peer.log if kind in ("override", "manual"))
        time.sleep(2.0)
        stopped = next(
            t
            for t, out in peer.output_changes(last)
            if out[left - 1] == 1500 and out[right - 1] == 1500
        )
        print(
            f"{output}, receiver {receiver}: last input -> neutral {(stopped - last) * 1e3:.0f} ms"
        )
        # ArduSub checks at 50 Hz (+ 20 ms); the peer every 2 ms, on a loaded machine later
        assert stopped - last <= WATCHDOG + 0.08
        assert [text for t, text in peer.failsafes if t > last] == texts, peer.failsafes
        assert not peer.armed  # the pilot-input (no receiver) or GCS failsafe disarmed it
    finally:
        driver.close()
        peer.close()


def test_passthrough_without_an_rc_receiver_refuses_to_arm_in_one_sentence():
    port = free_udp_port()
    driver = mavlink_driver(port, output="passthrough")
    peer = ArduSubPeer(port, params=PASSTHROUGH, receiver=False)
    try:
        status = connect_and_arm(driver, [300.0, 300.0])
        assert status["state"] == "disarmed" and peer.events("arm") == []
        sentence = (
            "ArduSub reports no RC receiver (RC_CHANNELS with 0 channels), and in passthrough "
            "a dead bridge's last thrust would hold at the motors (ArduSub's failsafe "
            "neutralises only the RCMAP channels and a lapsed override keeps its value): use "
            "output: manual_control, or connect an RC receiver"
        )
        assert status["reason"] == f"arm refused: {sentence}"  # whole, not cut at 200
        assert status["refusal"] == sentence
        assert all(v[:2] == [1500, 1500] for v in peer.events("override"))
    finally:
        driver.close()
        peer.close()


@pytest.mark.parametrize(
    ("output", "params", "firmware", "reason"),
    [
        (
            "passthrough",
            {"SERVO2_FUNCTION": 34},
            "4.7",
            "SERVO2_FUNCTION is 34, expected 52 (RCIN2)",
        ),
        (
            "passthrough",
            {"MAV_GCS_SYSID": 1},
            "4.7",
            "MAV_GCS_SYSID is 1, but the bridge is system 255",
        ),
        (
            "passthrough",
            {"SYSID_MYGCS": 254},
            "4.5",
            "SYSID_MYGCS is 254, but the bridge is system 255",
        ),
        ("passthrough", {"FS_PILOT_INPUT": 0}, "4.7", "FS_PILOT_INPUT is 0 (disabled)"),
        ("manual_control", {"FS_PILOT_INPUT": 0}, "4.7", "FS_PILOT_INPUT is 0 (disabled)"),
        (
            "manual_control",
            {"SERVO2_FUNCTION": 33, "SERVO1_FUNCTION": 34},
            "4.7",
            "SERVO2_FUNCTION is 33, expected 34 (motor 2, the left thruster of SimpleROV-3)",
        ),
        (
            "manual_control",
            {"FRAME_CONFIG": 1},
            "4.7",
            "FRAME_CONFIG is 1, and manual_control moves the two thrusters and nothing else only "
            "on SimpleROV-3: set FRAME_CONFIG 4 and reboot ArduSub",
        ),
        (
            "manual_control",
            {"JS_GAIN_DEFAULT": 0.5},
            "4.7",
            "ArduSub's pilot gain is 0.5 (JS_GAIN_DEFAULT 0.5), so a full command would reach "
            "only 50% of the motors' range: set JS_GAIN_DEFAULT 1 and reboot ArduSub",
        ),
        (
            "manual_control",
            {"RCMAP_FORWARD": 1, "RCMAP_PITCH": 5},
            "4.7",
            "RCMAP_FORWARD is 1, but ArduSub puts MANUAL_CONTROL's input for it on RC5",
        ),
    ],
)
def test_a_wrong_parameter_refuses_to_arm_naming_it(output, params, firmware, reason):
    port = free_udp_port()
    driver = mavlink_driver(port, output=output)
    layout = PASSTHROUGH if output == "passthrough" else SIMPLEROV
    peer = ArduSubPeer(port, params={**layout, **params}, firmware=firmware, receiver=True)
    try:
        status = connect_and_arm(driver, [300.0, 300.0])
        assert status["state"] == "disarmed"
        assert status["reason"].startswith("arm refused: ") and reason in status["reason"]
        assert peer.events("arm") == []
        assert all(v[:2] == [1500, 1500] for v in peer.events("override"))
        assert all(v == (0, 0, 500, 0) for v in peer.events("manual"))
    finally:
        driver.close()
        peer.close()


def test_older_firmware_names_the_gcs_id_sysid_mygcs_and_arms():
    port = free_udp_port()
    driver = mavlink_driver(port)
    peer = manual_peer(port, firmware="4.5")
    try:
        assert connect_and_arm(driver, [300.0, 300.0])["state"] == "armed"
        assert "SYSID_MYGCS" in peer.events("param_read")
    finally:
        driver.close()
        peer.close()


def test_an_override_timeout_the_autopilot_will_not_take_refuses_to_arm():
    port = free_udp_port()
    driver = mavlink_driver(port, param_timeout=0.3)
    peer = manual_peer(port, read_only=frozenset({"RC_OVERRIDE_TIME"}))
    try:
        status = connect_and_arm(driver, [300.0, 300.0])
        assert "RC_OVERRIDE_TIME is 3, and the autopilot did not take 0.12" in status["reason"]
        assert status["state"] == "disarmed" and peer.events("arm") == []
    finally:
        driver.close()
        peer.close()


def test_a_prearm_refusal_is_reported_with_ardusubs_text():
    port = free_udp_port()
    driver = mavlink_driver(port, output="passthrough")
    peer = passthrough_peer(port, prearm=PREARM)
    try:
        status = connect_and_arm(driver, [300.0, 300.0])
        assert peer.events("arm") == [1.0] and not peer.armed
        assert status["state"] == "disarmed"
        assert status["reason"] == f"arm refused: ArduSub: {PREARM} (MAV_RESULT_FAILED)"
        assert status["refusal"] == f"ArduSub: {PREARM} (MAV_RESULT_FAILED)"
        # pass-through ignores ArduSub's armed state: the bridge sent no thrust while refused
        assert all(v[:2] == [1500, 1500] for v in peer.events("override"))
        peer.prearm = None  # the cause is fixed: a new arm request arms
        driver.arm()
        driver.run(0.5, lambda d: d.command([300.0, 300.0]))
        assert driver.status()["state"] == "armed" and peer.armed
    finally:
        driver.close()
        peer.close()


@pytest.mark.parametrize(
    "thrust", [[300.0, -300.0], [-450.0, 200.0], [400.0, 400.0], [1545.0, 1545.0], [0.0, -1197.0]]
)
def test_manual_control_puts_the_maps_pulse_widths_on_the_two_thrusters_and_nothing_else(thrust):
    port = free_udp_port()
    driver = mavlink_driver(port)  # manual_control is the default
    peer = manual_peer(port)
    try:
        assert connect_and_arm(driver, thrust)["state"] == "armed", driver.status()
        state = driver.run(0.4, lambda d: d.command(thrust))["thrusters/state"]
        left, right = driver.node.backend.params["servo_outputs"]
        assert (left, right) == (2, 1)  # SimpleROV-3: motor 2 left, motor 1 right
        out = peer.outputs[-1][1]
        expected = [MAP.setpoint(F, "pwm") for F in thrust]
        # ArduSub truncates twice (RC in, motor out): within 1 µs of the map
        assert abs(out[left - 1] - expected[0]) <= 1 and abs(out[right - 1] - expected[1]) <= 1
        assert out[2] == 1500  # the vertical thruster, motor 3, never moves
        assert all(o[2] == 1500 for _, o in peer.output_changes())
        assert state["thrust"] == pytest.approx(thrust, abs=10.0)
        x, y, z, r = peer.events("manual")[-1]
        assert (y, z) == (0, 500) and max(abs(x), abs(r)) <= 1000
    finally:
        driver.close()
        time.sleep(0.2)
        peer.close()
    assert peer.events("manual")[-1] == (0, 0, 500, 0)  # neutral, then disarm at shutdown
    assert [k for _, k, _ in peer.log if k in ("manual", "disarm")][-1] == "disarm"


def test_manual_control_full_command_reaches_full_thrust_at_the_motors():
    port = free_udp_port()
    driver = mavlink_driver(port)
    peer = manual_peer(port)
    forward, reverse = MAP.plant_limits()[1], MAP.plant_limits()[0]
    try:
        assert connect_and_arm(driver, [forward, forward])["state"] == "armed"
        driver.run(0.3, lambda d: d.command([forward, forward]))
        assert peer.events("manual")[-1] == (1000, 0, 500, 0)
        assert peer.outputs[-1][1][:2] == (1900, 1900)
        driver.run(0.8, lambda d: d.command([forward, reverse]))  # full yaw (slew-limited)
        assert peer.events("manual")[-1] == (0, 0, 500, 1000)
        assert peer.outputs[-1][1][:2] == (1100, 1900)  # SERVO1 right astern, SERVO2 left ahead
    finally:
        driver.close()
        peer.close()
