"""Navigation: the ocean-current observer (18)-(19) on position fixes, and the state estimate."""

from __future__ import annotations

from collections.abc import Mapping

from nodes.common import number, rate, unwrap
from nodes.math.observer import (
    CurrentObserver,
    CurrentSmoother,
    ObserverGains,
    V_c,
    V_c_dot,
    phi_c,
    phi_c_dot,
)
from runtime.node import Node, NodeSpec

SENSOR_TOPICS = {
    "sensors/position": "auv.Position",
    "sensors/heading": "auv.Heading",
    "sensors/velocity": "auv.Velocity",
    "sensors/gyro": "auv.Gyro",
}


class Navigation(Node):
    """Runs the observer at its rate with the latest u_r, v_r, psi and takes each new fix once.

    ``nav/state`` carries the observer's position (x^, y^), the heading unwrapped to a
    continuous signal, and the measured u_r, v_r, r. ``nav/current`` carries the current the
    controller uses (the observer estimate through the optional smoother of observer.py, with
    its analytic derivative), V^_c, a continuous phi^_c (Lemma 3.2) and the residuals x~, y~.

    Between fixes the observer dead-reckons, but not for ever: when heading, velocity or yaw
    rate are older than ``stale``, or the last fix older than ``fix_timeout``, nothing is
    published, so that the controller and the supervisor see navigation as lost (failsafe)
    instead of steering on held values.
    """

    PARAMS = {
        "type": "object",
        "properties": {
            "rate": rate(50),
            "current_rate": number("nav/current rate [Hz]", 10, exclusive_minimum=0),
            "observer": {
                "type": "object",
                "default": {},
                "properties": {
                    k: number(f"observer gain {k}", 1.0, exclusive_minimum=0)
                    for k in ("kx1", "kx2", "ky1", "ky2")
                },
            },
            "smoother_omega": number(
                "current smoother bandwidth [rad/s]; 0: none", 0.05, minimum=0
            ),
            "stale": number(
                "age of heading, velocity or yaw rate that stops the estimate [s]",
                0.5,
                exclusive_minimum=0,
            ),
            "fix_timeout": number(
                "age of the last position fix that stops the estimate [s]",
                5.0,
                exclusive_minimum=0,
            ),
        },
    }

    def __init__(self, spec: NodeSpec) -> None:
        super().__init__(spec)
        self.declare_rate(self.params["rate"])
        for topic, type_name in SENSOR_TOPICS.items():
            self.declare_input(topic, type_name)
        self.declare_output("nav/state", "auv.NavState", rate=self.rate)
        self.declare_output("nav/current", "auv.Current", rate=self.params["current_rate"])
        self.observer = CurrentObserver(ObserverGains(**self.params["observer"]))
        self.smoother = CurrentSmoother(self.params["smoother_omega"])
        self.fix_seq = -1
        self.psi = 0.0
        self.phi_c = 0.0

    def step(self, t: float, inputs: Mapping[str, dict | None]) -> dict[str, dict]:
        pos = inputs["sensors/position"]
        head = inputs["sensors/heading"]
        vel = inputs["sensors/velocity"]
        gyro = inputs["sensors/gyro"]
        if pos is None or head is None or vel is None or gyro is None:
            return {}
        params = self.params
        stale = params["stale"]
        stamp_time = self.stamp_time
        if (
            t - stamp_time(pos) > params["fix_timeout"]
            or t - stamp_time(head) > stale
            or t - stamp_time(vel) > stale
            or t - stamp_time(gyro) > stale
        ):
            return {}
        fix = pos["seq"] != self.fix_seq
        self.fix_seq = pos["seq"]
        psi = head["psi"]
        self.psi = unwrap(psi, self.psi)
        u_r, v_r = vel["u_r"], vel["v_r"]
        dt = 1.0 / self.rate
        observer = self.observer
        current = observer.advance(
            pos["x"] if fix else None, pos["y"] if fix else None, u_r, v_r, psi, dt
        )
        vcx, vcy, vcx_dot, vcy_dot = self.smoother.advance(*current, dt)
        out = {
            "nav/state": {
                "x": observer.x_hat,
                "y": observer.y_hat,
                "psi": self.psi,
                "u_r": u_r,
                "v_r": v_r,
                "r": gyro["r"],
            }
        }
        if self.due(t, params["current_rate"]):
            self.phi_c = phi_c(vcx, vcy, self.phi_c)
            out["nav/current"] = {
                "vcx": vcx,
                "vcy": vcy,
                "V_c": V_c(vcx, vcy),
                "phi_c": self.phi_c,
                "vcx_dot": vcx_dot,
                "vcy_dot": vcy_dot,
                "V_c_dot": V_c_dot(vcx, vcy, vcx_dot, vcy_dot),
                "phi_c_dot": phi_c_dot(vcx, vcy, vcx_dot, vcy_dot),
                "x_tilde": observer.x_tilde,
                "y_tilde": observer.y_tilde,
            }
        return out
