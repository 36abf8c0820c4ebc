"""A SIGKILL of ``hil up`` leaves no process, and the thrusters end in neutral then disarm at
the device (the firmware emulator on a pty) and at the autopilot (the ArduSub peer); a refused
ArduSub arm makes ``hil arm`` exit non-zero with ArduSub's text."""

from __future__ import annotations

import subprocess
import sys
import time

import pytest
from ardusub_peer import PASSTHROUGH, ArduSubPeer
from bridge_kit import COMMANDER, PREARM, Device, bridge_up, free_udp_port, hil_arm, kill_up

from nodes.bridge.thrustmap import ThrustMap

MAP = ThrustMap.from_config({"map": "t200", "scale": 30.0})
THRUST = [300.0, -300.0]
MOVING = [MAP.setpoint(F) for F in THRUST]


@pytest.mark.slow
def test_sigkill_of_hil_up_ends_in_neutral_then_disarm_on_the_serial_device(tmp_path):
    device = Device(tmp_path)
    path, endpoint, up = bridge_up(
        tmp_path, {"backend": "serial", "serial": {"port": str(device.link)}}
    )
    commander = None
    try:
        armed = hil_arm(path)
        assert armed.returncode == 0, armed.stdout + armed.stderr
        commander = subprocess.Popen([sys.executable, str(COMMANDER), endpoint, *map(str, THRUST)])
        device.wait_event("setpoint", time.time_ns(), timeout=20.0, values=MOVING)
        killed, lived = kill_up(up)
        print(f"serial: children of a SIGKILLed hil up gone in {lived * 1e3:.0f} ms")
        assert lived < 1.0
        neutral = device.wait_event("setpoint", killed, values=[1500, 1500])
        disarm = device.wait_event("disarm", killed, was_armed=True)
        assert neutral["t_ns"] <= disarm["t_ns"]
    finally:
        for proc in (commander, up):
            if proc is not None and proc.poll() is None:
                proc.kill()
        device.stop()


@pytest.mark.slow
def test_refused_arm_then_sigkill_of_hil_up_at_the_ardusub_peer(tmp_path):
    port = free_udp_port()
    mavlink = {"connection": f"udpin:127.0.0.1:{port}", "output": "passthrough"}
    path, endpoint, up = bridge_up(tmp_path, {"backend": "mavlink", "mavlink": mavlink})
    peer = ArduSubPeer(port, params=PASSTHROUGH, receiver=True, prearm=PREARM)
    commander = None
    try:
        refused = hil_arm(path)
        assert refused.returncode == 1, refused.stdout + refused.stderr
        assert f"refused: arm refused: ArduSub: {PREARM}" in refused.stderr
        peer.prearm = None
        armed = hil_arm(path)
        assert armed.returncode == 0, armed.stdout + armed.stderr
        commander = subprocess.Popen([sys.executable, str(COMMANDER), endpoint, *map(str, THRUST)])
        deadline = time.monotonic() + 20
        while peer.outputs[-1][1][:2] != tuple(MOVING):
            assert time.monotonic() < deadline, peer.outputs[-1]
            time.sleep(0.05)
        killed_ns, lived = kill_up(up)
        killed = time.monotonic() - (time.time_ns() - killed_ns) / 1e9
        print(f"mavlink: children of a SIGKILLed hil up gone in {lived * 1e3:.0f} ms")
        assert lived < 1.0
        after = [(kind, data) for t, kind, data in list(peer.log) if t >= killed]
        kinds = [kind for kind, _ in after]
        assert "disarm" in kinds and not peer.armed, kinds
        last_override = max(i for i, kind in enumerate(kinds) if kind == "override")
        assert after[last_override][1][:2] == [1500, 1500]  # the last thrust sent: neutral ...
        assert last_override < kinds.index("disarm")  # ... then disarm
    finally:
        for proc in (commander, up):
            if proc is not None and proc.poll() is None:
                proc.kill()
        peer.close()
