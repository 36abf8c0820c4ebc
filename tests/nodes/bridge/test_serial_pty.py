"""The serial backend over a real serial line: the device emulator on a pseudo-terminal."""

from __future__ import annotations

import time

import pytest
from bridge_kit import Device, Driver, bridge_stack

from nodes.bridge.thrustmap import ThrustMap

# the device and the bridge wait on a serial line (0.06 cores), but with no share at all the
# device emulator was once starved for 1.2 s beside two loaded cores (a write timeout on the pty)
pytestmark = pytest.mark.cores(0.5)

MAP = ThrustMap.from_config({"map": "t200", "scale": 30.0})


def serial_stack(device: Device, setpoint: str = "pwm") -> dict:
    return bridge_stack("serial", serial={"port": str(device.link), "setpoint": setpoint})


def armed_driver(device: Device, thrust: list[float], setpoint: str = "pwm") -> Driver:
    """A bridge that has connected, been armed, and is following ``thrust``."""
    driver = Driver(serial_stack(device, setpoint))
    driver.run(0.3, lambda d: d.command(thrust))
    assert driver.status()["state"] == "disarmed", driver.status()
    driver.arm()
    driver.run(0.5, lambda d: d.command(thrust))
    assert driver.status()["state"] == "armed", driver.status()
    return driver


@pytest.mark.parametrize("setpoint", ["pwm", "rpm"])
def test_thrust_commands_arrive_with_mapped_setpoints(device, setpoint):
    thrust = [300.0, -450.0]
    driver = Driver(serial_stack(device, setpoint))
    driver.run(0.4, lambda d: d.command(thrust))
    neutral = [MAP.neutral_setpoint(setpoint)] * 2
    before_arm = device.events("setpoint")
    assert before_arm and all(e["values"] == neutral for e in before_arm)  # disarmed at start
    driver.arm()
    state = driver.run(1.0, lambda d: d.command(thrust))["thrusters/state"]
    closed = time.time_ns()
    driver.close()
    device.wait_event("disarm", closed, was_armed=True)  # disarmed on the device at close
    expected = [MAP.setpoint(F, setpoint) for F in thrust]
    last = device.events("setpoint")[-2]  # the last one is the zero of the shutdown
    assert last["values"] == expected and last["armed"]
    assert device.events("setpoint")[-1]["values"] == neutral
    # thrusters/state: from the device's shaft speed through the inverse map (1 s >> lag)
    assert state["thrust"] == pytest.approx(thrust, abs=15.0)


@pytest.mark.timing
def test_estop_zeroes_within_one_period(device, host_probe):
    driver = armed_driver(device, [400.0, 400.0])
    pressed: list[int] = []
    at = driver.k + 20

    def press(d: Driver) -> None:
        d.command([400.0, 400.0])
        if d.k == at:
            time.sleep(0.007)  # between two steps, as a press would be
            pressed.append(d.message("safety/estop", {"engaged": True, "source": "test"}))

    driver.run(1.0, press)
    # step ``at`` ran before the press was stamped; the next one saw it, whatever the host did
    assert driver.outputs[at + 1]["bridge/status"]["state"] == "estop"
    zero = next(
        e for e in device.events("setpoint", after_ns=pressed[0]) if e["values"] == [1500, 1500]
    )
    latency = (zero["t_ns"] - pressed[0]) / 1e9
    late = driver.lateness[at + 1]  # the step after the press, late by this loop, not the node
    stolen = host_probe.stolen(pressed[0], zero["t_ns"])
    print(f"e-stop to zero setpoint at the device: {latency * 1e3:.1f} ms (period 20 ms, "
          f"the step after the press started {late * 1e3:.1f} ms late, "
          f"the host kept a process waiting {stolen * 1e3:.1f} ms meanwhile)")  # fmt: skip
    assert latency <= driver.period + 0.002 + late + stolen
    status = driver.status()
    assert status["state"] == "estop" and not status["armed"]
    driver.arm()  # refused while engaged
    driver.run(0.2, lambda d: d.command([400.0, 400.0]))
    assert driver.status()["reason"] == "arm refused: e-stop engaged"
    driver.message("safety/estop", {"engaged": False, "source": "test"})
    driver.run(0.2, lambda d: d.command([400.0, 400.0]))
    assert driver.status()["state"] == "disarmed"  # released, but arming is still required
    assert device.events("setpoint", after_ns=pressed[0])[-1]["values"] == [1500, 1500]
    driver.close()


def test_unplug_and_replug_leaves_the_bridge_disarmed(device):
    driver = armed_driver(device, [300.0, 300.0])
    device.send("unplug 0.6")
    unplugged = time.time_ns()
    driver.run(0.3, lambda d: d.command([300.0, 300.0]))
    status = driver.status()
    assert status["state"] == "disconnected" and not status["armed"]
    assert status["reason"] == "device link lost"
    driver.run(2.0, lambda d: d.command([300.0, 300.0]))  # the controller keeps asking
    status = driver.status()
    assert status["connected"] and status["state"] == "disarmed", status
    assert status["reconnects"] == 1 and status["link_losses"] == 1
    after = device.events(after_ns=unplugged)
    assert [e["event"] for e in after if e["event"] in ("plugged", "arm")] == ["plugged"]
    assert all(e["values"] == [1500, 1500] for e in after if e["event"] == "setpoint")
    driver.arm()  # an explicit arm brings it back
    driver.run(0.5, lambda d: d.command([300.0, 300.0]))
    assert driver.status()["state"] == "armed"
    assert device.events("setpoint")[-1]["values"] == [MAP.setpoint(300.0)] * 2
    driver.close()


def test_malformed_frames_and_crc_errors_are_counted_and_ignored(device):
    driver = armed_driver(device, [200.0, -200.0])
    for command in ("garbage 300", "corrupt 6", "malformed 4"):
        device.send(command)
        driver.run(0.2, lambda d: d.command([200.0, -200.0]))
    status = driver.status()
    assert status["crc_errors"] >= 6  # the corrupted telemetry (garbage adds its share)
    assert status["malformed"] >= 4  # two short TELEMETRY payloads, two unknown ids
    assert status["state"] == "armed" and status["link_losses"] == 0
    assert device.events("setpoint")[-1]["values"] == [MAP.setpoint(200.0), MAP.setpoint(-200.0)]
    driver.close()


def test_device_fault_disarms_until_armed_again(device):
    driver = armed_driver(device, [300.0, 300.0])
    device.send("fault overcurrent on")
    driver.run(0.2, lambda d: d.command([300.0, 300.0]))
    assert driver.status()["state"] == "disarmed"
    assert driver.status()["reason"] == "device fault: OVERCURRENT"
    device.send("fault overcurrent off")
    driver.run(0.3, lambda d: d.command([300.0, 300.0]))
    assert driver.status()["state"] == "disarmed"  # the fault went, the bridge stays disarmed
    driver.arm()
    driver.run(0.3, lambda d: d.command([300.0, 300.0]))
    assert driver.status()["state"] == "armed"
    driver.close()
