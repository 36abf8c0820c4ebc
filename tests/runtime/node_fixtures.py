"""Node types that misbehave on purpose, for tests that run them in a stack's own processes
(``--set nodes.NAME.type=node_fixtures:CLASS``, with this folder on ``PYTHONPATH``)."""

from __future__ import annotations

import os
import sys
import time
from collections.abc import Mapping

from nodes.controller import Controller
from runtime.demo import Filter
from runtime.node import NodeSpec


class SlowController(Controller):
    """The controller with ``busy`` wall seconds of extra work per step: a node too slow for
    its rate (a test fixture: the real nodes never read the wall clock)."""

    PARAMS = {
        **Controller.PARAMS,
        "properties": {
            **Controller.PARAMS["properties"],
            "busy": {"type": "number", "minimum": 0, "default": 0.06},
        },
    }

    def __init__(self, spec: NodeSpec) -> None:
        super().__init__(spec)
        self.busy = float(self.params["busy"])

    def step(self, t: float, inputs: Mapping[str, dict | None]) -> dict[str, dict]:
        time.sleep(self.busy)
        return super().step(t, inputs)


class DiesAtStart(Filter):
    """The demo filter, whose own process (``hil node NAME``) exits with code 7 as it builds
    the node, before it is ready, as one whose device or import fails there does; every other
    process that builds it (to check the stack, to read the graph) goes on."""

    def __init__(self, spec: NodeSpec) -> None:
        super().__init__(spec)
        if sys.argv[1:3] == ["node", spec.name]:  # python -m runtime.cli node NAME ...
            os._exit(7)
