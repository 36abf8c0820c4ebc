"""A MAVLink peer that behaves as ArduSub (ArduPilot 90700977c5, ArduSub V4.7.0-dev) on UDP.

It is held to traces of the real firmware (tests/nodes/bridge/traces/*.json, recorded from
ArduSub SITL by ``firmware_trace.py``; test_firmware_traces.py replays them here). What it
models, after ArduPilot's code at that commit:

- RC input (RC_Channels::read_input, RC_Channel::update, rc_loop at 50 Hz): a channel's
  ``radio_in`` changes only when new input arrives, a new RC_CHANNELS_OVERRIDE or
  MANUAL_CONTROL, or a frame of the RC receiver (``receiver``: sticks at 1500 µs, 50 Hz). Then
  every channel takes its override while that is younger than ``RC_OVERRIDE_TIME``, else the
  receiver's value; with no receiver a lapsed override keeps its last value (nothing refreshes
  radio_in). A receiver frame is pilot input too (read_radio), so with a receiver the
  pilot-input failsafe never fires.
- Start (Sub::init_rc_in): RC1-RC8 overridden to 1500 µs, RC9 and up read 0.
- RC_CHANNELS_OVERRIDE from the GCS id (``MAV_GCS_SYSID``, or ``SYSID_MYGCS`` with
  ``firmware="4.5"``): channels 1-8, UINT16_MAX leaves a channel alone and 0 releases it;
  channels 9-18, 0 and UINT16_MAX leave it alone, UINT16_MAX - 1 releases it.
- MANUAL_CONTROL (Sub::transform_manual_control_to_rc_override): overrides RC1-RC8 *by index*,
  whatever ``RCMAP_*`` says: RC1 pitch and RC2 roll 1500, RC3 throttle 1500 + (z - 500) 0.8 g,
  RC4 yaw 1500 + 0.4 g r, RC5 forward 1500 + 0.4 g x, RC6 lateral 1500 + 0.4 g y, RC7/RC8
  1500, each clipped to 1100-1900, with the pilot gain g (``JS_GAIN_DEFAULT`` clipped to
  ``JS_GAIN_MIN``-``JS_GAIN_MAX``, taken at boot: init_joystick).
- Outputs (SRV_Channel): ``SERVOn_FUNCTION`` 51-66 (RCINn) copies channel n's radio_in whatever
  the armed state; 33-44 is motor 1-12 of the mixer (AP_Motors6DOF, ``FRAME_CONFIG`` 1
  vectored or 4 SimpleROV-3): in MANUAL, armed, each motor is 1500 + 400 * (sum of factor x
  normalised pilot input), yaw scaled by ``ACRO_YAW_P`` / 3.375, clipped; disarmed, 1500.
  The pilot inputs are the channels ``RCMAP_*`` name, normalised by RCn_MIN/TRIM/MAX (1100,
  1500, 1900). Outputs of motors the frame lacks read 0, of other functions (mount, lights)
  their trim, 1500.
- Pilot-input failsafe (Sub::failsafe_pilot_input_check, 50 Hz): no pilot input for
  ``FS_PILOT_TIMEOUT``, and ``FS_PILOT_INPUT`` not 0: once, "Lost manual control" and
  set_neutral_controls, which sets the radio_in of the six ``RCMAP_*`` channels to their trim
  (1500), not RC1-RC6; ``FS_PILOT_INPUT`` 2 also disarms ("Disarming motors").
- GCS failsafe (Sub::failsafe_gcs_check, 3 Hz): once the GCS id was heard, no heartbeat
  (nor override, nor MANUAL_CONTROL) from it for ``FS_GCS_TIMEOUT``: "MYGCS: 255, heartbeat
  lost" at most every 30 s and never in the first 30 s after boot, and, armed, with
  ``FS_GCS_ENABLE`` 2 a disarm ("Disarming motors").
- Telemetry: HEARTBEAT (MAV_TYPE_SUBMARINE, custom mode 19 MANUAL) every ``heartbeat_period``,
  SERVO_OUTPUT_RAW and RC_CHANNELS (``chancount`` 0 without a receiver, 8 with SITL's) at the
  rate REQUEST_DATA_STREAM MAV_DATA_STREAM_RC_CHANNELS asked (20 Hz before any request), and
  NAMED_VALUE_FLOAT "PilotGain" with MAV_DATA_STREAM_EXTENDED_STATUS.
- MAV_CMD_COMPONENT_ARM_DISARM: arming with ``prearm`` set answers STATUSTEXT ``prearm`` and
  COMMAND_ACK MAV_RESULT_FAILED; otherwise ACCEPTED ("Arming motors" / "Disarming motors").
  PARAM_REQUEST_READ of a known name answers PARAM_VALUE (an unknown name gets no answer, as
  ArduPilot does); PARAM_SET of a name not in ``read_only`` sets it, and every PARAM_SET
  answers PARAM_VALUE with the value held. Parameters read at boot (``FRAME_CONFIG``,
  ``RCMAP_*``, ``JS_GAIN_*``) keep their boot value until a new peer is started.

What it received is in ``log`` as (monotonic time, kind, data); every change of the servo
outputs in ``outputs`` as (monotonic time, tuple of 16 µs); STATUSTEXTs it sent in ``failsafes``
(named for the failsafes, the texts that matter) as (monotonic time, text).
"""

from __future__ import annotations

import os
import threading
import time

os.environ.setdefault("MAVLINK20", "1")

from pymavlink import mavutil

mav = mavutil.mavlink
UINT16_MAX = 65535
MANUAL = 19
"""ArduSub's custom mode number of MANUAL, the mode it boots in (init_joystick)."""

AXES = ("ROLL", "PITCH", "YAW", "THROTTLE", "FORWARD", "LATERAL")
PILOT_ORDER = ("PITCH", "ROLL", "THROTTLE", "YAW", "FORWARD", "LATERAL")
"""ArduSub's default RCMAP: RC1 pitch ... RC6 lateral, the order MANUAL_CONTROL fills."""
FRAMES = {  # FRAME_CONFIG: motor -> factors on AXES (AP_Motors6DOF::setup_motors)
    1: {  # vectored (BlueROV2)
        1: (0, 0, 1, 0, -1, 1),
        2: (0, 0, -1, 0, -1, -1),
        3: (0, 0, -1, 0, 1, 1),
        4: (0, 0, 1, 0, 1, -1),
        5: (1, 0, 0, -1, 0, 0),
        6: (-1, 0, 0, -1, 0, 0),
    },
    4: {  # SimpleROV-3: two horizontal thrusters and one vertical
        1: (0, 0, -1, 0, 1, 0),
        2: (0, 0, 1, 0, 1, 0),
        3: (0, 0, 0, -1, 0, 0),
    },
}
DEFAULTS = {  # ArduSub's own defaults of what the peer models
    "FRAME_CONFIG": 1,
    **{f"SERVO{n}_FUNCTION": 32 + n for n in range(1, 7)},
    "SERVO8_FUNCTION": 7,  # sub.parm: the camera mount's tilt, at its trim
    **{f"RCMAP_{axis}": n for n, axis in enumerate(PILOT_ORDER, start=1)},
    "RC_OVERRIDE_TIME": 3.0,
    "FS_PILOT_INPUT": 2,
    "FS_PILOT_TIMEOUT": 3.0,
    "FS_GCS_ENABLE": 2,
    "FS_GCS_TIMEOUT": 5.0,
    "JS_GAIN_DEFAULT": 0.5,
    "JS_GAIN_MAX": 1.0,
    "JS_GAIN_MIN": 0.25,
    "JS_GAIN_STEPS": 4,
    "ACRO_YAW_P": 3.375,
    "MOT_PWM_MIN": 1100,
    "MOT_PWM_MAX": 1900,
    **{f"MOT_{n}_DIRECTION": 1 for n in range(1, 9)},
}
PASSTHROUGH = {  # the pass-through layout of docs/thruster-protocol.md on a vectored BlueROV2
    "SERVO1_FUNCTION": 51,
    "SERVO2_FUNCTION": 52,
    "RCMAP_PITCH": 7,
    "RCMAP_ROLL": 8,
}
SIMPLEROV = {"FRAME_CONFIG": 4, "JS_GAIN_DEFAULT": 1.0}
"""The manual_control layout of docs/thruster-protocol.md: SimpleROV-3, full pilot gain."""

RC_HZ = 50.0
"""Rate of ArduSub's rc_loop and fifty_hz_loop (read_radio, the pilot-input failsafe)."""


class ArduSubPeer:
    def __init__(
        self,
        port: int,
        heartbeat_period: float = 0.1,
        params: dict | None = None,
        firmware: str = "4.7",
        prearm: str | None = None,
        receiver: bool = False,
        read_only: frozenset[str] = frozenset(),
        connection: str | None = None,
    ) -> None:
        self.conn = mavutil.mavlink_connection(
            connection or f"udpout:127.0.0.1:{port}",
            source_system=1,
            source_component=1,
            dialect="ardupilotmega",
        )
        self.heartbeat_period = heartbeat_period
        gcs = "MAV_GCS_SYSID" if firmware >= "4.7" else "SYSID_MYGCS"
        self.params: dict[str, float] = {gcs: 255, **DEFAULTS, **(params or {})}
        self.boot = dict(self.params)
        """What ArduSub read at boot: frame, pilot map and gain change only with a reboot."""
        self.gcs_param = gcs
        self.prearm = prearm
        self.receiver = receiver
        self.read_only = read_only
        self.armed = False
        self.gain = self._boot_gain()
        now = time.monotonic()
        self.radio = [0] * 18
        self.override = [0] * 18
        self.override_at = [0.0] * 18
        for i in range(8):  # init_rc_in
            self._set_override(i, 1500, now)
        self.new_overrides = True
        self.last_pilot_input = now
        self.pilot_failsafe = False
        self.last_gcs: float | None = None
        self.last_gcs_warn = now - 0.0
        self.gcs_failsafe = False
        self.rc_period = 0.05
        self.status_period = 1.0
        self.log: list[tuple[float, str, object]] = []
        self.outputs: list[tuple[float, tuple[int, ...]]] = []
        self.failsafes: list[tuple[float, str]] = []
        self.gcs_heartbeats = 0
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    # --- the firmware ---
    def _boot_gain(self) -> float:
        """init_joystick: the pilot gain from JS_GAIN_DEFAULT within JS_GAIN_MIN..MAX."""
        p = self.boot
        low, high, default = p["JS_GAIN_MIN"], p["JS_GAIN_MAX"], p["JS_GAIN_DEFAULT"]
        if p["JS_GAIN_STEPS"] == 1 or low - 0.01 < default < high + 0.01:
            gain = min(max(default, low), high)
        else:
            steps = int(p["JS_GAIN_STEPS"])
            gain = low + (steps // 2 - 1) * (high - low) / (steps - 1)
        return min(max(gain, 0.1), 1.0)

    def _set_override(self, i: int, value: int, now: float) -> None:
        self.override[i] = value
        self.override_at[i] = now
        self.new_overrides = True

    def _has_override(self, i: int, now: float) -> bool:
        timeout = self.params["RC_OVERRIDE_TIME"]
        if self.override[i] == 0 or timeout == 0:
            return False
        return timeout < 0 or now - self.override_at[i] < timeout

    def _rc_loop(self, now: float, receiver_frame: bool) -> None:
        """read_radio: new input (a receiver frame or new overrides) updates every channel."""
        if not (receiver_frame or self.new_overrides):
            return
        self.new_overrides = False
        self.last_pilot_input = now
        for i in range(18):
            if self._has_override(i, now):
                self.radio[i] = self.override[i]
            elif self.receiver:
                self.radio[i] = 1500

    def _pilot_channel(self, axis: str) -> int:
        return int(self.boot[f"RCMAP_{axis}"]) - 1

    def _norm(self, i: int) -> float:
        """RC_Channel::norm_input with RCn_MIN/TRIM/MAX at 1100/1500/1900."""
        value = self.radio[i] - 1500
        return min(max(value / 400.0, -1.0), 1.0)

    def servo_outputs(self) -> tuple[int, ...]:
        p = self.params
        pilot = {axis: self._norm(self._pilot_channel(axis)) for axis in AXES}
        pilot["YAW"] *= p["ACRO_YAW_P"] / 3.375
        frame = FRAMES.get(int(self.boot["FRAME_CONFIG"]), FRAMES[1])
        out = []
        for n in range(1, 17):
            function = int(p.get(f"SERVO{n}_FUNCTION", 0))
            if 51 <= function <= 66:
                out.append(self.radio[function - 51])
            elif 33 <= function <= 44:
                factors = frame.get(function - 32)
                if factors is None:  # a motor the frame does not have
                    out.append(0)
                    continue
                if not self.armed:
                    out.append(1500)
                    continue
                direction = p.get(f"MOT_{function - 32}_DIRECTION", 1)
                mixed = sum(f * pilot[axis] for f, axis in zip(factors, AXES, strict=True))
                thrust = min(max(direction * mixed, -1.0), 1.0)
                span = p["MOT_PWM_MAX"] - 1500 if thrust > 0 else 1500 - p["MOT_PWM_MIN"]
                out.append(int(1500 + thrust * span))
            else:  # unused (0), or a function not modelled (mount, lights...) at its trim
                out.append(1500 if function else 0)
        return tuple(out)

    def _failsafes(self, now: float) -> None:
        heard = now < self.last_pilot_input + self.params["FS_PILOT_TIMEOUT"]
        if not self.params["FS_PILOT_INPUT"] or heard:
            self.pilot_failsafe = False
        elif not self.pilot_failsafe:
            self.pilot_failsafe = True
            self._text("Lost manual control", now)
            for axis in AXES:  # set_neutral_controls: the mapped channels, to their trim
                self.radio[self._pilot_channel(axis)] = 1500
            if self.params["FS_PILOT_INPUT"] == 2:
                self._disarm(now)

    def _gcs_failsafe(self, now: float) -> None:
        if not self.params["FS_GCS_ENABLE"] or self.last_gcs is None:
            return  # disabled, or never saw its GCS
        if now - self.last_gcs < self.params["FS_GCS_TIMEOUT"]:
            self.gcs_failsafe = False
            return
        if now - self.last_gcs_warn > 30.0:  # the warning every 30 s, the first 30 s after boot
            self.last_gcs_warn = now
            self._text(f"MYGCS: {int(self.params[self.gcs_param])}, heartbeat lost", now)
        if self.gcs_failsafe or not self.armed:
            return
        self.gcs_failsafe = True
        if self.params["FS_GCS_ENABLE"] == 2:
            self._disarm(now)

    def _disarm(self, now: float) -> None:
        if self.armed:
            self.armed = False
            self._text("Disarming motors", now)

    def _text(self, text: str, now: float) -> None:
        self.failsafes.append((now, text))
        self.conn.mav.statustext_send(mav.MAV_SEVERITY_CRITICAL, text.encode())

    def _send_telemetry(self, now: float, out: tuple[int, ...]) -> None:
        usec = int(now * 1e6) & 0xFFFFFFFF
        self.conn.mav.servo_output_raw_send(usec, 0, *out)
        chancount = 8 if self.receiver else 0  # SITL's receiver: 8 channels
        self.conn.mav.rc_channels_send(int(now * 1e3) & 0xFFFFFFFF, chancount, *self.radio, 255)

    def _run(self) -> None:
        last_heartbeat = 0.0
        start = time.monotonic()
        next_rc = next_gcs = next_rc_stream = self.next_status = start
        while not self._stop.is_set():
            now = time.monotonic()
            if now >= next_rc:
                next_rc += 1.0 / RC_HZ
                self._rc_loop(now, receiver_frame=self.receiver)
                self._failsafes(now)
            if now >= next_gcs:
                next_gcs += 1.0 / 3.0
                self._gcs_failsafe(now)
            out = self.servo_outputs()
            if not self.outputs or self.outputs[-1][1] != out:
                self.outputs.append((now, out))
            if now - last_heartbeat >= self.heartbeat_period:
                last_heartbeat = now
                mode = mav.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
                if self.armed:
                    mode |= mav.MAV_MODE_FLAG_SAFETY_ARMED
                self.conn.mav.heartbeat_send(
                    mav.MAV_TYPE_SUBMARINE, mav.MAV_AUTOPILOT_ARDUPILOTMEGA, mode, MANUAL, 4
                )
            if self.rc_period and now >= next_rc_stream:
                next_rc_stream = now + self.rc_period
                self._send_telemetry(now, out)
            if self.status_period and now >= self.next_status:
                self.next_status = now + self.status_period
                self.conn.mav.named_value_float_send(
                    int(now * 1e3) & 0xFFFFFFFF, b"PilotGain", self.gain
                )
            msg = self.conn.recv_match(blocking=True, timeout=0.002)
            if msg is not None:
                self._handle(msg, time.monotonic())

    def _param_value(self, name: str) -> None:
        self.conn.mav.param_value_send(
            name.encode(), float(self.params[name]), mav.MAV_PARAM_TYPE_REAL32, len(self.params), 0
        )

    def _manual_control(self, msg, now: float) -> None:
        """Sub::transform_manual_control_to_rc_override, without buttons and extensions."""
        rpy = 0.4 * self.gain
        throttle = 0.8 * self.gain
        values = (
            1500,
            1500,
            (msg.z - 500) * throttle + 1500,
            msg.r * rpy + 1500,
            msg.x * rpy + 1500,
            msg.y * rpy + 1500,
            1500,
            1500,
        )
        for i, value in enumerate(values):
            self._set_override(i, int(min(max(value, 1100), 1900)), now)

    def _handle(self, msg, now: float) -> None:
        kind = msg.get_type()
        from_gcs = msg.get_srcSystem() == int(self.params[self.gcs_param])
        if kind == "HEARTBEAT" and msg.type == mav.MAV_TYPE_GCS:
            self.gcs_heartbeats += 1
            if from_gcs:
                self.last_gcs = now
        elif kind == "COMMAND_LONG" and msg.command == mav.MAV_CMD_COMPONENT_ARM_DISARM:
            arm = msg.param1 == 1
            self.log.append((now, "arm" if arm else "disarm", msg.param1))
            if arm and self.prearm:
                self.conn.mav.statustext_send(mav.MAV_SEVERITY_CRITICAL, self.prearm.encode())
                self.conn.mav.command_ack_send(msg.command, mav.MAV_RESULT_FAILED)
                return
            if arm and not self.armed:
                self.armed = True
                self._text("Arming motors", now)
            elif not arm:
                self._disarm(now)
            self.conn.mav.command_ack_send(msg.command, mav.MAV_RESULT_ACCEPTED)
        elif kind == "RC_CHANNELS_OVERRIDE":
            values = [getattr(msg, f"chan{i}_raw", 0) for i in range(1, 19)]
            self.log.append((now, "override", values))
            values = values[:16]  # handle_rc_channels_override reads 16
            if not from_gcs:
                return
            self.last_pilot_input = now
            self.last_gcs = now
            for i, value in enumerate(values):
                if (i < 8 and value == UINT16_MAX) or (i >= 8 and value in (0, UINT16_MAX)):
                    continue
                if value == 0 or (i >= 8 and value == UINT16_MAX - 1):  # release
                    self._set_override(i, 0, now)
                else:
                    self._set_override(i, value, now)
        elif kind == "MANUAL_CONTROL":
            self.log.append((now, "manual", (msg.x, msg.y, msg.z, msg.r)))
            if msg.target != 1 or not from_gcs:
                return
            self._manual_control(msg, now)
            self.last_pilot_input = now
            self.last_gcs = now
        elif kind == "REQUEST_DATA_STREAM":
            self.log.append((now, "stream", (msg.req_stream_id, msg.req_message_rate)))
            period = 1.0 / msg.req_message_rate if msg.start_stop and msg.req_message_rate else 0
            if msg.req_stream_id in (mav.MAV_DATA_STREAM_RC_CHANNELS, mav.MAV_DATA_STREAM_ALL):
                self.rc_period = period
            if msg.req_stream_id in (mav.MAV_DATA_STREAM_EXTENDED_STATUS, mav.MAV_DATA_STREAM_ALL):
                self.status_period = period
                self.next_status = now
        elif kind == "PARAM_REQUEST_READ":
            name = msg.param_id.rstrip("\x00")
            self.log.append((now, "param_read", name))
            if name in self.params:
                self._param_value(name)
        elif kind == "PARAM_SET":
            name = msg.param_id.rstrip("\x00")
            self.log.append((now, "param_set", (name, msg.param_value)))
            if name in self.params:
                if name not in self.read_only:
                    self.params[name] = msg.param_value
                self._param_value(name)

    # --- for the tests ---
    def events(self, kind: str) -> list:
        return [data for _, k, data in list(self.log) if k == kind]

    def output_changes(self, after: float = 0.0) -> list[tuple[float, tuple[int, ...]]]:
        return [(t, out) for t, out in list(self.outputs) if t >= after]

    def close(self) -> None:
        self._stop.set()
        self._thread.join(timeout=2)
        self.conn.close()
