"""A user's node, as a package outside the project would write it: a controller that commands
no thrust (it gets nowhere), for the tests that swap it into a shipped scenario."""

from __future__ import annotations

from collections.abc import Mapping

from runtime.node import Node, NodeSpec


class Idle(Node):
    """Takes the controller's place and commands zero thrust at its rate."""

    PARAMS = {
        "type": "object",
        "properties": {
            "rate": {"type": "number", "exclusiveMinimum": 0, "default": 25},
            "note": {"type": "string", "default": ""},
        },
    }

    def __init__(self, spec: NodeSpec) -> None:
        super().__init__(spec)
        self.declare_rate(self.params["rate"])
        self.declare_input("nav/state", "auv.NavState")
        self.declare_output("thrusters/cmd", "auv.ThrusterCmd", rate=self.rate)

    def step(self, t: float, inputs: Mapping[str, dict | None]) -> dict[str, dict]:
        return {
            "thrusters/cmd": {"tau_u": 0.0, "tau_r": 0.0, "thrust": [0.0, 0.0], "failsafe": False}
        }
