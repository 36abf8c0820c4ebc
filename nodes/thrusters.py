"""The emulated back-thruster pair: allocation, first-order lag, saturation and a watchdog."""

from __future__ import annotations

from collections.abc import Mapping

from nodes.common import number, rate, vehicle_params
from nodes.math import thrusters as thr
from runtime.node import Node, NodeSpec


class Thrusters(Node):
    """Turns ``thrusters/cmd`` into the thrust actually applied (``thrusters/state``).

    A command older than ``watchdog`` [s] (default three 25 Hz control periods) or one marked
    failsafe sets both setpoints to zero, and ``watchdog`` is reported true.
    """

    PARAMS = {
        "type": "object",
        "properties": {
            "rate": rate(50),
            "backend": {"type": "string", "enum": ["emulated"], "default": "emulated"},
            "time_constant": number("first-order lag of each thruster [s]", 0.2, minimum=0),
            "watchdog": number("command age that zeroes thrust [s]", 0.12, exclusive_minimum=0),
        },
    }

    def __init__(self, spec: NodeSpec) -> None:
        super().__init__(spec)
        self.declare_rate(self.params["rate"])
        self.declare_input("thrusters/cmd", "auv.ThrusterCmd")
        self.declare_output("thrusters/state", "auv.ThrusterState", rate=self.rate)
        model = vehicle_params(spec.stack)
        self.thruster = thr.ThrusterParams(
            thrust_max=model.thrust_max,
            arm=model.thruster_arm,
            time_constant=self.params["time_constant"],
        )
        self.state = thr.ThrusterState()
        self.watchdog = float(self.params["watchdog"])

    def step(self, t: float, inputs: Mapping[str, dict | None]) -> dict[str, dict]:
        cmd = inputs["thrusters/cmd"]
        stale = cmd is None or t - self.stamp_time(cmd) > self.watchdog
        if stale or cmd["failsafe"]:
            F_l, F_r = 0.0, 0.0
        else:
            F_l, F_r = cmd["thrust"]
        self.state, out = thr.step(self.state, F_l, F_r, 1.0 / self.rate, self.thruster)
        return {
            "thrusters/state": {
                "thrust": [out.F_l, out.F_r],
                "tau_u": out.tau_u,
                "tau_r": out.tau_r,
                "saturated": [out.saturated_l, out.saturated_r],
                "watchdog": bool(stale and cmd is not None),
            }
        }
