"""``hil new node NAME [--dir DIR]``: a small package with one node in the controller's place.

It writes a node (declared inputs and outputs, rate, ``PARAMS``, ``step``), its ``auv_hil.nodes``
entry point, a unit test that steps it with no network, and a stack file that extends a shipped
scenario with the node in the controller's place: ``pip install -e DIR``, then ``hil sim
DIR/NAME.yaml`` runs it and ``hil check`` judges the run by that scenario's spec.
"""

from __future__ import annotations

import argparse
import re
from pathlib import Path

from runtime.config import ConfigError, shipped_configs

SCENARIO = "positioning"
"""The shipped scenario the new stack extends by default (``--extends``)."""

_NAME = re.compile(r"^[a-z][a-z0-9_]{0,39}$")

PYPROJECT = """\
[build-system]
requires = ["setuptools>=68"]
build-backend = "setuptools.build_meta"

[project]
name = "{dist}"
version = "0.1.0"
description = "{title}: a node for auv-hil"
requires-python = ">=3.11"
dependencies = ["auv-hil"]

[project.optional-dependencies]
test = ["pytest>=8"]

# `type: {name}` in a stack file finds the class through this entry point
[project.entry-points."auv_hil.nodes"]
{name} = "{name}.node:{cls}"

[tool.setuptools.packages.find]
include = ["{name}*"]
"""

NODE = '''\
"""{title}: a controller for the controller's place of a shipped scenario.

It steers for the active way-point of ``mission/target``: heading towards it and surging at
U_d, slowing down within ``slow_down`` metres of it. Replace the law in ``step`` with yours.
"""

from __future__ import annotations

import math
from collections.abc import Mapping

from runtime.node import Node, NodeSpec

THRUST_MAX = 1500.0  # N, each of the two back thrusters (the Sirene-class model)
ARM = 0.6  # m, lateral distance of each thruster from the centre line


def _gain(description: str, default: float) -> dict:
    return {{"type": "number", "minimum": 0, "default": default, "description": description}}


def wrap(angle: float) -> float:
    """``angle`` [rad] in [-pi, pi)."""
    return (angle + math.pi) % (2.0 * math.pi) - math.pi


def command(tau_u: float, tau_r: float, failsafe: bool = False) -> dict:
    """A ``thrusters/cmd`` payload: surge force tau_u [N] and yaw torque tau_r [N m], allocated
    to the left and right thrusters (tau_u = F_l + F_r, tau_r = ARM (F_r - F_l)) and clipped."""
    left = 0.5 * tau_u - 0.5 * tau_r / ARM
    right = 0.5 * tau_u + 0.5 * tau_r / ARM
    left, right = (max(-THRUST_MAX, min(THRUST_MAX, f)) for f in (left, right))
    return {{
        "tau_u": left + right,
        "tau_r": ARM * (right - left),
        "thrust": [left, right],
        "failsafe": failsafe,
    }}


class {cls}(Node):
    """Heading to the way-point and a surge speed that ramps down near it."""

    PARAMS = {{
        "type": "object",
        "properties": {{
            "rate": {{"type": "number", "exclusiveMinimum": 0, "default": 25}},
            "k_psi": _gain("heading gain [N m/rad]", 1500.0),
            "k_r": _gain("yaw-rate damping [N m s/rad]", 6000.0),
            "k_u": _gain("surge-speed gain [N s/m]", 3000.0),
            "slow_down": _gain("distance under which the speed ramps to zero [m]", 8.0),
        }},
    }}

    def __init__(self, spec: NodeSpec) -> None:
        super().__init__(spec)
        self.declare_rate(self.params["rate"])
        self.declare_input("nav/state", "auv.NavState")
        self.declare_input("mission/target", "auv.MissionTarget")
        self.declare_output("thrusters/cmd", "auv.ThrusterCmd", rate=self.rate)

    def step(self, t: float, inputs: Mapping[str, dict | None]) -> dict[str, dict]:
        nav, target = inputs["nav/state"], inputs["mission/target"]
        if nav is None or target is None or target["mode"] == "hold":
            return {{"thrusters/cmd": command(0.0, 0.0, failsafe=True)}}
        p = self.params
        dx, dy = target["p_sigma"][0] - nav["x"], target["p_sigma"][1] - nav["y"]
        distance = math.hypot(dx, dy)
        heading_error = wrap(math.atan2(dy, dx) - nav["psi"])
        ramp = min(1.0, distance / p["slow_down"]) if p["slow_down"] > 0 else 1.0
        u_d = target["U_d"] * ramp * max(0.0, math.cos(heading_error))
        tau_u = p["k_u"] * (u_d - nav["u_r"])
        tau_r = p["k_psi"] * heading_error - p["k_r"] * nav["r"]
        return {{"thrusters/cmd": command(tau_u, tau_r)}}
'''

TEST = '''\
"""{cls} stepped by hand: no network, no executor, inputs fixed and outputs read."""

from runtime.node import NodeSpec

from {name}.node import {cls}


def stamped(payload: dict) -> dict:
    return {{"stamp": {{"sec": 0, "nsec": 0}}, "seq": 0, **payload}}


def make() -> {cls}:
    defaults = {{k: v["default"] for k, v in {cls}.PARAMS["properties"].items()}}
    return {cls}(NodeSpec("controller", defaults))


NAV = {{"x": 0.0, "y": 0.0, "psi": 0.0, "u_r": 0.0, "v_r": 0.0, "r": 0.0}}


def target(x: float, y: float, mode: str = "transit") -> dict:
    return stamped({{"sigma": 0, "n": 1, "p_sigma": [x, y], "epsilon": 5.0, "mode": mode,
                     "U_d": 0.5}})


def test_no_input_is_zero_thrust() -> None:
    out = make().step(0.0, {{"nav/state": None, "mission/target": None}})["thrusters/cmd"]
    assert out["thrust"] == [0.0, 0.0] and out["failsafe"]


def test_a_point_ahead_is_surge_and_a_point_to_port_turns_left() -> None:
    node = make()
    ahead = node.step(0.0, {{"nav/state": stamped(NAV), "mission/target": target(20, 0)}})
    assert ahead["thrusters/cmd"]["tau_u"] > 0 and ahead["thrusters/cmd"]["tau_r"] == 0
    port = node.step(0.04, {{"nav/state": stamped(NAV), "mission/target": target(0, 20)}})
    assert port["thrusters/cmd"]["tau_r"] > 0  # psi grows towards +y


def test_hold_is_zero_thrust() -> None:
    out = make().step(0.0, {{"nav/state": stamped(NAV), "mission/target": target(20, 0, "hold")}})
    assert out["thrusters/cmd"]["thrust"] == [0.0, 0.0]
'''

STACK = """\
# The shipped scenario {scenario} with {name} in the controller's place, judged by the
# scenario's spec (hil check). `pip install -e .` first, then `hil sim {name}.yaml`.
extends: {scenario}
name: {name}
nodes:
  controller: {{type: {name}}}       # a type other than the base's: none of its keys survive
"""

README = """\
# {name}

A node for auv-hil in the controller's place of the shipped scenario `{scenario}`.

```sh
pip install -e .                 # registers the node type `{name}` (an auv_hil.nodes entry point)
python -m pytest tests           # steps the node by hand, no network
hil sim {name}.yaml --record run.mcap && hil check run.mcap
```
"""


def files(name: str, scenario: str) -> dict[str, str]:
    """The package of node ``name`` as relative path -> text."""
    cls = "".join(part.capitalize() for part in name.split("_"))
    values = {
        "name": name,
        "cls": cls,
        "dist": name.replace("_", "-"),
        "title": name,
        "scenario": scenario,
    }
    return {
        "pyproject.toml": PYPROJECT.format(**values),
        "README.md": README.format(**values),
        f"{name}.yaml": STACK.format(**values),
        f"{name}/__init__.py": f'"""{name}: a node for auv-hil."""\n',
        f"{name}/node.py": NODE.format(**values),
        f"tests/test_{name}.py": TEST.format(**values),
    }


def new_node(name: str, folder: Path, scenario: str = SCENARIO) -> list[Path]:
    """Write the package of node ``name`` into ``folder`` (which must not hold one of its
    files already); the paths written."""
    if not _NAME.match(name):
        raise ConfigError(
            f"hil new node {name!r}: a node name is a Python package name: lower-case letters, "
            "digits and '_', starting with a letter"
        )
    shipped = shipped_configs()
    if scenario not in shipped:
        raise ConfigError(
            f"--extends {scenario}: no shipped scenario of that name "
            f"(shipped: {', '.join(shipped)})"
        )
    content = files(name, scenario)
    there = [folder / rel for rel in content if (folder / rel).exists()]
    if there:
        raise ConfigError(f"hil new node: {there[0]} exists already; nothing written")
    written = []
    for rel, text in content.items():
        path = folder / rel
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(text)
        written.append(path)
    return written


def cmd_new(args: argparse.Namespace) -> int:
    """``hil new node``: write the package and say what to do next."""
    folder = Path(args.dir) if args.dir else Path(args.name)
    written = new_node(args.name, folder, args.extends)
    for path in written:
        print(f"wrote {path}")
    print(
        f"next: pip install -e {folder} && hil sim {folder / (args.name + '.yaml')} "
        f"--record run.mcap && hil check run.mcap"
    )
    return 0


def add_parser(sub: argparse._SubParsersAction) -> None:
    """Register ``hil new node NAME [--dir DIR] [--extends SCENARIO]``."""
    p = sub.add_parser("new", help="write a new node package from a template")
    kinds = p.add_subparsers(dest="kind", required=True)
    node = kinds.add_parser(
        "node", help="a node in the controller's place of a shipped scenario, as a package"
    )
    node.add_argument("name", help="node (and package) name, e.g. my_pid")
    node.add_argument("--dir", help="where to write the package (default: ./NAME)")
    node.add_argument(
        "--extends",
        default=SCENARIO,
        metavar="SCENARIO",
        help=f"the shipped scenario the stack file extends (default {SCENARIO})",
    )
    node.set_defaults(func=cmd_new)
