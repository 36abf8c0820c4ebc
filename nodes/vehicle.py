"""The simulated vehicle: Sirene 3-DOF kinematics (1) and dynamics (2) in a constant current."""

from __future__ import annotations

from collections.abc import Mapping

from nodes.common import STACK_SCHEMA, current, rate, vehicle_params
from nodes.math.model import rk4_step
from runtime.node import Node, NodeSpec


class Vehicle(Node):
    """Publishes the true state at t, then integrates (1)-(2) over one period with RK4.

    The applied forces are those of the latest ``thrusters/state`` stamped before t (zero
    before the first one), held over the period; ``substeps`` RK4 steps per period (4 at
    50 Hz: the 200 Hz of DESIGN.md).
    """

    PARAMS = {
        "type": "object",
        "properties": {
            "rate": rate(50),
            "substeps": {
                "type": "integer",
                "minimum": 1,
                "default": 4,
                "description": "RK4 steps per period",
            },
        },
    }
    STACK_SCHEMA = STACK_SCHEMA

    def __init__(self, spec: NodeSpec) -> None:
        super().__init__(spec)
        self.declare_rate(self.params["rate"])
        self.declare_input("thrusters/state", "auv.ThrusterState")
        self.declare_output("truth/state", "auv.TruthState", rate=self.rate)
        self.model = vehicle_params(spec.stack)
        _, _, self.vcx, self.vcy = current(spec.stack)
        initial = spec.stack.get("vehicle", {}).get("initial", {})
        self.state = tuple(float(initial.get(k, 0.0)) for k in ("x", "y", "psi", "u_r", "v_r", "r"))
        self.substeps = int(self.params["substeps"])
        self.dt = 1.0 / (self.rate * self.substeps)

    def step(self, t: float, inputs: Mapping[str, dict | None]) -> dict[str, dict]:
        x, y, psi, u_r, v_r, r = self.state
        out = {
            "truth/state": {
                "x": x,
                "y": y,
                "psi": psi,
                "u_r": u_r,
                "v_r": v_r,
                "r": r,
                "vcx": self.vcx,
                "vcy": self.vcy,
            }
        }
        applied = inputs["thrusters/state"]
        tau_u, tau_r = (applied["tau_u"], applied["tau_r"]) if applied else (0.0, 0.0)
        state = self.state
        for _ in range(self.substeps):
            state = rk4_step(state, tau_u, tau_r, self.vcx, self.vcy, self.model, self.dt)
        self.state = state
        return out
