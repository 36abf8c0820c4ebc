"""The serial backend: a thruster microcontroller on a serial line (protocol.py framing).

Each node step reads what the device sent (without blocking), writes one SET_THRUST frame and,
once per ``heartbeat_period``, a HEARTBEAT. The link counts as lost on a read or write error
(cable pulled, USB gone, pty closed) or when no valid frame arrived for ``link_timeout``; the
port is then closed and reopened every ``reconnect_period`` until it answers. A reopened link
starts with DISARM and neutral setpoints: the node re-arms only on an explicit arm command.
"""

from __future__ import annotations

import logging
from collections.abc import Mapping, Sequence
from typing import Any

import serial

from nodes.bridge import protocol as proto
from nodes.bridge.backend import BackendTelemetry, ThrusterBackend
from nodes.bridge.thrustmap import ThrustMap

log = logging.getLogger("hil.bridge.serial")

SERIAL_SCHEMA: dict = {
    "type": "object",
    "default": {},
    "properties": {
        "port": {"type": "string", "default": "/dev/ttyUSB0", "description": "device path"},
        "baud": {"type": "integer", "minimum": 1200, "default": 115200, "description": "[bit/s]"},
        "write_timeout": {
            "type": "number",
            "exclusiveMinimum": 0,
            "default": 0.05,
            "description": "longest a write may take before the link counts as lost [s] "
            "(pyserial checks it even after a complete write: keep it well above scheduling "
            "jitter)",
        },
        "link_timeout": {
            "type": "number",
            "exclusiveMinimum": 0,
            "default": 0.5,
            "description": "no valid frame from the device for this long: link lost [s]",
        },
        "reconnect_period": {
            "type": "number",
            "exclusiveMinimum": 0,
            "default": 1.0,
            "description": "time between attempts to reopen a lost port [s]",
        },
        "heartbeat_period": {
            "type": "number",
            "exclusiveMinimum": 0,
            "default": 0.2,
            "description": "[s]",
        },
        "setpoint": {
            "type": "string",
            "enum": ["pwm", "rpm"],
            "default": "pwm",
            "description": "unit of SET_THRUST: ESC pulse width [us] or shaft speed [rpm]",
        },
    },
}

_KIND = {"pwm": proto.SetpointKind.PWM_US, "rpm": proto.SetpointKind.RPM}


class SerialBackend(ThrusterBackend):
    """Thrusters behind a microcontroller that speaks the framed protocol of protocol.py."""

    name = "serial"

    def __init__(self, params: Mapping[str, Any], maps: Sequence[ThrustMap]) -> None:
        super().__init__(len(maps))
        self.params = params
        self.maps = list(maps)
        self.unit = params["setpoint"]
        self.kind = _KIND[self.unit]
        self.port: serial.Serial | None = None
        self.decoder = proto.FrameDecoder()
        self.telemetry: proto.Telemetry | None = None
        self.setpoints = tuple(m.neutral_setpoint(self.unit) for m in self.maps)
        self.counters = {"malformed": 0, "link_losses": 0, "reconnects": 0, "opens": 0}
        self._next_attempt = 0.0
        self._last_rx = 0.0
        self._next_heartbeat = 0.0
        self._heartbeats = 0
        self._open_error: str | None = None

    def limits(self) -> list[tuple[float, float]]:
        return [m.plant_limits() for m in self.maps]

    # --- the link ---
    def _open(self, t: float) -> None:
        try:
            port = serial.Serial(
                self.params["port"],
                self.params["baud"],
                timeout=0,
                write_timeout=self.params["write_timeout"],
                exclusive=True,
            )
        except (serial.SerialException, OSError, ValueError) as error:
            self._next_attempt = t + self.params["reconnect_period"]
            if str(error) != self._open_error:
                log.warning("cannot open %s: %s (retrying)", self.params["port"], error)
                self._open_error = str(error)
            return
        self._open_error = None
        self.port = port
        self.decoder = proto.FrameDecoder()
        self.telemetry = None
        self._last_rx = t
        self._next_heartbeat = t
        if self.counters["opens"]:
            self.counters["reconnects"] += 1
        self.counters["opens"] += 1
        log.info("opened %s at %d bit/s", self.params["port"], self.params["baud"])
        neutral = tuple(m.neutral_setpoint(self.unit) for m in self.maps)
        self._write(t, proto.encode(proto.Arm(False)) + self._setpoint_frame(neutral))

    def _lost(self, t: float, why: str) -> None:
        log.warning("link to %s lost: %s", self.params["port"], why)
        self.counters["link_losses"] += 1
        if self.port is not None:
            try:
                self.port.close()
            except (serial.SerialException, OSError):
                pass
        self.port = None
        self.telemetry = None
        self._next_attempt = t + self.params["reconnect_period"]

    def _write(self, t: float, data: bytes) -> None:
        if self.port is None:
            return
        try:
            self.port.write(data)
        except (serial.SerialException, OSError) as error:
            self._lost(t, f"write failed: {error}")

    def service(self, t: float) -> None:
        if self.port is None:
            if t >= self._next_attempt:
                self._open(t)
            return
        try:
            data = self.port.read(4096)
        except (serial.SerialException, OSError) as error:
            self._lost(t, f"read failed: {error}")
            return
        frames = self.decoder.feed(data) if data else self.decoder.idle()
        for frame in frames:
            try:
                message = proto.decode(frame)
            except proto.ProtocolError:
                self.counters["malformed"] += 1
                continue
            if isinstance(message, proto.Telemetry):
                if len(message.thrusters) != self.n:
                    self.counters["malformed"] += 1
                    continue
                self.telemetry = message
                self._last_rx = t
            elif isinstance(message, proto.Heartbeat):
                self._last_rx = t
            else:
                self.counters["malformed"] += 1
        if t - self._last_rx > self.params["link_timeout"]:
            self._lost(t, f"no valid frame for {t - self._last_rx:.3f} s")
            return
        if t >= self._next_heartbeat:
            self._next_heartbeat = t + self.params["heartbeat_period"]
            self._heartbeats += 1
            self._write(t, proto.encode(proto.Heartbeat(self._heartbeats)))

    def is_connected(self) -> bool:
        return self.port is not None and self.telemetry is not None

    # --- commands ---
    def arm(self, t: float) -> None:
        self._write(t, proto.encode(proto.Arm(True)))

    def disarm(self, t: float) -> None:
        self._write(t, proto.encode(proto.Arm(False)))

    def _setpoint_frame(self, values: Sequence[int]) -> bytes:
        return proto.encode(proto.SetThrust(self.kind, tuple(values)))

    def set_thrust(self, t: float, thrust: Sequence[float]) -> None:
        self.setpoints = tuple(
            m.setpoint(F, self.unit) for m, F in zip(self.maps, thrust, strict=True)
        )
        self._write(t, self._setpoint_frame(self.setpoints))

    def read_telemetry(self) -> BackendTelemetry:
        counters = {
            "frames": self.decoder.frames,
            "crc_errors": self.decoder.crc_errors,
            "length_errors": self.decoder.length_errors,
            "skipped_bytes": self.decoder.skipped,
            **self.counters,
        }
        tel = self.telemetry
        if tel is None:
            return BackendTelemetry(
                thrust=(0.0,) * self.n, armed=False, setpoint=self.setpoints, counters=counters
            )
        rpm = tuple(float(x.rpm) for x in tel.thrusters)
        return BackendTelemetry(
            thrust=tuple(m.thrust(r, "rpm") for m, r in zip(self.maps, rpm, strict=True)),
            armed=tel.armed,
            faults=tuple(f.name for f in proto.Fault if f in tel.faults),
            setpoint=self.setpoints,
            rpm=rpm,
            current=tuple(x.current for x in tel.thrusters),
            voltage=tel.voltage,
            counters={**counters, "device_rx_errors": tel.rx_errors},
        )

    def close(self) -> None:
        if self.port is None:
            return
        neutral = tuple(m.neutral_setpoint(self.unit) for m in self.maps)
        self._write(0.0, self._setpoint_frame(neutral) + proto.encode(proto.Arm(False)))
        if self.port is not None:
            try:
                self.port.flush()
                self.port.close()
            except (serial.SerialException, OSError):
                pass
        self.port = None
