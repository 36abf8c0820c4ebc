"""The MAVLink backend: thrusters behind an ArduSub autopilot (e.g. a BlueROV2).

The bridge is the autopilot's ground station (system ``source_system``, default 255: ArduSub
takes RC overrides and MANUAL_CONTROL only from its GCS id, ``MAV_GCS_SYSID``, called
``SYSID_MYGCS`` before ArduPilot 4.7). Two ways to move the thrusters (``output``), both
documented, with what real ArduSub does at its motors, in docs/thruster-protocol.md:

- ``manual_control`` (default): MANUAL_CONTROL x (surge) and r (yaw) to ArduSub's own mixer on
  the SimpleROV-3 frame (``FRAME_CONFIG = 4``: motor 2 the left thruster, motor 1 the right,
  motor 3 vertical and left at neutral). The bridge inverts ArduSub's chain (pilot gain,
  ``ACRO_YAW_P``, the frame's factors, ``MOT_n_DIRECTION``, ``MOT_PWM_MIN``/``MAX``) so that
  each motor gets the thrust map's pulse width. If the bridge dies, ArduSub's pilot-input
  failsafe (no receiver) or the lapse of the overrides to the receiver's sticks (receiver)
  neutralises the motors: this mode is safe with and without an RC receiver.
- ``passthrough``: RC_CHANNELS_OVERRIDE carries the thrust map's pulse width [µs] on one RC
  channel per thruster (``channels``), copied to the thruster's output by ``SERVOn_FUNCTION =
  50 + channel`` (RCINn). The channels must not be pilot inputs (``RCMAP_*``). A lapsed
  override falls back to the RC receiver; with no receiver it keeps its last value, and
  ArduSub's failsafe neutralises only the ``RCMAP_*`` channels, so this mode refuses to arm
  when ArduSub reports no receiver (RC_CHANNELS with 0 channels).

At each connection the backend asks for the telemetry it needs (REQUEST_DATA_STREAM), reads
back the parameters it depends on, sets ``FS_PILOT_TIMEOUT`` and ``RC_OVERRIDE_TIME`` to the
node's watchdog, and until all of that holds refuses to arm with a sentence naming the cause
and the fix. Arm and disarm go by COMMAND_LONG MAV_CMD_COMPONENT_ARM_DISARM; a COMMAND_ACK
other than ACCEPTED is a refusal, reported with the autopilot's STATUSTEXT ("PreArm: ...").
Telemetry: SERVO_OUTPUT_RAW of ``servo_outputs`` through the inverse map, HEARTBEAT
``base_mode & MAV_MODE_FLAG_SAFETY_ARMED``; the link is up while autopilot heartbeats arrive
within ``link_timeout``; the bridge's own HEARTBEAT (MAV_TYPE_GCS) every ``heartbeat_period``
feeds ArduSub's GCS failsafe.
"""

from __future__ import annotations

import logging
import os
from collections.abc import Mapping, Sequence
from typing import Any

from nodes.bridge.backend import BackendTelemetry, ThrusterBackend
from nodes.bridge.thrustmap import ThrustMap

log = logging.getLogger("hil.bridge.mavlink")

UINT16_MAX = 65535
"""RC_CHANNELS_OVERRIDE: leave this channel alone."""

PILOT_INPUTS = (
    "RCMAP_PITCH",
    "RCMAP_ROLL",
    "RCMAP_THROTTLE",
    "RCMAP_YAW",
    "RCMAP_FORWARD",
    "RCMAP_LATERAL",
)
"""ArduSub's pilot-input channel map (defaults 1 to 6 in this order)."""

MANUAL_CONTROL_CHANNELS = {"RCMAP_THROTTLE": 3, "RCMAP_YAW": 4, "RCMAP_FORWARD": 5}
"""The channels ArduSub writes MANUAL_CONTROL's z, r and x to, by index whatever RCMAP says
(Sub::transform_manual_control_to_rc_override): the pilot map must read them there."""

GCS_SYSID = ("MAV_GCS_SYSID", "SYSID_MYGCS")
"""The GCS id parameter: ArduPilot 4.7 and later, then the name of earlier firmware."""

SIMPLEROV_3 = 4
"""``FRAME_CONFIG`` of the frame with two horizontal thrusters (and one vertical)."""

FRAME_MOTORS = {"left": 2, "right": 1}
"""SimpleROV-3's horizontal motors (AP_Motors6DOF): motor 2 has yaw factor +1 (ahead on a
turn to starboard: the left thruster), motor 1 yaw factor -1; both forward factor +1."""

MANUAL = 19
"""ArduSub's custom mode MANUAL: pilot input straight to the mixer (yaw not a rate)."""

ACRO_YAW_P_DEFAULT = 3.375
"""ArduSub scales the yaw input in MANUAL by ACRO_YAW_P / this."""

LIVE = ("RC_CHANNELS.chancount", "PilotGain", "HEARTBEAT.custom_mode")
"""What the checks take from telemetry rather than parameters: the RC receiver's channel
count, the pilot gain in force (NAMED_VALUE_FLOAT) and the flight mode."""

FS_PILOT_TIMEOUT_RANGE = (0.1, 3.0)
"""Range of ArduSub's FS_PILOT_TIMEOUT [s]."""

PARAM_RETRY_S = 0.5
"""Time between repeats of an unanswered parameter read or set [s]."""

ACK_TEXT_WAIT_S = 0.3
"""How long a refusal waits for the autopilot's STATUSTEXT that explains it [s]."""

STREAMS = {"MAV_DATA_STREAM_RC_CHANNELS": 25, "MAV_DATA_STREAM_EXTENDED_STATUS": 4}
"""Telemetry the bridge asks for [Hz]: SERVO_OUTPUT_RAW and RC_CHANNELS; SYS_STATUS and
ArduSub's NAMED_VALUE_FLOATs (PilotGain among them)."""

DEFAULT_SERVO_OUTPUTS = {"passthrough": [1, 2], "manual_control": [2, 1]}
"""The outputs of the left and right thrusters: RCIN1/RCIN2 on SERVO1/2; SimpleROV-3's motor
2 (left) and motor 1 (right) on their default outputs SERVO2 and SERVO1."""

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
        "output": {
            "type": "string",
            "enum": ["passthrough", "manual_control"],
            "default": "manual_control",
            "description": "manual_control: surge and yaw through ArduSub's mixer on the "
            "SimpleROV-3 frame (safe with and without an RC receiver); passthrough: one RC "
            "channel per thruster (RCINn), only with an RC receiver",
        },
        "channels": {
            "type": "array",
            "items": {"type": "integer", "minimum": 1, "maximum": 16},
            "minItems": 2,
            "maxItems": 2,
            "default": [1, 2],
            "description": "passthrough: RC channel of the left and right thruster",
        },
        "servo_outputs": {
            "type": "array",
            "items": {"type": "integer", "minimum": 1, "maximum": 16},
            "minItems": 2,
            "maxItems": 2,
            "description": "SERVO_OUTPUT_RAW output of the left and right thruster "
            "(default: [2, 1] with manual_control, [1, 2] with passthrough)",
        },
        "heartbeat_period": {"type": "number", "exclusiveMinimum": 0, "default": 1.0},
        "link_timeout": {"type": "number", "exclusiveMinimum": 0, "default": 3.0},
        "param_timeout": {
            "type": "number",
            "exclusiveMinimum": 0,
            "default": 3.0,
            "description": "time the autopilot has to answer the parameter checks [s]",
        },
    },
}


def motor_parameters(params: Mapping[str, Any]) -> list[str]:
    """What manual_control reads to invert ArduSub's mixer for the two thrusters."""
    motors = [f"MOT_{FRAME_MOTORS[side]}_DIRECTION" for side in ("left", "right")]
    return ["FRAME_CONFIG", "ACRO_YAW_P", "MOT_PWM_MIN", "MOT_PWM_MAX", "JS_GAIN_DEFAULT", *motors]


def check_parameters(
    params: Mapping[str, Any], watchdog: float, values: Mapping[str, float]
) -> tuple[list[str], dict[str, float]]:
    """The problems with what the autopilot said (``values``: parameters and the ``LIVE``
    readings) for this bridge, and the parameters the bridge must set. Pure: each problem is
    one sentence that names the parameter, its value and the fix."""
    output = params["output"]
    manual = output == "manual_control"
    problems: list[str] = []

    def missing(name: str) -> bool:
        if name in values:
            return False
        problems.append(f"{name}: no answer from the autopilot")
        return True

    for side, n, channel in zip(
        ("left", "right"), params["servo_outputs"], params["channels"], strict=True
    ):
        name = f"SERVO{n}_FUNCTION"
        if missing(name):
            continue
        value = int(values[name])
        want = 32 + FRAME_MOTORS[side] if manual else 50 + channel
        if value != want:
            what = (
                f"motor {want - 32}, the {side} thruster of SimpleROV-3"
                if manual
                else (f"RCIN{channel}")
            )
            problems.append(f"{name} is {value}, expected {want} ({what})")
    gcs = next((name for name in GCS_SYSID if name in values), None)
    if gcs is None:
        problems.append(f"neither {' nor '.join(GCS_SYSID)} answered (the GCS id)")
    elif int(values[gcs]) != params["source_system"]:
        problems.append(
            f"{gcs} is {int(values[gcs])}, but the bridge is system {params['source_system']}: "
            "ArduSub ignores overrides from any other system"
        )
    if manual:
        _check_manual_control(values, missing, problems)
    else:
        _check_passthrough(params, values, missing, problems)
    if not missing("FS_PILOT_INPUT") and int(values["FS_PILOT_INPUT"]) == 0:
        problems.append(
            "FS_PILOT_INPUT is 0 (disabled): nothing would stop the thrusters if the bridge "
            "died; set 2 (neutral and disarm)"
        )
    low, high = FS_PILOT_TIMEOUT_RANGE
    wanted = {"FS_PILOT_TIMEOUT": min(max(watchdog, low), high), "RC_OVERRIDE_TIME": watchdog}
    to_set = {}
    for name, value in wanted.items():
        if not missing(name) and abs(values[name] - value) > 1e-3:
            to_set[name] = value
    return problems, to_set


def _check_passthrough(params: Mapping[str, Any], values, missing, problems: list[str]) -> None:
    for name in PILOT_INPUTS:
        if not missing(name) and int(values[name]) in params["channels"]:
            problems.append(
                f"{name} is {int(values[name])}: that channel carries a thruster, so "
                "ArduSub's mixer would also read it as pilot input"
            )
    count = "RC_CHANNELS.chancount"
    if count not in values:
        problems.append(
            "no RC_CHANNELS from the autopilot, so the bridge cannot tell whether "
            "it has an RC receiver, which passthrough needs"
        )
    elif int(values[count]) == 0:
        problems.append(
            "ArduSub reports no RC receiver (RC_CHANNELS with 0 channels), and in passthrough "
            "a dead bridge's last thrust would hold at the motors (ArduSub's failsafe "
            "neutralises only the RCMAP channels and a lapsed override keeps its value): use "
            "output: manual_control, or connect an RC receiver"
        )


def _check_manual_control(values, missing, problems: list[str]) -> None:
    if not missing("FRAME_CONFIG") and int(values["FRAME_CONFIG"]) != SIMPLEROV_3:
        problems.append(
            f"FRAME_CONFIG is {int(values['FRAME_CONFIG'])}, and manual_control moves the two "
            f"thrusters and nothing else only on SimpleROV-3: set FRAME_CONFIG {SIMPLEROV_3} "
            "and reboot ArduSub"
        )
    for name, channel in MANUAL_CONTROL_CHANNELS.items():
        if not missing(name) and int(values[name]) != channel:
            problems.append(
                f"{name} is {int(values[name])}, but ArduSub puts MANUAL_CONTROL's input for it "
                f"on RC{channel}: set {name} {channel} and reboot ArduSub"
            )
    for name in ("ACRO_YAW_P", "MOT_PWM_MIN", "MOT_PWM_MAX"):
        missing(name)
    for side in ("left", "right"):
        missing(f"MOT_{FRAME_MOTORS[side]}_DIRECTION")
    if "PilotGain" not in values:
        problems.append(
            "no PilotGain from the autopilot (its NAMED_VALUE_FLOAT), so the "
            "bridge cannot scale MANUAL_CONTROL to the motors"
        )
    elif values["PilotGain"] < 0.999:
        default = values.get("JS_GAIN_DEFAULT")
        since = "" if default is None else f" (JS_GAIN_DEFAULT {default:g})"
        problems.append(
            f"ArduSub's pilot gain is {values['PilotGain']:g}{since}, so a full command would "
            f"reach only {values['PilotGain']:.0%} of the motors' range: set JS_GAIN_DEFAULT 1 "
            "and reboot ArduSub"
        )
    mode = values.get("HEARTBEAT.custom_mode")
    if mode is not None and int(mode) != MANUAL:
        problems.append(
            f"ArduSub is in mode {int(mode)}, not MANUAL ({MANUAL}), where its yaw input is a "
            "rate and not a thrust: switch it to MANUAL"
        )


def manual_control_input(pwm: Sequence[float], values: Mapping[str, float]) -> tuple[int, int]:
    """MANUAL_CONTROL (x, r) in [-1000, 1000] that makes ArduSub's SimpleROV-3 mixer put pulse
    widths ``pwm`` (left, right) [µs] on the two thrusters: the inverse of
    calc_thrust_to_pwm (``MOT_PWM_MIN``/``MAX``), ``MOT_n_DIRECTION``, the frame's factors
    (left = forward + yaw, right = forward - yaw), ArduSub's yaw scaling in MANUAL
    (``ACRO_YAW_P`` / 3.375) and the pilot gain (RC = 1500 + 0.4 gain input)."""
    low, high = values.get("MOT_PWM_MIN", 1100.0), values.get("MOT_PWM_MAX", 1900.0)
    motor = []
    for side, p in zip(("left", "right"), pwm, strict=True):
        span = high - 1500.0 if p >= 1500.0 else 1500.0 - low
        direction = values.get(f"MOT_{FRAME_MOTORS[side]}_DIRECTION", 1.0) or 1.0
        motor.append((p - 1500.0) / span * direction)
    forward = (motor[0] + motor[1]) / 2.0
    yaw = (motor[0] - motor[1]) / 2.0
    gain = values.get("PilotGain", 1.0)
    yaw_scale = values.get("ACRO_YAW_P", ACRO_YAW_P_DEFAULT) / ACRO_YAW_P_DEFAULT
    x = 1000.0 * forward / gain
    r = 1000.0 * yaw / (gain * yaw_scale)
    return round(min(max(x, -1000.0), 1000.0)), round(min(max(r, -1000.0), 1000.0))


class MavlinkBackend(ThrusterBackend):
    """Per-thruster PWM (RC pass-through) or surge and yaw (MANUAL_CONTROL) on ArduSub."""

    name = "mavlink"

    def __init__(self, params: Mapping[str, Any], maps: Sequence[ThrustMap]) -> None:
        super().__init__(len(maps))
        outputs = params.get("servo_outputs") or DEFAULT_SERVO_OUTPUTS[params["output"]]
        self.params = {**params, "servo_outputs": list(outputs)}
        self.maps = list(maps)
        self.output = params["output"]
        self.watchdog = 0.12
        self.conn: Any = None
        self.mavlink: Any = None
        self.setpoints = tuple(m.neutral_setpoint("pwm") for m in self.maps)
        self.servo: tuple[int, ...] | None = None
        self.device_armed = False
        self.counters = {"messages": 0, "malformed": 0, "link_losses": 0, "acks": 0}
        self.values: dict[str, float] = {}
        self.problems: list[str] | None = None
        self.texts: list[tuple[float, str]] = []
        self._pending: set[str] = set()
        self._to_set: dict[str, float] = {}
        self._checks_since: float | None = None
        self._next_request = 0.0
        self._refusal: str | None = None
        self._failed_ack: tuple[float, int, int] | None = None
        self._last_heartbeat: float | None = None
        self._next_heartbeat = 0.0
        self._connected = False

    def set_watchdog(self, seconds: float) -> None:
        self.watchdog = seconds

    def limits(self) -> list[tuple[float, float]]:
        return [m.plant_limits() for m in self.maps]

    def _open(self) -> None:
        os.environ.setdefault("MAVLINK20", "1")  # RC channels 9-18 and the extended messages
        from pymavlink import mavutil

        self.mavlink = mavutil.mavlink
        self.conn = mavutil.mavlink_connection(
            self.params["connection"],
            baud=self.params["baud"],
            source_system=self.params["source_system"],
            source_component=self.params["source_component"],
            dialect="ardupilotmega",
        )
        log.info("MAVLink on %s (%s)", self.params["connection"], self.output)

    # --- the parameter checks of each connection ---
    def _start_checks(self, t: float) -> None:
        names = [f"SERVO{n}_FUNCTION" for n in self.params["servo_outputs"]]
        names += [*GCS_SYSID, "FS_PILOT_INPUT", "FS_PILOT_TIMEOUT", "RC_OVERRIDE_TIME"]
        if self.output == "passthrough":
            names += [*PILOT_INPUTS, "RC_CHANNELS.chancount"]
        else:
            names += [*MANUAL_CONTROL_CHANNELS, *motor_parameters(self.params)]
            names += ["PilotGain", "HEARTBEAT.custom_mode"]
        self.values = {}
        self.problems = None
        self._to_set = {}
        self._pending = set(names)
        self._checks_since = t
        self._next_request = t

    def _param_value(self, name: str, value: float) -> None:
        """A parameter's value, or a ``LIVE`` reading, as the checks take it."""
        if self._checks_since is None and name in LIVE:
            return  # readings between checks are not kept: each check starts afresh
        self.values[name] = value
        self._pending.discard(name)
        if name in GCS_SYSID:
            self._pending -= set(GCS_SYSID)  # the firmware has one of the two names

    def _run_checks(self, t: float) -> None:
        if self._checks_since is None:
            return
        overdue = t - self._checks_since > self.params["param_timeout"]
        if not self._pending:
            problems, to_set = check_parameters(self.params, self.watchdog, self.values)
            if not to_set or overdue:
                self._finish_checks(problems, to_set)
                return
            if to_set != self._to_set:
                self._next_request = t
            self._to_set = to_set
        elif overdue:
            problems, to_set = check_parameters(self.params, self.watchdog, self.values)
            self._finish_checks(problems, to_set)
            return
        if t < self._next_request:
            return
        self._next_request = t + PARAM_RETRY_S
        mav, target = self.conn.mav, self.params["target_system"]
        component = self.params["target_component"]
        for stream, rate in STREAMS.items():
            mav.request_data_stream_send(target, component, getattr(self.mavlink, stream), rate, 1)
        for name in sorted(self._pending - set(LIVE)):
            mav.param_request_read_send(target, component, name.encode(), -1)
        for name, value in self._to_set.items():
            log.info("setting %s = %g (was %g)", name, value, self.values[name])
            mav.param_set_send(
                target, component, name.encode(), value, self.mavlink.MAV_PARAM_TYPE_REAL32
            )

    def _finish_checks(self, problems: list[str], to_set: dict[str, float]) -> None:
        for name, value in to_set.items():
            problems.append(
                f"{name} is {self.values[name]:g}, and the autopilot did not take {value:g} "
                "(the bridge's watchdog)"
            )
        self.problems = problems
        self._checks_since = None
        for problem in problems:
            log.error("autopilot parameters: %s", problem)
        if not problems:
            log.info("autopilot parameters checked: %s", dict(sorted(self.values.items())))

    def not_ready(self) -> str | None:
        if self.problems is None:
            return "checking the autopilot's parameters"
        return "; ".join(self.problems) or None

    def checking(self) -> bool:
        return self.problems is None

    def refusal(self) -> str | None:
        why, self._refusal = self._refusal, None
        return why

    # --- the link ---
    def _receive(self, t: float) -> None:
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
                return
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
                self._param_value("HEARTBEAT.custom_mode", float(msg.custom_mode))
            elif kind == "RC_CHANNELS":
                self._param_value("RC_CHANNELS.chancount", float(msg.chancount))
            elif kind == "NAMED_VALUE_FLOAT" and msg.name.rstrip("\x00") == "PilotGain":
                self._param_value("PilotGain", float(msg.value))
            elif kind == "SERVO_OUTPUT_RAW":
                self.servo = tuple(
                    getattr(msg, f"servo{i}_raw", 0) for i in self.params["servo_outputs"]
                )
            elif kind == "PARAM_VALUE":
                self._param_value(msg.param_id.rstrip("\x00"), float(msg.param_value))
            elif kind == "STATUSTEXT":
                log.info("autopilot: %s", msg.text)
                self.texts = [*self.texts[-9:], (t, msg.text)]
            elif kind == "COMMAND_ACK" and msg.command == mav.MAV_CMD_COMPONENT_ARM_DISARM:
                self.counters["acks"] += 1
                if msg.result != mav.MAV_RESULT_ACCEPTED:
                    self._failed_ack = (t, msg.result, len(self.texts))

    def _explain_refusal(self, t: float) -> None:
        """A failed ARM/DISARM with the autopilot's texts since (or just before) it."""
        if self._failed_ack is None:
            return
        at, result, _ = self._failed_ack
        recent = [text for when, text in self.texts if at - ACK_TEXT_WAIT_S <= when]
        said = [text for text in recent if text.startswith(("PreArm", "Arm", "Disarm"))]
        if not said and t - at < ACK_TEXT_WAIT_S:
            return
        name = self.mavlink.enums["MAV_RESULT"][result].name
        self._refusal = f"ArduSub: {'; '.join(said) or 'no reason given'} ({name})"
        self._failed_ack = None
        log.warning("the autopilot refused: %s", self._refusal)

    def service(self, t: float) -> None:
        if self.conn is None:
            try:
                self._open()
            except OSError as error:
                log.warning("cannot open %s: %s", self.params["connection"], error)
                return
        self._receive(t)
        self._explain_refusal(t)
        up = (
            self._last_heartbeat is not None
            and t - self._last_heartbeat <= self.params["link_timeout"]
        )
        if self._connected and not up:
            self.counters["link_losses"] += 1
            log.warning("no autopilot heartbeat for %.1f s", t - (self._last_heartbeat or 0.0))
            self.servo = None
            self.problems = None
            self._checks_since = None
        if up and not self._connected:
            self._next_heartbeat = t  # a udpin link can answer only once the peer has spoken
            self._start_checks(t)
        self._connected = up
        if up:
            self._run_checks(t)
        if t >= self._next_heartbeat:
            self._next_heartbeat = t + self.params["heartbeat_period"]
            mav = self.mavlink
            self.conn.mav.heartbeat_send(
                mav.MAV_TYPE_GCS, mav.MAV_AUTOPILOT_INVALID, 0, 0, mav.MAV_STATE_ACTIVE
            )

    def is_connected(self) -> bool:
        return self._connected

    def _command_arm(self, value: int) -> None:
        if self.conn is None:
            return
        self.conn.mav.command_long_send(
            self.params["target_system"],
            self.params["target_component"],
            self.mavlink.MAV_CMD_COMPONENT_ARM_DISARM,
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
        self._failed_ack = None
        self._refusal = None
        self._command_arm(1)

    def disarm(self, t: float) -> None:
        self._command_arm(0)

    # --- thrust ---
    def override(self, pwm: Sequence[int]) -> list[int]:
        """The RC_CHANNELS_OVERRIDE values for per-thruster pulse widths ``pwm`` [µs]: 8
        channels in MAVLink 1, 18 in MAVLink 2 (whichever pymavlink speaks)."""
        fields = self.mavlink.MAVLink_rc_channels_override_message.fieldnames
        values = [UINT16_MAX] * sum(1 for f in fields if f.startswith("chan"))
        for channel, value in zip(self.params["channels"], pwm, strict=True):
            values[channel - 1] = int(value)
        return values

    def _send(self, thrust: Sequence[float]) -> None:
        target, component = self.params["target_system"], self.params["target_component"]
        setpoints = [m.setpoint(F, "pwm") for m, F in zip(self.maps, thrust, strict=True)]
        if self.output == "manual_control":
            x, r = manual_control_input(setpoints, self.values)
            self.conn.mav.manual_control_send(target, x, 0, 500, r, 0)
        else:
            self.conn.mav.rc_channels_override_send(target, component, *self.override(setpoints))

    def set_thrust(self, t: float, thrust: Sequence[float]) -> None:
        self.setpoints = tuple(m.setpoint(F, "pwm") for m, F in zip(self.maps, thrust, strict=True))
        if self.conn is not None:
            self._send(thrust)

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
        """Neutral, then disarm, waiting briefly for the autopilot's COMMAND_ACK."""
        if self.conn is None:
            return
        mav = self.mavlink
        try:
            self._send([0.0] * self.n)
            for _ in range(2):  # one repeat if the first disarm went unanswered
                self._command_arm(0)
                ack = self.conn.recv_match(type="COMMAND_ACK", blocking=True, timeout=0.3)
                if ack is not None and ack.command == mav.MAV_CMD_COMPONENT_ARM_DISARM:
                    if ack.result != mav.MAV_RESULT_ACCEPTED:
                        log.warning("the autopilot refused to disarm (result %d)", ack.result)
                    break
            else:
                log.warning("no COMMAND_ACK to the disarm at shutdown")
            self.conn.close()
        except OSError as error:
            log.warning("closing MAVLink: %s", error)
        self.conn = None
