"""The bridge in a real run: ``hil up`` on Zenoh, a controller process, the device on a pty.

Measured at the device side (the emulator's log of what reached it, with wall-clock times):
killing the process that sends ``thrusters/cmd`` zeroes thrust within the watchdog timeout
plus one bridge period; ``hil estop`` zeroes within one period; Ctrl-C disarms the device.
"""

from __future__ import annotations

import json
import queue
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
import yaml
from bridge_kit import Device, hil_argv
from hil_testkit import pick_port

from nodes.bridge.thrustmap import ThrustMap
from runtime import keys, transport

MAP = ThrustMap.from_config({"map": "t200", "scale": 30.0})
NEUTRAL = [1500, 1500]
WATCHDOG = 0.12  # s: three periods of a 25 Hz controller, the default
PERIOD = 0.02  # s: the bridge at 50 Hz
COMMANDER = Path(__file__).with_name("commander.py")


def write_stack(folder: Path, link: Path, port: int) -> Path:
    """A stack of the bridge alone; the test plays the controller."""
    bridge = {
        "name": "bridge",
        "clock": {"mode": "realtime"},
        "zenoh": {"listen": [f"tcp/127.0.0.1:{port}"]},
        "nodes": {
            "thrusters": {
                "backend": "serial",
                "serial": {"port": str(link)},
                "left": {"scale": 30.0},
                "right": {"scale": 30.0},
            }
        },
    }
    path = folder / "bridge.yaml"
    path.write_text(yaml.safe_dump(bridge))
    return path


def hil(*args: str, cwd: Path) -> subprocess.Popen:
    return subprocess.Popen(
        [*hil_argv(), *args],
        cwd=cwd,
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        stdin=subprocess.DEVNULL,
        text=True,
    )


@pytest.mark.timing
def test_watchdog_estop_and_ctrl_c_at_the_device(tmp_path, host_probe):
    device = Device(tmp_path)
    port = pick_port()
    bridge_yaml = write_stack(tmp_path, device.link, port)
    endpoint = f"tcp/127.0.0.1:{port}"
    up = hil("up", str(bridge_yaml), "--no-record", cwd=tmp_path)
    controller = None
    try:
        armed = subprocess.run(
            [*hil_argv(), "arm", str(bridge_yaml), "--timeout", "20"],
            capture_output=True,
            text=True,
            timeout=30,
            cwd=tmp_path,
        )
        if armed.returncode != 0:
            up.kill()
            pytest.fail(f"{armed.stdout}{armed.stderr}\nhil up said:\n{up.communicate()[0]}")
        assert device.events("arm")[-1]["armed"]
        mapped = [MAP.setpoint(300.0), MAP.setpoint(-300.0)]

        def start_controller() -> subprocess.Popen:
            proc = subprocess.Popen(
                [sys.executable, str(COMMANDER), endpoint, "300", "-300"], cwd=tmp_path
            )
            device.wait_event("setpoint", time.time_ns(), timeout=20.0, values=mapped)
            return proc

        controller = start_controller()
        time.sleep(0.5)
        killed = time.time_ns()
        controller.send_signal(signal.SIGKILL)
        zero = device.wait_event("setpoint", killed, values=NEUTRAL)
        watchdog_s = (zero["t_ns"] - killed) / 1e9
        print(
            f"controller killed -> zero thrust at the device: {watchdog_s * 1e3:.1f} ms "
            f"(watchdog {WATCHDOG * 1e3:.0f} ms + period {PERIOD * 1e3:.0f} ms)"
        )
        stolen = host_probe.stolen(killed, zero["t_ns"])
        assert watchdog_s <= WATCHDOG + PERIOD + stolen, f"the host took {stolen:.4f} s"
        assert not device.events("disarm", killed)  # the watchdog zeroes, it does not disarm
        controller.wait(timeout=5)

        controller = start_controller()  # commands again: thrust resumes without re-arming
        with transport.client({"listen": [endpoint]}) as session:
            stamps: queue.SimpleQueue = queue.SimpleQueue()
            sub = session.declare_subscriber(
                keys.data("sirene", "safety/estop"),
                lambda s: stamps.put(json.loads(s.payload.to_bytes())["stamp"]),
            )
            estop = subprocess.run(
                [*hil_argv(), "estop", str(bridge_yaml), "--reason", "test"],
                capture_output=True,
                text=True,
                timeout=30,
                cwd=tmp_path,
            )
            assert estop.returncode == 0, estop.stdout + estop.stderr
            first = stamps.get(timeout=5)
            del sub
        pressed = first["sec"] * 1_000_000_000 + first["nsec"]
        zero = device.wait_event("setpoint", pressed, values=NEUTRAL)
        estop_s = (zero["t_ns"] - pressed) / 1e9
        print(
            f"hil estop -> zero thrust at the device: {estop_s * 1e3:.1f} ms "
            f"(period {PERIOD * 1e3:.0f} ms, through Zenoh)"
        )
        stolen = host_probe.stolen(pressed, zero["t_ns"])  # and what the host took meanwhile
        assert estop_s <= PERIOD + 0.005 + stolen, f"the host took {stolen:.4f} s"
        assert device.wait_event("disarm", pressed)["was_armed"]

        release = subprocess.run(
            [*hil_argv(), "estop", str(bridge_yaml), "--release"],
            capture_output=True,
            text=True,
            timeout=30,
            cwd=tmp_path,
        )
        assert release.returncode == 0, release.stdout + release.stderr
        rearmed = time.time_ns()
        rearm = subprocess.run(
            [*hil_argv(), "arm", str(bridge_yaml), "--timeout", "10"],
            capture_output=True,
            text=True,
            timeout=30,
            cwd=tmp_path,
        )
        assert rearm.returncode == 0, rearm.stdout + rearm.stderr
        device.wait_event("setpoint", rearmed, values=mapped)

        interrupted = time.time_ns()
        up.send_signal(signal.SIGINT)  # Ctrl-C
        up.wait(timeout=20)
        device.wait_event("setpoint", interrupted, values=NEUTRAL)
        assert device.wait_event("disarm", interrupted)["was_armed"]
    finally:
        for proc in (controller, up):
            if proc is not None and proc.poll() is None:
                proc.kill()
                proc.wait()
        device.stop()
