"""Killing the real controller node of a full HIL stack on the serial bridge: the device (the
firmware emulator on a pty) sees zero thrust within the watchdog timeout plus one period.

The controller gets a restart policy with a long back-off, so the run goes on and the only thing
that can zero the thrust in time is the bridge's own watchdog.
"""

from __future__ import annotations

import os
import signal
import subprocess
import time
from pathlib import Path

import pytest
import yaml
from bridge_kit import Device, hil_argv
from hil_testkit import node_pid, pick_port
from process_kit import interrupt_up
from wakeup_probe import WakeupProbe

CONFIGS = Path(__file__).resolve().parents[3] / "configs"
NEUTRAL = [1500, 1500]
WATCHDOG = 0.12  # s: three periods of the 25 Hz controller, the default
PERIOD = 0.02  # s: the bridge at 50 Hz


def hil_serial_stack(folder: Path, link: Path) -> Path:
    """The shipped HIL stack on the device emulator, with a restart policy on the controller."""
    stack = {
        "extends": str(CONFIGS / "hil_serial.yaml"),
        "name": "hil_serial_kill",
        "clock": {"duration": 60},
        "zenoh": {"listen": [f"tcp/127.0.0.1:{pick_port()}"]},
        "nodes": {
            "thrusters": {"serial": {"port": str(link)}},
            "controller": {"on_failure": {"restart": 1, "backoff": 5.0}},
            "visualizer": {"enabled": False},
        },
    }
    path = folder / "hil_serial_kill.yaml"
    path.write_text(yaml.safe_dump(stack))
    return path


@pytest.mark.slow
@pytest.mark.timing  # a bound of 140 ms from the kill to neutral at the device
def test_killing_the_controller_zeroes_thrust_at_the_device(
    tmp_path: Path, host_probe: WakeupProbe
) -> None:
    device = Device(tmp_path)
    path = hil_serial_stack(tmp_path, device.link)
    up = subprocess.Popen([*hil_argv(), "up", str(path), "--no-record"], cwd=tmp_path,
                          stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                          stdin=subprocess.DEVNULL, text=True)  # fmt: skip
    try:
        arm = [*hil_argv(), "arm", str(path), "--timeout", "30"]
        armed = subprocess.run(arm, capture_output=True, text=True, timeout=40, cwd=tmp_path)
        assert armed.returncode == 0, armed.stdout + armed.stderr
        moving = device.wait_event("setpoint", time.time_ns(), timeout=20.0)
        while moving["values"] == NEUTRAL:
            moving = device.wait_event("setpoint", moving["t_ns"] + 1, timeout=20.0)
        pid = node_pid(up.pid, "controller")
        assert pid is not None, "no controller process under hil up"
        time.sleep(1.0)
        killed = time.time_ns()
        os.kill(pid, signal.SIGKILL)
        zero = device.wait_event("setpoint", killed, timeout=5.0, values=NEUTRAL)
        stolen = host_probe.stolen(killed, zero["t_ns"])
        latency = (zero["t_ns"] - killed) / 1e9
        print(f"controller SIGKILL -> zero thrust at the device: {latency * 1e3:.1f} ms "
              f"(watchdog {WATCHDOG * 1e3:.0f} ms + period {PERIOD * 1e3:.0f} ms; "
              f"the host kept a process waiting {stolen * 1e3:.1f} ms meanwhile)")  # fmt: skip
        assert latency <= WATCHDOG + PERIOD + stolen
        assert not device.events("disarm", killed), "the watchdog zeroes, it does not disarm"
    finally:
        try:
            interrupt_up(up, timeout_s=60)
        finally:
            device.stop()
