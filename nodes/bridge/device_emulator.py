"""``hil device-emulator --pty``: the thruster microcontroller's firmware on a pseudo-terminal.

The emulator opens a pty (``os.openpty``), prints its slave path (and keeps a symlink to it at
``--link``, so a bridge configured with that path finds the device again after a re-plug), and
speaks the protocol of nodes/bridge/protocol.py on the master side, as the firmware would:

- starts disarmed; ARM 1 arms and clears latched faults, ARM 0 disarms; setpoints move the
  thrusters only while armed;
- armed with no valid frame for ``--comm-timeout`` [s]: latches COMM_TIMEOUT, disarms, stops;
- any fault bit disarms and stops; the fault stays until an ARM whose cause has gone;
- thrusters: shaft speed follows the setpoint's speed (ESC pulse width through the thrust map)
  with a first-order lag, current grows with the cube of speed, the bus voltage sags with it;
- TELEMETRY at ``--telemetry-rate``; CRC or framing errors it receives are counted (rx_errors).

Fault switches and link tricks are lines on standard input (one command a line):
``fault NAME on|off`` (overcurrent, undervoltage, overtemperature, stall), ``unplug [S]`` (close
the pty; re-plug on a new one after S seconds if given), ``plug``, ``garbage N`` (N random
bytes), ``corrupt N`` (next N telemetry frames with a bad CRC), ``malformed N`` (N frames with
a good CRC and a bad payload), ``silence S`` (no telemetry for S seconds), ``quit``.

With ``--log PATH`` every received setpoint change, arm, disarm, fault and plug event is a JSON
line with the wall time ``t_ns`` at which the device saw it: what tests measure latency with.
This is a device, not a node: it runs on the wall clock of the machine it stands in for.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import select
import signal
import sys
import time
import tty
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO, Any

import numpy as np

from nodes.bridge import protocol as proto
from nodes.bridge.thrustmap import ThrustMap

SWITCHES = {
    "overcurrent": proto.Fault.OVERCURRENT,
    "undervoltage": proto.Fault.UNDERVOLTAGE,
    "overtemperature": proto.Fault.OVERTEMPERATURE,
    "stall": proto.Fault.STALL,
}
"""Fault switches that stdin commands can throw."""
NO_FAULT = proto.Fault(0)


@dataclass
class Firmware:
    """The device logic and thruster dynamics; time ``now`` [s] is passed in (pure, no I/O)."""

    thrust_map: ThrustMap
    n: int = 2
    time_constant: float = 0.1  # s, shaft speed lag
    comm_timeout: float = 0.5  # s
    current_max: float = 20.0  # A at the table's top speed
    voltage_nominal: float = 16.0  # V
    resistance: float = 0.03  # ohm, source resistance of the bus
    armed: bool = False
    faults: proto.Fault = NO_FAULT
    switches: proto.Fault = NO_FAULT
    rpm: list[float] = field(default_factory=list)
    target: list[float] = field(default_factory=list)
    setpoint: tuple[int, ...] = ()
    kind: proto.SetpointKind = proto.SetpointKind.PWM_US
    rx_errors: int = 0
    last_rx: float = 0.0
    last_advance: float | None = None

    def __post_init__(self) -> None:
        self.rpm = [0.0] * self.n
        self.target = [0.0] * self.n
        self.rpm_max = float(np.max(np.abs(self.thrust_map.table[:, 2])))

    def speed_of(self, kind: proto.SetpointKind, value: int) -> float:
        """Shaft speed [rpm] a setpoint asks for (pulse widths through the thrust map)."""
        if kind == proto.SetpointKind.RPM:
            return float(min(max(value, -self.rpm_max), self.rpm_max))
        thrust = self.thrust_map.thrust(float(value), "pwm")
        return float(self.thrust_map.setpoint(thrust, "rpm"))

    def receive(self, message: proto.Message, now: float) -> list[dict[str, Any]]:
        """Act on one host message; returns the events worth logging."""
        self.last_rx = now
        events: list[dict[str, Any]] = []
        if isinstance(message, proto.SetThrust):
            if len(message.values) != self.n:
                self.rx_errors += 1
                return [{"event": "bad_setpoint", "values": list(message.values)}]
            if message.values != self.setpoint or message.kind != self.kind:
                events.append(
                    {
                        "event": "setpoint",
                        "kind": message.kind.name.lower(),
                        "values": list(message.values),
                        "armed": self.armed,
                    }
                )
            self.setpoint, self.kind = message.values, message.kind
            if self.armed:
                self.target = [self.speed_of(message.kind, v) for v in message.values]
        elif isinstance(message, proto.Arm):
            if message.arm:
                self.faults = self.switches
                self.armed = not self.faults
                events.append({"event": "arm", "armed": self.armed, "faults": _names(self.faults)})
            else:
                events.append({"event": "disarm", "was_armed": self.armed})
                self._stop()
        return events

    def _stop(self) -> None:
        self.armed = False
        self.target = [0.0] * self.n

    def _fault(self, bits: proto.Fault) -> list[dict[str, Any]]:
        new = bits & ~self.faults
        self.faults |= bits
        if not new:
            return []
        was_armed = self.armed
        self._stop()
        return [{"event": "fault", "faults": _names(self.faults), "was_armed": was_armed}]

    def advance(self, now: float) -> list[dict[str, Any]]:
        """Move the thrusters on to ``now`` [s]; raise comm-timeout and switched faults."""
        events: list[dict[str, Any]] = []
        if self.switches:
            events += self._fault(self.switches)
        if self.armed and now - self.last_rx > self.comm_timeout:
            events += self._fault(proto.Fault.COMM_TIMEOUT)
        dt = 0.0 if self.last_advance is None else now - self.last_advance
        self.last_advance = now
        a = 1.0 - math.exp(-dt / self.time_constant) if dt > 0 else 0.0
        stalled = bool(self.faults & proto.Fault.STALL)
        for i in range(self.n):
            goal = 0.0 if stalled else self.target[i]
            self.rpm[i] += a * (goal - self.rpm[i])
        return events

    def currents(self) -> list[float]:
        """Motor currents [A]: a cube law in shaft speed, plus a little when armed."""
        idle = 0.05 if self.armed else 0.0
        return [self.current_max * (abs(r) / self.rpm_max) ** 3 + idle for r in self.rpm]

    def telemetry(self) -> proto.Telemetry:
        currents = self.currents()
        voltage = self.voltage_nominal - self.resistance * sum(currents)
        if self.switches & proto.Fault.UNDERVOLTAGE:
            voltage = 0.6 * self.voltage_nominal
        return proto.Telemetry(
            armed=self.armed,
            faults=self.faults,
            voltage=voltage,
            rx_errors=self.rx_errors,
            thrusters=tuple(
                proto.ThrusterTelemetry(round(r), c)
                for r, c in zip(self.rpm, currents, strict=True)
            ),
        )


def _names(faults: proto.Fault) -> list[str]:
    return [f.name.lower() for f in proto.Fault if f in faults]


class PtyPort:
    """The device's end of a pseudo-terminal; a symlink at ``link`` names the slave."""

    def __init__(self, link: Path | None) -> None:
        self.link = link
        self.master: int | None = None
        self.slave: int | None = None
        self.path = ""

    def plug(self) -> str:
        self.master, self.slave = os.openpty()
        tty.setraw(self.slave)
        os.set_blocking(self.master, False)
        self.path = os.ttyname(self.slave)
        if self.link is not None:
            tmp = self.link.with_name(self.link.name + ".new")
            tmp.unlink(missing_ok=True)
            tmp.symlink_to(self.path)
            tmp.replace(self.link)
        return self.path

    def unplug(self) -> None:
        if self.link is not None:
            self.link.unlink(missing_ok=True)
        for fd in (self.master, self.slave):
            if fd is not None:
                os.close(fd)
        self.master = self.slave = None

    @property
    def plugged(self) -> bool:
        return self.master is not None

    def read(self) -> bytes:
        if self.master is None:
            return b""
        try:
            return os.read(self.master, 4096)
        except (BlockingIOError, OSError):
            return b""

    def write(self, data: bytes) -> None:
        if self.master is None:
            return
        try:
            os.write(self.master, data)
        except (BlockingIOError, OSError):
            pass  # nobody reads the line: the bytes are lost, as on a real UART


class Emulator:
    """The firmware on a pty, its telemetry clock, stdin commands and the event log."""

    def __init__(self, args: argparse.Namespace) -> None:
        self.firmware = Firmware(
            ThrustMap.from_config({"map": args.map}),
            n=args.thrusters,
            time_constant=args.time_constant,
            comm_timeout=args.comm_timeout,
        )
        self.port = PtyPort(Path(args.link) if args.link else None)
        self.decoder = proto.FrameDecoder()
        self.period = 1.0 / args.telemetry_rate
        self.rng = np.random.default_rng(args.seed)
        self.log: IO[str] | None = open(args.log, "a") if args.log else None  # noqa: SIM115
        self.corrupt = 0
        self.silent_until = 0.0
        self.replug_at: float | None = None
        self.running = True
        self.deadline = time.monotonic() + args.duration if args.duration else None

    def event(self, record: dict[str, Any]) -> None:
        if self.log is not None:
            self.log.write(json.dumps({"t_ns": time.time_ns(), **record}) + "\n")
            self.log.flush()

    def say(self, text: str) -> None:
        print(text, flush=True)

    def plug(self) -> None:
        path = self.port.plug()
        self.decoder = proto.FrameDecoder()
        self.firmware = Firmware(
            self.firmware.thrust_map,
            n=self.firmware.n,
            time_constant=self.firmware.time_constant,
            comm_timeout=self.firmware.comm_timeout,
            switches=self.firmware.switches,
        )
        self.event({"event": "plugged", "path": path})
        self.say(f"pty {path}")
        if self.port.link is not None:
            self.say(f"link {self.port.link}")

    def command(self, line: str, now: float) -> None:
        words = line.split()
        if not words:
            return
        verb, rest = words[0], words[1:]
        try:
            if verb == "fault" and len(rest) == 2 and rest[0] in SWITCHES:
                bit = SWITCHES[rest[0]]
                if rest[1] == "on":
                    self.firmware.switches |= bit
                else:
                    self.firmware.switches &= ~bit
            elif verb == "unplug":
                self.port.unplug()
                self.event({"event": "unplugged"})
                self.replug_at = now + float(rest[0]) if rest else None
            elif verb == "plug" and not self.port.plugged:
                self.plug()
            elif verb == "garbage":
                self.port.write(self.rng.integers(0, 256, int(rest[0]), dtype=np.uint8).tobytes())
            elif verb == "corrupt":
                self.corrupt += int(rest[0])
            elif verb == "malformed":
                for i in range(int(rest[0])):
                    bad = proto.encode_frame(0x7F, b"\x00") if i % 2 else b""
                    self.port.write(bad or proto.encode_frame(proto.MsgId.TELEMETRY, b"\x01\x02"))
            elif verb == "silence":
                self.silent_until = now + float(rest[0])
            elif verb == "quit":
                self.running = False
            else:
                self.say(f"error: unknown command {line.strip()!r}")
                return
        except (ValueError, IndexError):
            self.say(f"error: bad arguments in {line.strip()!r}")
            return
        self.say(f"ok {line.strip()}")

    def run(self) -> int:
        self.plug()
        self.say("ready")
        stdin_open = True
        pending = b""
        next_telemetry = time.monotonic()
        while self.running:
            now = time.monotonic()
            if self.deadline is not None and now >= self.deadline:
                break
            if self.replug_at is not None and now >= self.replug_at:
                self.replug_at = None
                self.plug()
            fds = [self.port.master] if self.port.master is not None else []
            if stdin_open:
                fds.append(sys.stdin.fileno())
            ready, _, _ = select.select(fds, [], [], max(0.0, next_telemetry - now))
            now = time.monotonic()
            if stdin_open and sys.stdin.fileno() in ready:
                chunk = os.read(sys.stdin.fileno(), 4096)
                stdin_open = bool(chunk)
                pending += chunk
                while b"\n" in pending:
                    line, _, pending = pending.partition(b"\n")
                    self.command(line.decode(errors="replace"), now)
            if self.port.master is not None and self.port.master in ready:
                self.receive(self.port.read(), now)
            for record in self.firmware.advance(now):
                self.event(record)
            if now >= next_telemetry:
                next_telemetry += self.period
                if next_telemetry < now:
                    next_telemetry = now + self.period
                if now >= self.silent_until:
                    self.send_telemetry()
        self.port.unplug()
        return 0

    def receive(self, data: bytes, now: float) -> None:
        before = self.decoder.crc_errors + self.decoder.length_errors
        for frame in self.decoder.feed(data):
            try:
                message = proto.decode(frame)
            except proto.ProtocolError:
                self.firmware.rx_errors += 1
                continue
            for record in self.firmware.receive(message, now):
                self.event(record)
        self.firmware.rx_errors += self.decoder.crc_errors + self.decoder.length_errors - before

    def send_telemetry(self) -> None:
        frame = bytearray(proto.encode(self.firmware.telemetry()))
        if self.corrupt:
            self.corrupt -= 1
            frame[-1] ^= 0xFF
        self.port.write(bytes(frame))


def cmd_device_emulator(args: argparse.Namespace) -> int:
    emulator = Emulator(args)

    def stop(*_: Any) -> None:
        emulator.running = False

    signal.signal(signal.SIGTERM, stop)
    signal.signal(signal.SIGINT, stop)
    return emulator.run()
