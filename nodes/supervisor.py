"""The mission supervisor: way-point switching (30)-(32), mission state machine, failsafe."""

from __future__ import annotations

import math
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from nodes.common import clip_words, number, rate
from nodes.math.switching import Switching
from runtime import keys
from runtime.node import Node, NodeSpec

POINT = {"type": "array", "items": {"type": "number"}, "minItems": 2, "maxItems": 2}


class Supervisor(Node):
    """Publishes the active way-point (``mission/target``) and the mission state.

    The mission is ``complete`` once every ball was visited in order and the vehicle has stayed
    within ``arrive_radius`` of the last point for ``hold`` seconds; it is ``aborted`` at
    ``timeout`` otherwise (or, with ``hold`` unset, judged at ``timeout``). When ``nav/state``
    is older than ``stale`` seconds the state is ``failsafe`` and the target mode ``hold``,
    which makes the controller command zero thrust; the mission resumes from the same
    way-point when navigation is back.

    Health: the nodes in ``watch`` (default: the stack's navigation and controller, by type or
    by name, so that a user's controller in the controller's place is watched too) are
    tracked by liveliness through ``health/nodes``, which the orchestrator publishes in real
    time, and the controller's output ``thrusters/cmd`` by staleness, ``stale_periods`` periods
    of its configured rate. A watched node that is not alive in a fresh health report, or a
    stale ``thrusters/cmd`` once it has been seen, is failsafe too, and ``mission/status`` says
    which node and why. The mission resumes from the current way-point when every watched node
    is alive again and its output fresh. Without health reports (in-process, lockstep, or the
    orchestrator out of reach) liveliness is not judged, staleness still is. (The thrusters'
    own watchdog zeroes thrust first when the controller dies.)
    """

    STOPS = True
    PARAMS = {
        "type": "object",
        "required": ["waypoints"],
        "properties": {
            "rate": rate(5),
            "waypoints": {"type": "array", "items": POINT, "minItems": 1},
            "epsilon": {
                "type": "array",
                "items": {"type": "number", "exclusiveMinimum": 0},
                "default": [],
            },
            "U_d": number("transit surge speed [m/s]", 0.5, exclusive_minimum=0),
            "arrive_radius": number(
                "distance to the last point that counts as there [m]", 1.0, exclusive_minimum=0
            ),
            "hold": number(
                "time to stay within arrive_radius to complete [s]", exclusive_minimum=0
            ),
            "timeout": number("mission time limit [s]", 600.0, exclusive_minimum=0),
            "stale": number(
                "age of nav/state that triggers failsafe [s]", 0.5, exclusive_minimum=0
            ),
            "stale_periods": number(
                "age of thrusters/cmd that triggers failsafe [periods of the controller]",
                10,
                exclusive_minimum=0,
            ),
            "watch": {
                "type": "array",
                "items": {"type": "string"},
                "description": "nodes whose loss is failsafe (default: navigation, controller)",
            },
            "report_recording": {
                "type": "boolean",
                "default": False,
                "description": "say on mission/status when the recording stopped or stalls",
            },
        },
    }

    def __init__(self, spec: NodeSpec) -> None:
        super().__init__(spec)
        self.declare_rate(self.params["rate"])
        self.declare_input("nav/state", "auv.NavState")
        self.declare_output("mission/target", "auv.MissionTarget", rate=self.rate)
        self.declare_output("mission/status", "auv.MissionStatus", rate=self.rate)
        nodes = spec.stack.get("nodes") or {}
        kinds = {n: (c or {}).get("type", n) for n, c in nodes.items()}
        # a node in the controller's place (by name) is watched as the controller is, whatever
        # its type: safety does not depend on whose controller it is
        default = [n for n, k in kinds.items() if {k, n} & {"navigation", "controller"}]
        self.watch = list(self.params.get("watch") or default)
        self.controller = next((n for n, k in kinds.items() if "controller" in (k, n)), None)
        self.cmd_stale = None
        if self.controller is not None:
            rate_hz = float((nodes[self.controller] or {}).get("rate", 25.0))
            self.cmd_stale = self.params["stale_periods"] / rate_hz
            self.declare_input("thrusters/cmd", "auv.ThrusterCmd")
        self.declare_input(keys.HEALTH, "hil.NodeHealth")
        self.declare_input("bridge/status", "auv.BridgeStatus")
        self.health_stale = 1.0
        """A health report older than this [s] is ignored (orchestrator out of reach)."""
        waypoints = self.params["waypoints"]
        self.switching = Switching.create(waypoints, self.params["epsilon"])
        self.reached: list[dict] = []
        self.state = "idle"
        self.reason = "waiting for navigation"
        self.inside_since: float | None = None

    def _judge(self, t: float, distance: float) -> None:
        p = self.params
        all_balls = self.switching.final
        inside = all_balls and distance <= p["arrive_radius"]
        if inside and self.inside_since is None:
            self.inside_since = t
        elif not inside:
            self.inside_since = None
        if p.get("hold") is not None and inside and t - self.inside_since >= p["hold"]:
            self._finish(True, f"complete: within {p['arrive_radius']:g} m for {p['hold']:g} s")
        elif t >= p["timeout"]:
            ok = inside if p.get("hold") is None else False
            why = (
                f"timeout at {t:g} s: "
                + ("within" if inside else "not within")
                + f" {p['arrive_radius']:g} m of the last point"
                + ("" if all_balls else f", {len(self.reached)} of {self.switching.n - 1} balls")
            )
            self._finish(ok, why)

    def _finish(self, ok: bool, reason: str) -> None:
        self.state = "complete" if ok else "aborted"
        self.reason = reason
        self.request_stop(ok, reason)

    def recording_note(self, t: float, health: dict | None) -> str:
        """With ``report_recording``: the recorder's trouble from a fresh ``health/nodes``
        (real time only), for mission/status; else ''. The mission itself goes on."""
        if not self.params["report_recording"] or health is None:
            return ""
        if t - self.stamp_time(health) > self.health_stale:
            return ""
        for entry in health["nodes"]:
            if entry["name"] == "recorder" and entry["state"] in ("failed", "degraded"):
                what = "stopped" if entry["state"] == "failed" else "degraded"
                return f"; recording {what} at t = {entry['since']:.1f} s: {entry['reason']}"
        return ""

    def thruster_note(self, t: float, bridge: dict | None) -> str:
        """What the thrusters say when they are not simply armed and commanded (their watchdog
        zeroing thrust, an e-stop, disarmed, no device), for mission/status; else ''."""
        if bridge is None or t - self.stamp_time(bridge) > self.params["stale"]:
            return ""
        if bridge["state"] == "armed" and not bridge["watchdog"]:
            return ""
        flags = "watchdog, zero thrust" if bridge["watchdog"] else "zero thrust"
        return f"; thrusters {bridge['state']} ({flags}): {bridge['reason']}"

    def unhealthy(self, t: float, inputs: Mapping[str, dict | None]) -> str | None:
        """Why a watched node counts as lost (liveliness, or its output stale), else None."""
        health = inputs.get(keys.HEALTH)
        if health is not None and t - self.stamp_time(health) <= self.health_stale:
            for entry in health["nodes"]:
                if entry["name"] in self.watch and not entry["alive"]:
                    return f"{entry['name']} is down ({entry['state']}: {entry['reason']})"
        cmd = inputs.get("thrusters/cmd")
        stale = self.cmd_stale
        if stale is not None and cmd is not None and t - self.stamp_time(cmd) > stale:
            return f"{self.controller}: thrusters/cmd is stale"
        return None

    def step(self, t: float, inputs: Mapping[str, dict | None]) -> dict[str, dict]:
        nav = inputs["nav/state"]
        sw = self.switching
        last = sw.waypoints[-1]
        mode = "positioning" if sw.final else "transit"
        distance = 0.0
        lost = None if self.state in ("complete", "aborted", "idle") else self.unhealthy(t, inputs)
        if self.state in ("complete", "aborted"):
            mode = "hold"
        elif nav is None or t - self.stamp_time(nav) > self.params["stale"]:
            if self.state != "idle":
                self.state, self.reason = "failsafe", lost or "nav/state is stale"
            mode = "hold"
        elif lost is not None:
            self.state, self.reason = "failsafe", lost
            mode = "hold"
        else:
            p = (nav["x"], nav["y"])
            before = sw.sigma
            self.switching = sw = sw.step(p)
            if sw.sigma != before:
                self.reached.append({"index": before, "t": t})
            mode = "positioning" if sw.final else "transit"
            distance = math.hypot(p[0] - last[0], p[1] - last[1])
            self.state = mode if sw.final else "running"
            self.reason = f"heading for way-point {sw.sigma + 1} of {sw.n}"
            self._judge(t, distance)
        i = sw.sigma
        reason = self.reason + self.thruster_note(t, inputs["bridge/status"])
        reason += self.recording_note(t, inputs.get(keys.HEALTH))
        return {
            "mission/target": {
                "sigma": i,
                "n": sw.n,
                "p_sigma": list(sw.p_sigma),
                "epsilon": sw.radii[i] if i < len(sw.radii) else 0.0,
                "mode": mode,
                "U_d": self.params["U_d"],
            },
            "mission/status": {
                "state": self.state,
                "reason": clip_words(reason),
                "sigma": i,
                "distance": distance,
                "reached": list(self.reached),
            },
        }

    @classmethod
    def summarize(cls, stack: Mapping[str, Any], mcap_path: Path) -> list[str]:
        """The mission summary of a recorded run (balls, final distance, heading, V^c)."""
        from nodes.report import mission_figures, summary_lines  # MCAP reading: after a run only

        return summary_lines(mission_figures(stack, Path(mcap_path)))

    @classmethod
    def check_figures(cls, stack: Mapping[str, Any], mcap_path: Path) -> dict[str, Any]:
        """The mission criteria for ``hil check`` (nodes/report.py), bounded by the spec."""
        from nodes.report import mission_figures

        return mission_figures(stack, Path(mcap_path))

    @classmethod
    def check_plots(cls, stack: Mapping[str, Any], mcap_path: Path, folder: Path) -> list[Path]:
        """The paper-style figures of ``hil check --plots`` (nodes/plots.py, needs matplotlib)."""
        from nodes.plots import write_all

        return write_all(stack, Path(mcap_path), Path(folder))
