"""Three small generic nodes (a source, a filter, a sink) that exercise the runtime without an AUV.

They are used by the runtime's tests and by ``configs/demo.yaml``.
"""

from __future__ import annotations

import math
import time
from collections.abc import Mapping

from runtime.node import Node, NodeSpec


class Source(Node):
    """A sine of ``frequency`` [Hz] plus seeded Gaussian noise of standard deviation ``noise``;
    each step holds the CPU for ``busy`` [s] of wall time first (a slow step, for tests of the
    real-time executor; the output does not depend on it)."""

    PARAMS = {
        "type": "object",
        "properties": {
            "rate": {"type": "number", "exclusiveMinimum": 0, "default": 50},
            "frequency": {"type": "number", "minimum": 0, "default": 0.5},
            "noise": {"type": "number", "minimum": 0, "default": 0.1},
            "busy": {"type": "number", "minimum": 0, "maximum": 1, "default": 0},
        },
    }

    def __init__(self, spec: NodeSpec) -> None:
        super().__init__(spec)
        self.declare_rate(self.params["rate"])
        self.declare_output("signal/raw", "demo.Signal", rate=self.params["rate"])
        self.noise = self.rng("noise")

    def step(self, t: float, inputs: Mapping[str, dict | None]) -> dict[str, dict]:
        if self.params["busy"]:
            until = time.perf_counter() + self.params["busy"]
            while time.perf_counter() < until:
                pass
        clean = math.sin(2 * math.pi * self.params["frequency"] * t)
        return {"signal/raw": {"value": clean + self.params["noise"] * float(self.noise.normal())}}


class Filter(Node):
    """First-order low-pass of ``signal/raw`` with time constant ``tau`` [s]."""

    PARAMS = {
        "type": "object",
        "properties": {
            "rate": {"type": "number", "exclusiveMinimum": 0, "default": 50},
            "tau": {"type": "number", "exclusiveMinimum": 0, "default": 0.2},
        },
    }

    def __init__(self, spec: NodeSpec) -> None:
        super().__init__(spec)
        self.declare_rate(self.params["rate"])
        self.declare_input("signal/raw", "demo.Signal")
        self.declare_output("signal/filtered", "demo.Signal", rate=self.params["rate"])
        self.value = 0.0

    def step(self, t: float, inputs: Mapping[str, dict | None]) -> dict[str, dict]:
        raw = inputs["signal/raw"]
        if raw is not None:
            self.value += (raw["value"] - self.value) / (1.0 + self.params["tau"] * self.rate)
        return {"signal/filtered": {"value": self.value}}


class Sink(Node):
    """Counts distinct ``signal/filtered`` messages, reports a summary, stops at ``stop_after``."""

    STOPS = True
    PARAMS = {
        "type": "object",
        "properties": {
            "rate": {"type": "number", "exclusiveMinimum": 0, "default": 10},
            "stop_after": {"type": "number", "exclusiveMinimum": 0},
        },
    }

    def __init__(self, spec: NodeSpec) -> None:
        super().__init__(spec)
        self.declare_rate(self.params["rate"])
        self.declare_input("signal/filtered", "demo.Signal")
        self.declare_output("signal/summary", "demo.Summary", rate=self.params["rate"])
        self.received = 0
        self.last_seq = -1
        self.total = 0.0

    def step(self, t: float, inputs: Mapping[str, dict | None]) -> dict[str, dict]:
        filtered = inputs["signal/filtered"]
        if filtered is not None and filtered["seq"] != self.last_seq:
            self.received += 1
            self.last_seq = filtered["seq"]
            self.total += filtered["value"]
        stop_after = self.params.get("stop_after")
        if stop_after is not None and t >= stop_after:
            self.request_stop(True, f"sink done after {t:g} s")
        mean = self.total / self.received if self.received else 0.0
        return {
            "signal/summary": {"received": self.received, "last_seq": self.last_seq, "mean": mean}
        }
