"""A MAVLink peer that behaves like ArduSub with RC passthrough, on UDP loopback (pymavlink).

It sends HEARTBEAT (armed flag in base_mode) and SERVO_OUTPUT_RAW, answers
MAV_CMD_COMPONENT_ARM_DISARM with COMMAND_ACK, and passes RC_CHANNELS_OVERRIDE channels 1..8
to servo outputs 1..8 while armed (1500 µs while disarmed), as SERVOn_FUNCTION = RCINn does.
Everything it received is kept in ``log`` as (monotonic time, kind, data).
"""

from __future__ import annotations

import threading
import time

from pymavlink import mavutil

mav = mavutil.mavlink


class ArduSubPeer:
    def __init__(self, port: int, heartbeat_period: float = 0.1) -> None:
        self.conn = mavutil.mavlink_connection(
            f"udpout:127.0.0.1:{port}", source_system=1, source_component=1, dialect="ardupilotmega"
        )
        self.heartbeat_period = heartbeat_period
        self.armed = False
        self.rc = [1500] * 8
        self.log: list[tuple[float, str, object]] = []
        self.gcs_heartbeats = 0
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    def _run(self) -> None:
        last_heartbeat = 0.0
        next_servo = time.monotonic()
        while not self._stop.is_set():
            now = time.monotonic()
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
                out = self.rc if self.armed else [1500] * 8
                self.conn.mav.servo_output_raw_send(int(now * 1e6) & 0xFFFFFFFF, 0, *out)
            msg = self.conn.recv_match(blocking=True, timeout=0.005)
            if msg is not None:
                self._handle(msg)

    def _handle(self, msg) -> None:
        kind = msg.get_type()
        if kind == "HEARTBEAT" and msg.type == mav.MAV_TYPE_GCS:
            self.gcs_heartbeats += 1
        elif kind == "COMMAND_LONG" and msg.command == mav.MAV_CMD_COMPONENT_ARM_DISARM:
            self.armed = msg.param1 == 1
            self.log.append((time.monotonic(), "arm" if self.armed else "disarm", msg.param1))
            self.conn.mav.command_ack_send(msg.command, mav.MAV_RESULT_ACCEPTED)
        elif kind == "RC_CHANNELS_OVERRIDE":
            values = [getattr(msg, f"chan{i}_raw", 0) for i in range(1, 19)]
            for i, value in enumerate(values[:8]):
                if value not in (0, 65535):
                    self.rc[i] = value
            self.log.append((time.monotonic(), "override", values))

    def events(self, kind: str) -> list:
        return [data for _, k, data in list(self.log) if k == kind]

    def close(self) -> None:
        self._stop.set()
        self._thread.join(timeout=2)
        self.conn.close()
