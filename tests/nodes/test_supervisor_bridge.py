"""The supervisor says on mission/status when the thrusters zero thrust on their own (watchdog,
e-stop, disarmed), and says nothing while they are armed and commanded."""

from __future__ import annotations

import json

from runtime import config
from runtime.binding import Binding
from runtime.cli import find_config
from runtime.codec import Registry, stamp_of

STACK = config.load(find_config("waypoints_current"))
REGISTRY = Registry()
BRIDGE = {"backend": "serial", "state": "armed", "reason": "armed by operator", "connected": True,
          "armed": True, "device_armed": True, "estop": False, "watchdog": False, "faults": [],
          "command": [0.0, 0.0], "setpoint": [1500.0, 1500.0], "rpm": [0.0, 0.0],
          "current": [0.0, 0.0],
          "voltage": 16.0, "link_losses": 0, "reconnects": 0, "crc_errors": 0,
          "malformed": 0}  # fmt: skip
NAV = {"x": 0.0, "y": 0.0, "psi": 0.0, "u_r": 0.0, "v_r": 0.0, "r": 0.0}


def status_with(bridge: dict) -> dict:
    """mission/status of one supervisor step with fresh nav/state and this bridge/status."""
    binding = Binding(STACK.build("supervisor"), REGISTRY, epoch_ns=0, clock="lockstep")
    t = 10 * binding.period_ns
    stamp = stamp_of(t - 10_000_000)
    for topic, body in (("nav/state", NAV), ("bridge/status", bridge)):
        message = json.dumps({"stamp": stamp, "seq": 0, **body}).encode()
        assert binding.receive(topic, message) is not None, topic
    out = dict((topic, data) for topic, data, _ in binding.step(t))
    return json.loads(out["mission/status"])


def test_armed_and_commanded_thrusters_add_nothing() -> None:
    status = status_with(BRIDGE)
    assert status["state"] == "running"
    assert "thrusters" not in status["reason"]


def test_the_watchdog_shows_on_mission_status() -> None:
    reason = "no valid command for 0.12 s"
    status = status_with({**BRIDGE, "watchdog": True, "reason": reason})
    assert "thrusters armed (watchdog, zero thrust): " + reason in status["reason"]


def test_an_estop_and_a_disarmed_bridge_show_on_mission_status() -> None:
    for state in ("estop", "disarmed", "disconnected"):
        status = status_with({**BRIDGE, "state": state, "armed": False, "reason": f"{state}!"})
        assert f"thrusters {state} (zero thrust): {state}!" in status["reason"], status
