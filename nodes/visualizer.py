"""Foxglove well-known types for the 3D panel: frames, pose, way-point balls, path, current.

The paper's frame {U} is north-east-down; Foxglove's 3D panel is z-up. ``viz/tf/map`` holds
the fixed map -> world rotation (180 deg about x) so that a top view shows north up and east
to the right; every other frame hangs off ``world``.
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Mapping
from typing import Any

from nodes.common import number, rate
from runtime.node import NS, Node, NodeSpec

ZERO = {"sec": 0, "nsec": 0}
LEVELS = {"complete": 2, "positioning": 2, "running": 2, "idle": 1, "failsafe": 4, "aborted": 5}


def yaw(psi: float) -> dict[str, float]:
    """Quaternion of a rotation by ``psi`` [rad] about z."""
    return {"x": 0.0, "y": 0.0, "z": math.sin(0.5 * psi), "w": math.cos(0.5 * psi)}


def color(r: float, g: float, b: float, a: float = 1.0) -> dict[str, float]:
    return {"r": r, "g": g, "b": b, "a": a}


def pose(x: float, y: float, psi: float = 0.0) -> dict[str, Any]:
    return {"position": {"x": x, "y": y, "z": 0.0}, "orientation": yaw(psi)}


def entity(stamp: dict, entity_id: str, **primitives: list) -> dict[str, Any]:
    """A SceneEntity in ``world`` with every primitive list present (empty unless given)."""
    out = {
        "timestamp": stamp,
        "frame_id": "world",
        "id": entity_id,
        "lifetime": ZERO,
        "frame_locked": False,
        "metadata": [],
    }
    for kind in (
        "arrows",
        "cubes",
        "spheres",
        "cylinders",
        "lines",
        "triangles",
        "texts",
        "models",
    ):
        out[kind] = primitives.get(kind, [])
    return out


class Visualizer(Node):
    """Publishes ``viz/*`` for Foxglove from the truth, the estimate and the mission."""

    PARAMS = {
        "type": "object",
        "properties": {
            "rate": rate(10),
            "scene_rate": number("rate of viz/scene and viz/tf/map [Hz]", 1, exclusive_minimum=0),
            "path_points": {
                "type": "integer",
                "minimum": 2,
                "default": 900,
                "description": "true positions kept for the path (one a second)",
            },
            "arrow_scale": number("current arrow length per m/s [s]", 20.0, exclusive_minimum=0),
        },
    }

    def __init__(self, spec: NodeSpec) -> None:
        super().__init__(spec)
        self.declare_rate(self.params["rate"])
        for topic, type_name in (
            ("truth/state", "auv.TruthState"),
            ("nav/state", "auv.NavState"),
            ("nav/current", "auv.Current"),
            ("mission/status", "auv.MissionStatus"),
        ):
            self.declare_input(topic, type_name)
        scene = self.params["scene_rate"]
        self.declare_output("viz/tf/map", "foxglove.FrameTransform", rate=scene)
        self.declare_output("viz/tf/truth", "foxglove.FrameTransform", rate=self.rate)
        self.declare_output("viz/tf/estimate", "foxglove.FrameTransform", rate=self.rate)
        self.declare_output("viz/pose", "foxglove.PoseInFrame", rate=self.rate)
        self.declare_output("viz/scene", "foxglove.SceneUpdate", rate=scene)
        self.declare_output("viz/log", "foxglove.Log")
        sup = next(
            (s for n, s in spec.stack.get("nodes", {}).items() if s.get("type", n) == "supervisor"),
            {},
        )
        self.waypoints = [tuple(p) for p in sup.get("waypoints", [])]
        self.radii = [*(sup.get("epsilon") or []), sup.get("arrive_radius", 1.0)]
        self.path: deque[dict] = deque(maxlen=self.params["path_points"])
        self.last_state: str | None = None

    @staticmethod
    def _tf(stamp: dict, parent: str, child: str, x: float, y: float, rotation: dict) -> dict:
        return {
            "timestamp": stamp,
            "parent_frame_id": parent,
            "child_frame_id": child,
            "translation": {"x": x, "y": y, "z": 0.0},
            "rotation": rotation,
        }

    def step(self, t: float, inputs: Mapping[str, dict | None]) -> dict[str, dict]:
        t_ns = self.epoch_ns + round(t * NS)
        stamp = {"sec": t_ns // NS, "nsec": t_ns % NS}
        out: dict[str, dict] = {}
        truth, nav = inputs["truth/state"], inputs["nav/state"]
        if truth is not None:
            out["viz/tf/truth"] = self._tf(
                stamp, "world", "vehicle", truth["x"], truth["y"], yaw(truth["psi"])
            )
        if nav is not None:
            out["viz/tf/estimate"] = self._tf(
                stamp, "world", "vehicle_estimate", nav["x"], nav["y"], yaw(nav["psi"])
            )
            out["viz/pose"] = {
                "timestamp": stamp,
                "frame_id": "world",
                "pose": pose(nav["x"], nav["y"], nav["psi"]),
            }
        status = inputs["mission/status"]
        if status is not None and status["state"] != self.last_state:
            self.last_state = status["state"]
            out["viz/log"] = {
                "timestamp": stamp,
                "level": LEVELS.get(status["state"], 2),
                "message": f"{status['state']}: {status['reason']}",
                "name": self.name,
                "file": "",
                "line": 0,
            }
        if self.due(t, self.params["scene_rate"]):
            if truth is not None:
                self.path.append({"x": truth["x"], "y": truth["y"], "z": 0.0})
            out["viz/tf/map"] = self._tf(
                stamp, "map", "world", 0.0, 0.0, {"x": 1.0, "y": 0.0, "z": 0.0, "w": 0.0}
            )
            out["viz/scene"] = {"deletions": [], "entities": self._scene(stamp, inputs)}
        return out

    def _scene(self, stamp: dict, inputs: Mapping[str, dict | None]) -> list[dict]:
        balls = [
            {
                "pose": pose(x, y),
                "size": {"x": 2 * r, "y": 2 * r, "z": 0.2},
                "bottom_scale": 1.0,
                "top_scale": 1.0,
                "color": color(0.2, 0.6, 1.0, 0.25 if i < len(self.waypoints) - 1 else 0.5),
            }
            for i, ((x, y), r) in enumerate(zip(self.waypoints, self.radii, strict=False))
        ]
        entities = [entity(stamp, "waypoints", cylinders=balls)]
        if len(self.path) >= 2:
            line = {
                "type": 0,
                "pose": pose(0.0, 0.0),
                "thickness": 0.3,
                "scale_invariant": False,
                "points": list(self.path),
                "color": color(1.0, 0.8, 0.1),
                "colors": [],
                "indices": [],
            }
            entities.append(entity(stamp, "path", lines=[line]))
        cur, truth = inputs["nav/current"], inputs["truth/state"]
        if cur is not None and truth is not None and cur["V_c"] > 0:
            length = self.params["arrow_scale"] * cur["V_c"]
            arrow = {
                "pose": pose(truth["x"], truth["y"], cur["phi_c"]),
                "shaft_length": length,
                "shaft_diameter": 0.4,
                "head_length": 2.0,
                "head_diameter": 1.2,
                "color": color(0.1, 0.9, 0.4),
            }
            entities.append(entity(stamp, "current", arrows=[arrow]))
        return entities
