"""The MAVLink backend: thrusters behind an ArduSub-style autopilot (e.g. a BlueROV2).

The bridge acts as a ground station (system ``source_system``, default 255, which ArduSub
accepts with ``SYSID_MYGCS = 255``). Mapping, documented in docs/thruster-protocol.md:

- arming: COMMAND_LONG MAV_CMD_COMPONENT_ARM_DISARM, param1 = 1 (arm) or 0 (disarm);
- thrust: RC_CHANNELS_OVERRIDE with one RC channel per thruster (``channels``, default 1 and
  2) carrying the pulse width [µs] of the thrust map; the autopilot passes them straight to its
  motor outputs with ``SERVOn_FUNCTION = 50 + channel`` (RCIN1, RCIN2: "RC passthrough"), so
  ArduSub's own mixer does not reinterpret them. Every other channel is UINT16_MAX (ignore);
- telemetry: SERVO_OUTPUT_RAW ``servoN_raw`` of ``servo_outputs`` (default 1 and 2) through the
  inverse map gives thrust; HEARTBEAT ``base_mode & MAV_MODE_FLAG_SAFETY_ARMED`` gives the
  armed state; the link is up while autopilot heartbeats arrive within ``link_timeout``;
- the bridge sends its own HEARTBEAT (MAV_TYPE_GCS) every ``heartbeat_period``, so the
  autopilot's GCS failsafe trips if the bridge dies.
"""

from __future__ import annotations

import logging
from collections.abc import Mapping, Sequence
from typing import Any

from nodes.bridge.backend import BackendTelemetry, ThrusterBackend
from nodes.bridge.thrustmap import ThrustMap

log = logging.getLogger("hil.bridge.mavlink")

UINT16_MAX = 65535
"""RC_CHANNELS_OVERRIDE: leave this channel alone."""

MAVLINK_SCHEMA: dict = {
    "type": "object",
    "default": {},
    "properties": {
        "connection": {
            "type": "string",
            "default": "udpin:0.0.0.0:14550",
            "description": "pymavlink connection string (udpin:HOST:PORT, /dev/ttyACM0, ...)",
        },
        "baud": {"type": "integer", "minimum": 1200, "default": 115200},
        "source_system": {"type": "integer", "minimum": 1, "maximum": 255, "default": 255},
        "source_component": {"type": "integer", "minimum": 0, "maximum": 255, "default": 190},
        "target_system": {"type": "integer", "minimum": 1, "maximum": 255, "default": 1},
        "target_component": {"type": "integer", "minimum": 0, "maximum": 255, "default": 1},
        "channels": {
            "type": "array",
            "items": {"type": "integer", "minimum": 1, "maximum": 8},
            "minItems": 2,
            "maxItems": 2,
            "default": [1, 2],
            "description": "RC channel of the left and right thruster",
        },
        "servo_outputs": {
            "type": "array",
            "items": {"type": "integer", "minimum": 1, "maximum": 16},
            "minItems": 2,
            "maxItems": 2,
            "default": [1, 2],
            "description": "SERVO_OUTPUT_RAW output of the left and right thruster",
        },
        "heartbeat_period": {"type": "number", "exclusiveMinimum": 0, "default": 1.0},
        "link_timeout": {"type": "number", "exclusiveMinimum": 0, "default": 3.0},
    },
}


class MavlinkBackend(ThrusterBackend):
    """Per-thruster PWM through RC passthrough on an ArduSub autopilot."""

    name = "mavlink"

    def __init__(self, params: Mapping[str, Any], maps: Sequence[ThrustMap]) -> None:
        super().__init__(len(maps))
        self.params = params
        self.maps = list(maps)
        self.conn: Any = None
        self.mavlink: Any = None
        self.setpoints = tuple(m.neutral_setpoint("pwm") for m in self.maps)
        self.servo: tuple[int, ...] | None = None
        self.device_armed = False
        self.counters = {"messages": 0, "malformed": 0, "link_losses": 0, "acks": 0}
        self.last_ack: tuple[int, int] | None = None
        self._last_heartbeat: float | None = None
        self._next_heartbeat = 0.0
        self._connected = False

    def limits(self) -> list[tuple[float, float]]:
        return [m.plant_limits() for m in self.maps]

    def _open(self) -> None:
        from pymavlink import mavutil

        self.mavlink = mavutil.mavlink
        self.conn = mavutil.mavlink_connection(
            self.params["connection"],
            baud=self.params["baud"],
            source_system=self.params["source_system"],
            source_component=self.params["source_component"],
            dialect="ardupilotmega",
        )
        log.info("MAVLink on %s", self.params["connection"])

    def service(self, t: float) -> None:
        if self.conn is None:
            try:
                self._open()
            except OSError as error:
                log.warning("cannot open %s: %s", self.params["connection"], error)
                return
        mav = self.mavlink
        target = self.params["target_system"]
        while True:
            try:
                msg = self.conn.recv_match(blocking=False)
            except (OSError, ValueError) as error:
                self.counters["malformed"] += 1
                log.debug("receive error: %s", error)
                continue
            if msg is None:
                break
            kind = msg.get_type()
            if kind == "BAD_DATA":
                self.counters["malformed"] += 1
                continue
            self.counters["messages"] += 1
            if msg.get_srcSystem() != target:
                continue
            if kind == "HEARTBEAT" and msg.type != mav.MAV_TYPE_GCS:
                self._last_heartbeat = t
                self.device_armed = bool(msg.base_mode & mav.MAV_MODE_FLAG_SAFETY_ARMED)
            elif kind == "SERVO_OUTPUT_RAW":
                self.servo = tuple(
                    getattr(msg, f"servo{i}_raw") for i in self.params["servo_outputs"]
                )
            elif kind == "COMMAND_ACK":
                self.counters["acks"] += 1
                self.last_ack = (msg.command, msg.result)
        up = (
            self._last_heartbeat is not None
            and t - self._last_heartbeat <= self.params["link_timeout"]
        )
        if self._connected and not up:
            self.counters["link_losses"] += 1
            log.warning("no autopilot heartbeat for %.1f s", t - (self._last_heartbeat or 0.0))
            self.servo = None
        if up and not self._connected:
            self._next_heartbeat = t  # a udpin link can answer only once the peer has spoken
        self._connected = up
        if t >= self._next_heartbeat:
            self._next_heartbeat = t + self.params["heartbeat_period"]
            self.conn.mav.heartbeat_send(
                mav.MAV_TYPE_GCS, mav.MAV_AUTOPILOT_INVALID, 0, 0, mav.MAV_STATE_ACTIVE
            )

    def is_connected(self) -> bool:
        return self._connected

    def _command_arm(self, value: int) -> None:
        if self.conn is None:
            return
        mav = self.mavlink
        self.conn.mav.command_long_send(
            self.params["target_system"],
            self.params["target_component"],
            mav.MAV_CMD_COMPONENT_ARM_DISARM,
            0,
            value,
            0,
            0,
            0,
            0,
            0,
            0,
        )

    def arm(self, t: float) -> None:
        self._command_arm(1)

    def disarm(self, t: float) -> None:
        self._command_arm(0)

    def override(self, pwm: Sequence[int]) -> list[int]:
        """The RC_CHANNELS_OVERRIDE values for per-thruster pulse widths ``pwm`` [µs]: 8
        channels in MAVLink 1, 18 in MAVLink 2 (whichever pymavlink speaks)."""
        fields = self.mavlink.MAVLink_rc_channels_override_message.fieldnames
        values = [UINT16_MAX] * sum(1 for f in fields if f.startswith("chan"))
        for channel, value in zip(self.params["channels"], pwm, strict=True):
            values[channel - 1] = int(value)
        return values

    def set_thrust(self, t: float, thrust: Sequence[float]) -> None:
        self.setpoints = tuple(m.setpoint(F, "pwm") for m, F in zip(self.maps, thrust, strict=True))
        if self.conn is None:
            return
        self.conn.mav.rc_channels_override_send(
            self.params["target_system"],
            self.params["target_component"],
            *self.override(self.setpoints),
        )

    def read_telemetry(self) -> BackendTelemetry:
        servo = self.servo
        thrust = (
            (0.0,) * self.n
            if servo is None
            else tuple(m.thrust(float(p), "pwm") for m, p in zip(self.maps, servo, strict=True))
        )
        return BackendTelemetry(
            thrust=thrust,
            armed=self.device_armed and self._connected,
            setpoint=self.setpoints,
            counters=dict(self.counters),
        )

    def close(self) -> None:
        if self.conn is None:
            return
        neutral = [m.neutral_setpoint("pwm") for m in self.maps]
        try:
            self.conn.mav.rc_channels_override_send(
                self.params["target_system"],
                self.params["target_component"],
                *self.override(neutral),
            )
            self._command_arm(0)
            self.conn.close()
        except OSError as error:
            log.warning("closing MAVLink: %s", error)
        self.conn = None
