"""Sensor emulation: sample the true state at each sensor's rate and corrupt it with noise."""

from __future__ import annotations

from collections.abc import Mapping

from nodes.common import number, rate, wrap
from nodes.math.noise import make_noise
from runtime.node import Node, NodeSpec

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
                (topic, keys_, cfg["rate"], make_noise(cfg["noise"], self.rng(name)))
            )

    def step(self, t: float, inputs: Mapping[str, dict | None]) -> dict[str, dict]:
        truth = inputs["truth/state"]
        if truth is None:
            return {}
        out = {}
        for topic, fields_, rate_hz, noise in self.channels:
            if not self.due(t, rate_hz):
                continue
            clean = tuple(wrap(truth[k]) if k == "psi" else truth[k] for k in fields_)
            sample = noise(clean)
            if sample is not None:
                out[topic] = dict(zip(fields_, sample, strict=True))
        return out
