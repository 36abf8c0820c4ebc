"""A MAVLink peer that behaves as ArduSub (vectored frame, no RC receiver) on UDP loopback.

What it models, after ArduPilot's code (GCS_MAVLINK::handle_rc_channels_override,
RC_Channel::update, SRV_Channel::output_ch, AP_Motors6DOF's vectored frame, ArduSub's
failsafe.cpp and set_neutral_controls):

- RC_CHANNELS_OVERRIDE and MANUAL_CONTROL count only from the GCS id (``MAV_GCS_SYSID``, or
  ``SYSID_MYGCS`` with ``firmware="4.5"``). Channels 1-8: UINT16_MAX leaves a channel alone,
  0 releases it; channels 9-18 (MAVLink 2): 0 and UINT16_MAX leave it alone. An override
  lapses after ``RC_OVERRIDE_TIME``: the channel then reads the RC receiver (``receiver``: its
  sticks at 1500 µs) or, with no receiver, keeps the last value (radio_in is not refreshed).
- At start RC1-RC8 read 1500 µs and RC9-RC11 1100 µs (ArduSub's init_rc_in on hardware).
- RC1-RC6 (as ``RCMAP_*`` maps them) are pilot inputs: the mixer drives every output whose
  ``SERVOn_FUNCTION`` is a motor (33-38), while armed, from pitch, roll, throttle, yaw,
  forward and lateral (factors of the vectored frame, ±1 per 1 µs); disarmed motors sit at
  1500 µs. MANUAL_CONTROL x, y, z, r become overrides of forward, lateral, throttle and yaw
  (1500 + 0.4 * value; z centred on 500). An output with ``SERVOn_FUNCTION`` 51-66 (RCINn)
  copies RC channel n whatever the armed state.
- Pilot-input failsafe: no override or MANUAL_CONTROL for ``FS_PILOT_TIMEOUT`` sets RC1-RC6 to
  1500 µs (STATUSTEXT "Lost manual control"), and disarms when ``FS_PILOT_INPUT`` is 2.
- GCS failsafe: armed, and no GCS heartbeat for ``FS_GCS_TIMEOUT``: "GCS Failsafe", disarm
  (``FS_GCS_ENABLE`` 1 or 2).
- MAV_CMD_COMPONENT_ARM_DISARM: arming with ``prearm`` set answers STATUSTEXT ``prearm`` and
  COMMAND_ACK MAV_RESULT_FAILED; otherwise ACCEPTED. PARAM_REQUEST_READ of a known name
  answers PARAM_VALUE (an unknown name gets no answer, as ArduPilot does); PARAM_SET of a name
  not in ``read_only`` sets it, and every PARAM_SET answers PARAM_VALUE with the value held.

What it received is in ``log`` as (monotonic time, kind, data); every change of the servo
outputs in ``outputs`` as (monotonic time, tuple of 16 µs); failsafes in ``failsafes``.
"""

from __future__ import annotations

import os
import threading
import time

os.environ.setdefault("MAVLINK20", "1")

from pymavlink import mavutil

mav = mavutil.mavlink
UINT16_MAX = 65535

AXES = ("PITCH", "ROLL", "THROTTLE", "YAW", "FORWARD", "LATERAL")
VECTORED = {  # motor: factors on (pitch, roll, throttle, yaw, forward, lateral)
    1: (0, 0, 0, 1, -1, 1),
    2: (0, 0, 0, -1, -1, -1),
    3: (0, 0, 0, -1, 1, 1),
    4: (0, 0, 0, 1, 1, -1),
    5: (0, 1, -1, 0, 0, 0),
    6: (0, -1, -1, 0, 0, 0),
}
DOCUMENTED = {  # the layout of docs/thruster-protocol.md on a vectored BlueROV2
    "SERVO1_FUNCTION": 51,
    "SERVO2_FUNCTION": 52,
    **{f"SERVO{n}_FUNCTION": 32 + n for n in range(3, 7)},
    "RCMAP_PITCH": 7,
    "RCMAP_ROLL": 8,
    "RCMAP_THROTTLE": 3,
    "RCMAP_YAW": 4,
    "RCMAP_FORWARD": 5,
    "RCMAP_LATERAL": 6,
    "RC_OVERRIDE_TIME": 3.0,
    "FS_PILOT_INPUT": 1,
    "FS_PILOT_TIMEOUT": 3.0,
    "FS_GCS_ENABLE": 2,
    "FS_GCS_TIMEOUT": 5.0,
}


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
    ) -> None:
        self.conn = mavutil.mavlink_connection(
            f"udpout:127.0.0.1:{port}", source_system=1, source_component=1, dialect="ardupilotmega"
        )
        self.heartbeat_period = heartbeat_period
        gcs = "MAV_GCS_SYSID" if firmware >= "4.7" else "SYSID_MYGCS"
        self.params: dict[str, float] = {gcs: 255, **DOCUMENTED, **(params or {})}
        self.gcs_param = gcs
        self.prearm = prearm
        self.receiver = receiver
        self.read_only = read_only
        self.armed = False
        # radio_in as ArduSub's init_rc_in leaves it: RC1-RC8 at 1500 µs (pilot inputs, camera
        # pan and tilt), RC9-RC11 at 1100 µs (lights 1 and 2 at RC9_MIN/RC10_MIN, video switch)
        self.radio = [1500] * 8 + [1100] * 3 + [0] * 7
        self.override_at: list[float | None] = [None] * 18
        self.last_pilot_input = time.monotonic()
        self.pilot_failsafe = False
        self.last_gcs_heartbeat: float | None = None
        self.log: list[tuple[float, str, object]] = []
        self.outputs: list[tuple[float, tuple[int, ...]]] = []
        self.failsafes: list[tuple[float, str]] = []
        self.gcs_heartbeats = 0
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    # --- the vehicle ---
    def rc(self, channel: int) -> int:
        """What RC channel ``channel`` (1-based) reads now (RC_Channel::update)."""
        i = channel - 1
        at = self.override_at[i]
        if at is not None and time.monotonic() - at >= self.params["RC_OVERRIDE_TIME"] > 0:
            self.override_at[i] = None
            if self.receiver:
                self.radio[i] = 1500
        return self.radio[i]

    def servo_outputs(self) -> tuple[int, ...]:
        pilot = [self.rc(int(self.params[f"RCMAP_{axis}"])) - 1500 for axis in AXES]
        out = []
        for n in range(1, 17):
            function = int(self.params.get(f"SERVO{n}_FUNCTION", 0))
            if 51 <= function <= 66:
                out.append(self.rc(function - 50))
            elif 33 <= function <= 38:
                factors = VECTORED[function - 32]
                mixed = 1500 + sum(f * p for f, p in zip(factors, pilot, strict=True))
                out.append(min(max(mixed, 1100), 1900) if self.armed else 1500)
            else:
                out.append(0)
        return tuple(out)

    def _override(self, channel: int, value: int, now: float) -> None:
        self.radio[channel - 1] = value
        self.override_at[channel - 1] = now

    def _failsafes(self, now: float) -> None:
        if now - self.last_pilot_input < self.params["FS_PILOT_TIMEOUT"]:
            self.pilot_failsafe = False
        elif self.params["FS_PILOT_INPUT"] and not self.pilot_failsafe:
            self.pilot_failsafe = True
            self._text("Lost manual control", now)
            for channel in range(1, 7):  # set_neutral_controls
                self._override(channel, 1500, now)
            if self.params["FS_PILOT_INPUT"] == 2:
                self.armed = False
        timeout = self.params["FS_GCS_TIMEOUT"]
        last = self.last_gcs_heartbeat
        if self.armed and self.params["FS_GCS_ENABLE"] and last and now - last > timeout:
            self._text("GCS Failsafe", now)
            self.armed = False

    def _text(self, text: str, now: float) -> None:
        self.failsafes.append((now, text))
        self.conn.mav.statustext_send(mav.MAV_SEVERITY_CRITICAL, text.encode())

    def _run(self) -> None:
        last_heartbeat = 0.0
        next_servo = time.monotonic()
        while not self._stop.is_set():
            now = time.monotonic()
            self._failsafes(now)
            out = self.servo_outputs()
            if not self.outputs or self.outputs[-1][1] != out:
                self.outputs.append((now, out))
            if now - last_heartbeat >= self.heartbeat_period:
                last_heartbeat = now
                mode = mav.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
                if self.armed:
                    mode |= mav.MAV_MODE_FLAG_SAFETY_ARMED
                self.conn.mav.heartbeat_send(
                    mav.MAV_TYPE_SUBMARINE, mav.MAV_AUTOPILOT_ARDUPILOTMEGA, mode, 19, 4
                )
            if now >= next_servo:
                next_servo = now + 0.05
                self.conn.mav.servo_output_raw_send(int(now * 1e6) & 0xFFFFFFFF, 0, *out)
            msg = self.conn.recv_match(blocking=True, timeout=0.005)
            if msg is not None:
                self._handle(msg, time.monotonic())

    def _param_value(self, name: str) -> None:
        self.conn.mav.param_value_send(
            name.encode(), float(self.params[name]), mav.MAV_PARAM_TYPE_REAL32, len(self.params), 0
        )

    def _handle(self, msg, now: float) -> None:
        kind = msg.get_type()
        from_gcs = msg.get_srcSystem() == int(self.params[self.gcs_param])
        if kind == "HEARTBEAT" and msg.type == mav.MAV_TYPE_GCS:
            self.gcs_heartbeats += 1
            if from_gcs:
                self.last_gcs_heartbeat = now
        elif kind == "COMMAND_LONG" and msg.command == mav.MAV_CMD_COMPONENT_ARM_DISARM:
            arm = msg.param1 == 1
            self.log.append((now, "arm" if arm else "disarm", msg.param1))
            if arm and self.prearm:
                self.conn.mav.statustext_send(mav.MAV_SEVERITY_CRITICAL, self.prearm.encode())
                self.conn.mav.command_ack_send(msg.command, mav.MAV_RESULT_FAILED)
                return
            self.armed = arm
            self.conn.mav.command_ack_send(msg.command, mav.MAV_RESULT_ACCEPTED)
        elif kind == "RC_CHANNELS_OVERRIDE":
            values = [getattr(msg, f"chan{i}_raw", 0) for i in range(1, 19)]
            self.log.append((now, "override", values))
            if not from_gcs:
                return
            self.last_pilot_input = now
            for i, value in enumerate(values):
                ignore = (UINT16_MAX,) if i < 8 else (0, UINT16_MAX)
                if value in ignore:
                    continue
                if value == 0 or (i >= 8 and value == UINT16_MAX - 1):  # release
                    self.override_at[i] = None
                    if self.receiver:
                        self.radio[i] = 1500
                else:
                    self._override(i + 1, value, now)
        elif kind == "MANUAL_CONTROL":
            self.log.append((now, "manual", (msg.x, msg.y, msg.z, msg.r)))
            if not from_gcs:
                return
            self.last_pilot_input = now
            for axis, value in (("FORWARD", msg.x), ("LATERAL", msg.y), ("YAW", msg.r)):
                self._override(int(self.params[f"RCMAP_{axis}"]), round(1500 + 0.4 * value), now)
            throttle = round(1500 + 0.8 * (msg.z - 500))
            self._override(int(self.params["RCMAP_THROTTLE"]), throttle, now)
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
