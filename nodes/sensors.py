"""Sensor emulation: sample the true state at each sensor's rate and corrupt it with noise.

Faults (nodes/faults.py) come after the noise chain: from the stack file
(``nodes.sensors.<sensor>.faults: [{type: stuck, start: 10, duration: 5}, ...]``) and at run
time from ``faults/inject/<node>`` (``hil fault sensors TYPE --target <sensor>``). Every start,
end and refusal is published on ``faults/events/<node>``; ``garbage`` publishes bad bytes on the
sensor's own topic.
"""

from __future__ import annotations

import logging
from collections.abc import Mapping

from nodes.common import number, rate, wrap
from nodes.faults import Fault, FaultSet, Garbage, faults_schema
from nodes.math.noise import make_noise
from runtime import keys
from runtime.binding import Raw
from runtime.node import NS, Node, NodeSpec, period_ns

log = logging.getLogger("hil.sensors")

SENSORS = {
    # name: (topic, type, fields of truth/state, default rate [Hz])
    "position": ("sensors/position", "auv.Position", ("x", "y"), 10),
    "heading": ("sensors/heading", "auv.Heading", ("psi",), 25),
    "velocity": ("sensors/velocity", "auv.Velocity", ("u_r", "v_r"), 10),
    "gyro": ("sensors/gyro", "auv.Gyro", ("r",), 50),
}

NOISE_SCHEMA = {
    "type": "object",
    "default": {},
    "description": "noise models, applied in the order uniform, gaussian, bias, delay, dropout",
    "properties": {
        "uniform": number("zero-mean uniform noise, fraction of the measurement", minimum=0),
        "gaussian": number("standard deviation (units of the measurement)", minimum=0),
        "bias": number("constant offset (units of the measurement)"),
        "delay": {"type": "integer", "minimum": 0, "description": "delay in samples"},
        "dropout": number("probability a sample is lost", minimum=0, maximum=1),
    },
}


def _sensor_schema(default_rate: float) -> dict:
    return {
        "type": "object",
        "default": {},
        "properties": {
            "rate": rate(default_rate),
            "enabled": {"type": "boolean", "default": True},
            "noise": NOISE_SCHEMA,
            "faults": faults_schema(),
        },
    }


class Sensors(Node):
    """Position fix, heading (wrapped to [-pi, pi] as a compass gives it), water-relative
    velocity and yaw rate, each with its own noise chain and its own seeded generator."""

    ORIGIN = True

    PARAMS = {
        "type": "object",
        "properties": {
            "rate": rate(50),
            **{name: _sensor_schema(spec[3]) for name, spec in SENSORS.items()},
        },
    }

    def __init__(self, spec: NodeSpec) -> None:
        super().__init__(spec)
        self.declare_rate(self.params["rate"])
        self.declare_input("truth/state", "auv.TruthState")
        self.channels = []
        self.events_topic = keys.fault_events(self.name)
        self.inject_topic = keys.fault_inject(self.name)
        self.declare_output(self.events_topic, "hil.FaultEvent")
        self.declare_input(self.inject_topic, "hil.FaultCommand")
        configured = []
        for name, (topic, type_name, keys_, _) in SENSORS.items():
            cfg = self.params[name]
            if not cfg["enabled"]:
                continue
            self.declare_output(topic, type_name, rate=cfg["rate"])
            if round(1e9 / cfg["rate"]) % self.period_ns:
                raise ValueError(
                    f"{name}.rate: {cfg['rate']} Hz is not a divisor of {self.rate} Hz"
                )
            self.channels.append(
                (name, topic, keys_, cfg["rate"], make_noise(cfg["noise"], self.rng(name)))
            )
            configured += [Fault.from_config(f, name) for f in cfg["faults"]]
        self.faults = FaultSet(self.name, configured, self.rng("faults"))
        self.last_inject = -1

    def _inject(self, t: float, command: dict | None) -> None:
        """Schedule a run-time fault request once (by seq); refuse an unknown sensor."""
        if command is None or command["seq"] <= self.last_inject:
            return
        self.last_inject = command["seq"]
        request = command["fault"]
        sensors = [c[0] for c in self.channels]
        if request["target"] not in sensors:
            self.faults.refuse(t, request, f"no sensor {request['target']!r} (have {sensors})")
            return
        self.faults.add(Fault.from_config(request, request["target"], "runtime"))

    def step(self, t: float, inputs: Mapping[str, dict | None]) -> dict[str, dict | Raw]:
        command = inputs.get(self.inject_topic)
        if command is not None:
            self._inject(t, command)
        out: dict[str, dict | Raw] = {}
        faults = self.faults
        events = faults.update(t)
        if events:
            for event in events:
                log.warning("%s: fault %s %s on %s at t = %.3f s", self.name, event["fault"],
                            event["event"], event["target"], t)  # fmt: skip
            out[self.events_topic] = {"events": events}
        truth = inputs["truth/state"]
        if truth is None:
            return out
        t_ns = round(t * NS)
        for name, topic, fields_, rate_hz, noise in self.channels:
            if t_ns % period_ns(rate_hz):
                continue
            sample = noise(tuple([wrap(truth[k]) if k == "psi" else truth[k] for k in fields_]))
            if sample is None:
                continue
            sample = faults.apply(t, name, sample)
            if isinstance(sample, tuple):
                out[topic] = dict(zip(fields_, sample, strict=True))
            elif isinstance(sample, Garbage):
                out[topic] = Raw(faults.garbage(sample.kind, fields_))
        return out
