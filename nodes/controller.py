"""The adaptive controller: kinematic laws (20)/(34), backstepping (24), adaptive law (26)/(28)."""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping
from typing import Any

from nodes.common import STACK_SCHEMA, current, number, rate, vehicle_params
from nodes.math import control as ctl
from nodes.math import thrusters as thr
from runtime.node import Node, NodeSpec

_DEFAULTS = ctl.Gains()

DEBUG_FIELDS = (
    "e",
    "beta",
    "z1",
    "z2",
    "alpha1",
    "alpha2",
    "alpha1_dot",
    "alpha2a_dot",
    "x_d",
    "y_d",
    "gamma",
)
"""The law's intermediate values in ``control/debug``, in their order there (zero in failsafe)."""

GAINS_SCHEMA = {
    "type": "object",
    "default": {},
    "properties": {
        "k1": number("(20a) surge gain [1/s]", _DEFAULTS.k1, exclusive_minimum=0),
        "k2": number("(20b) heading gain [1/s]", _DEFAULTS.k2, exclusive_minimum=0),
        "k3": number("(24a) surge backstepping gain [kg/s]", _DEFAULTS.k3, exclusive_minimum=0),
        "k4": number("(24b) yaw backstepping gain [kg m^2/s]", _DEFAULTS.k4, exclusive_minimum=0),
        "gamma": number(
            "(21) stand-off gamma, gamma_max of Remark 4 [m]", _DEFAULTS.gamma, exclusive_minimum=0
        ),
        "V_gamma": number(
            "Remark 4: gamma = gamma_max tanh(V^c / V_gamma); 0 = constant",
            _DEFAULTS.V_gamma,
            minimum=0,
        ),
        "delta": number(
            "Remark 2: 1/e -> 1/delta below this distance [m]", _DEFAULTS.delta, exclusive_minimum=0
        ),
        "e_sat": number("Remark 1 saturation of e [m]; omit for none", exclusive_minimum=0),
        "beta_sat": number("Remark 1 saturation of beta [rad]; omit for none", exclusive_minimum=0),
        "Gamma": {
            "type": "array",
            "items": {"type": "number", "minimum": 0},
            "minItems": 11,
            "maxItems": 11,
            "default": list(ctl.PAPER_GAMMA),
            "description": "(28) diagonal adaptation gains",
        },
        "theta_bound": number(
            "projection box: each estimate within this factor of its start",
            4.0,
            exclusive_minimum=1,
        ),
    },
}


class Controller(Node):
    """Computes tau_u, tau_r from nav/state, nav/current and mission/target at its rate.

    The command is what the thrusters can deliver (Remark 1): each allocated thrust is clipped
    to the thruster limit and tau_u, tau_r are those of the clipped pair, so no law output,
    however large, leaves the controller out of range.

    Theta^ starts ``mismatch`` off the true model (0.5: +50 %) and adapts by (28). With no
    navigation, no target, a stale input (older than ``stale`` seconds) or a target in mode
    ``hold``, it commands zero thrust with ``failsafe`` set and does not adapt.
    """

    PARAMS = {
        "type": "object",
        "properties": {
            "rate": rate(25),
            "gains": GAINS_SCHEMA,
            "mismatch": number("relative error of the initial Theta^", 0.5, minimum=-0.9),
            "stale": number("input age that forces zero thrust [s]", 0.5, exclusive_minimum=0),
        },
    }
    STACK_SCHEMA = STACK_SCHEMA

    def __init__(self, spec: NodeSpec) -> None:
        super().__init__(spec)
        self.declare_rate(self.params["rate"])
        self.declare_input("nav/state", "auv.NavState")
        self.declare_input("nav/current", "auv.Current")
        self.declare_input("mission/target", "auv.MissionTarget")
        self.declare_output("thrusters/cmd", "auv.ThrusterCmd", rate=self.rate)
        self.declare_output("control/debug", "auv.ControlDebug", rate=self.rate)
        self.model = vehicle_params(spec.stack)
        self.thruster = thr.ThrusterParams(
            thrust_max=self.model.thrust_max, arm=self.model.thruster_arm
        )
        self.gains = self.make_gains(self.params, self.model)
        theta0 = tuple((1.0 + self.params["mismatch"]) * v for v in ctl.theta(self.model))
        self.state = ctl.ControllerState(theta0)

    @staticmethod
    def make_gains(params: Mapping[str, Any], model: Any) -> ctl.Gains:
        """Gains from the config section, with the projection box around the initial Theta^."""
        g = dict(params["gains"])
        bound = g.pop("theta_bound")
        theta0 = tuple((1.0 + params["mismatch"]) * v for v in ctl.theta(model))
        lo, hi = ctl.theta_bounds(theta0, bound)
        g["Gamma"] = tuple(g["Gamma"])
        return ctl.Gains(**g, theta_min=lo, theta_max=hi)

    def _zero(self, mode: str) -> dict[str, dict]:
        return {
            "thrusters/cmd": {"tau_u": 0.0, "tau_r": 0.0, "thrust": [0.0, 0.0], "failsafe": True},
            "control/debug": self._debug(None, mode),
        }

    def _debug(self, out: ctl.ControlOutput | None, mode: str) -> dict:
        theta_hat = list(self.state.theta_hat)
        if out is None:
            values = dict.fromkeys(DEBUG_FIELDS, 0.0)
            return {**values, "theta_hat": theta_hat, "mode": mode}
        return {
            "e": out.e,
            "beta": out.beta,
            "z1": out.z1,
            "z2": out.z2,
            "alpha1": out.alpha1,
            "alpha2": out.alpha2,
            "alpha1_dot": out.alpha1_dot,
            "alpha2a_dot": out.alpha2a_dot,
            "x_d": out.x_d,
            "y_d": out.y_d,
            "gamma": out.gamma,
            "theta_hat": theta_hat,
            "mode": mode,
        }

    def step(self, t: float, inputs: Mapping[str, dict | None]) -> dict[str, dict]:
        nav, cur, target = inputs["nav/state"], inputs["nav/current"], inputs["mission/target"]
        if nav is None or cur is None or target is None:
            return self._zero("failsafe")
        stale = self.params["stale"]
        mode = target["mode"]
        if t - self.stamp_time(nav) > stale or t - self.stamp_time(cur) > stale or mode == "hold":
            return self._zero("hold" if mode == "hold" else "failsafe")
        gains = self.gains
        if target["U_d"] != gains.U_d:
            gains = self.gains = dataclasses.replace(gains, U_d=target["U_d"])
        nav_in = ctl.NavInput(
            nav["x"],
            nav["y"],
            nav["psi"],
            nav["u_r"],
            nav["v_r"],
            nav["r"],
            cur["vcx"],
            cur["vcy"],
            cur["vcx_dot"],
            cur["vcy_dot"],
            cur["phi_c"],
        )
        px, py = target["p_sigma"]
        out = ctl.control(nav_in, ctl.Target(px, py, mode == "positioning"), self.state, gains)
        if not (math.isfinite(out.tau_u) and math.isfinite(out.tau_r)):
            return self._zero("failsafe")
        self.state = ctl.update(self.state, out.Q, 1.0 / self.rate, gains)
        F_l, F_r, tau_u, tau_r = thr.deliverable(out.tau_u, out.tau_r, self.thruster)
        return {
            "thrusters/cmd": {
                "tau_u": tau_u,
                "tau_r": tau_r,
                "thrust": [F_l, F_r],
                "failsafe": False,
            },
            "control/debug": self._debug(out, mode),
        }

    @classmethod
    def check_stack(cls, stack: Mapping[str, Any]) -> list[str]:
        """Warn where the gains break (7), (17a) or (33) for the configured current."""
        section = stack["nodes"]
        name = next((n for n, s in section.items() if s.get("type", n) == "controller"), None)
        if name is None:
            return []
        params = section[name]
        model = vehicle_params(stack)
        V_c, _, _, _ = current(stack)
        gains = cls.make_gains(params, model)
        eps = None
        sup = next((s for n, s in section.items() if s.get("type", n) == "supervisor"), None)
        if sup is not None:
            gains = dataclasses.replace(gains, U_d=sup.get("U_d", gains.U_d))
            radii = sup.get("epsilon") or []
            if len(sup.get("waypoints", [])) > 1 and radii:
                eps = min(radii)
        return [f"nodes.{name}.gains: {w}" for w in ctl.check_conditions(model, gains, V_c, eps)]
