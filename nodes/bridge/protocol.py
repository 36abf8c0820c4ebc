"""The framed binary protocol between the bridge and a thruster microcontroller (pure, no I/O).

A frame on the wire (every multi-byte field little-endian)::

    +------+-----+----+-------------+--------+
    | 0xA5 | LEN | ID | PAYLOAD     | CRC-16 |
    +------+-----+----+-------------+--------+
      1 B    1 B  1 B   LEN bytes     2 B, little-endian

``LEN`` counts the payload bytes only (0..``MAX_PAYLOAD``). The CRC is CRC-16/CCITT-FALSE
(polynomial 0x1021, initial value 0xFFFF, no reflection, no final XOR; check value 0x29B1 for
the ASCII bytes ``123456789``) over ``LEN``, ``ID`` and ``PAYLOAD``, not over the start byte.
A receiver that meets a bad length or a bad CRC drops the start byte only and hunts for the
next 0xA5 from the byte after it, so it resynchronises after garbage or a torn frame. The
messages and their payloads are described in docs/thruster-protocol.md and below.
"""

from __future__ import annotations

import struct
from dataclasses import dataclass, field
from enum import IntEnum, IntFlag

START = 0xA5
MAX_PAYLOAD = 64
"""Largest payload a device accepts [bytes]; a longer LEN is a framing error."""
HEADER = 3
"""Start byte, LEN and ID [bytes]."""
OVERHEAD = HEADER + 2
"""Bytes of a frame besides its payload [bytes]."""


class MsgId(IntEnum):
    """Message identifiers: host to device below 0x80, device to host from 0x80."""

    SET_THRUST = 0x01
    ARM = 0x02
    HEARTBEAT = 0x03
    TELEMETRY = 0x81


class SetpointKind(IntEnum):
    """Unit of the values in a SET_THRUST message."""

    PWM_US = 0  # ESC pulse width [µs], 1500 neutral
    RPM = 1  # shaft speed [rev/min], signed


class Fault(IntFlag):
    """Fault bits of TELEMETRY; any bit set means the device has stopped and disarmed."""

    OVERCURRENT = 0x0001
    UNDERVOLTAGE = 0x0002
    OVERTEMPERATURE = 0x0004
    COMM_TIMEOUT = 0x0008
    STALL = 0x0010
    BAD_COMMAND = 0x0020


def crc16_ccitt_false(data: bytes, crc: int = 0xFFFF) -> int:
    """CRC-16/CCITT-FALSE of ``data``: poly 0x1021, init 0xFFFF, no reflection, xorout 0."""
    for byte in data:
        crc ^= byte << 8
        for _ in range(8):
            crc = ((crc << 1) ^ 0x1021) if crc & 0x8000 else (crc << 1)
            crc &= 0xFFFF
    return crc


def encode_frame(msg_id: int, payload: bytes = b"") -> bytes:
    """One frame carrying ``payload`` as message ``msg_id``."""
    if len(payload) > MAX_PAYLOAD:
        raise ValueError(f"payload of {len(payload)} bytes exceeds {MAX_PAYLOAD}")
    if not 0 <= msg_id <= 0xFF:
        raise ValueError(f"message id {msg_id} does not fit a byte")
    body = bytes([len(payload), msg_id]) + payload
    return bytes([START]) + body + struct.pack("<H", crc16_ccitt_false(body))


@dataclass(frozen=True)
class Frame:
    """A frame whose length and CRC checked out; the payload is not interpreted yet."""

    msg_id: int
    payload: bytes


def plausible(msg_id: int, length: int) -> bool:
    """Whether LEN fits the layout of message ``msg_id`` (see ``encode``); an unknown id or a
    length no message of that id can have is a framing error, caught before waiting for it."""
    if msg_id == MsgId.SET_THRUST:
        return length >= 2 and length % 2 == 0
    if msg_id in (MsgId.ARM, MsgId.HEARTBEAT):
        return length == 1
    if msg_id == MsgId.TELEMETRY:
        return length >= 8 and (length - 8) % 4 == 0
    return False


@dataclass
class FrameDecoder:
    """Incremental frame parser: ``feed`` bytes as they arrive, get whole valid frames back.

    Counts what it threw away: ``crc_errors`` (frames whose CRC did not match),
    ``length_errors`` (LEN above ``MAX_PAYLOAD`` or not ``plausible`` for its id) and
    ``skipped`` (bytes dropped while hunting for a start byte, including those of rejected
    frames).
    """

    frames: int = 0
    crc_errors: int = 0
    length_errors: int = 0
    skipped: int = 0
    _buffer: bytearray = field(default_factory=bytearray, repr=False)

    def feed(self, data: bytes) -> list[Frame]:
        """Append ``data`` and return every complete, valid frame now in the buffer."""
        buf = self._buffer
        buf.extend(data)
        out: list[Frame] = []
        while True:
            start = buf.find(START)
            if start < 0:
                self.skipped += len(buf)
                buf.clear()
                return out
            if start:
                self.skipped += start
                del buf[:start]
            if len(buf) < HEADER:
                return out
            length = buf[1]
            if length > MAX_PAYLOAD or not plausible(buf[2], length):
                self.length_errors += 1
                self._drop_start()
                continue
            end = OVERHEAD + length
            if len(buf) < end:
                return out
            body = bytes(buf[1 : HEADER + length])
            (crc,) = struct.unpack_from("<H", buf, HEADER + length)
            if crc != crc16_ccitt_false(body):
                self.crc_errors += 1
                self._drop_start()
                continue
            out.append(Frame(buf[2], bytes(buf[HEADER : end - 2])))
            self.frames += 1
            del buf[:end]

    def idle(self) -> list[Frame]:
        """The line went quiet: a partial frame still pending is torn (or a false start that
        swallowed real frames), so hunt through it byte by byte; return what that uncovers."""
        out: list[Frame] = []
        while self._buffer:
            self.skipped += 1
            del self._buffer[:1]
            out += self.feed(b"")
        return out

    def _drop_start(self) -> None:
        self.skipped += 1
        del self._buffer[:1]

    @property
    def pending(self) -> int:
        """Bytes held waiting for the rest of a frame."""
        return len(self._buffer)


class ProtocolError(ValueError):
    """A valid frame whose id is unknown or whose payload does not fit its message."""


@dataclass(frozen=True)
class SetThrust:
    """Host to device: one setpoint per thruster, in ``kind`` units (int16 each)."""

    kind: SetpointKind
    values: tuple[int, ...]


@dataclass(frozen=True)
class Arm:
    """Host to device: arm (True) or disarm (False); arming also clears latched faults."""

    arm: bool


@dataclass(frozen=True)
class Heartbeat:
    """Either way: keeps the link alive; ``counter`` wraps at 256."""

    counter: int


@dataclass(frozen=True)
class ThrusterTelemetry:
    """What one thruster reports: shaft speed [rev/min] and motor current [A]."""

    rpm: int
    current: float


@dataclass(frozen=True)
class Telemetry:
    """Device to host: armed flag, fault bits, bus voltage [V], receive errors, per thruster."""

    armed: bool
    faults: Fault
    voltage: float
    rx_errors: int
    thrusters: tuple[ThrusterTelemetry, ...]


Message = SetThrust | Arm | Heartbeat | Telemetry

_I16 = (-32768, 32767)


def _check_i16(values: tuple[int, ...]) -> None:
    for value in values:
        if not _I16[0] <= value <= _I16[1]:
            raise ValueError(f"setpoint {value} does not fit int16")


def encode(message: Message) -> bytes:
    """The frame of ``message``.

    Payloads: SET_THRUST ``u8 kind, u8 n, n x i16``; ARM ``u8 0|1``; HEARTBEAT ``u8 counter``;
    TELEMETRY ``u8 flags (bit 0 armed), u16 faults, u16 voltage [mV], u16 rx_errors, u8 n,
    n x (i16 rpm, u16 current [10 mA])``.
    """
    if isinstance(message, SetThrust):
        _check_i16(message.values)
        n = len(message.values)
        payload = struct.pack(f"<BB{n}h", int(message.kind), n, *message.values)
        return encode_frame(MsgId.SET_THRUST, payload)
    if isinstance(message, Arm):
        return encode_frame(MsgId.ARM, bytes([1 if message.arm else 0]))
    if isinstance(message, Heartbeat):
        return encode_frame(MsgId.HEARTBEAT, bytes([message.counter & 0xFF]))
    if isinstance(message, Telemetry):
        parts = [
            struct.pack(
                "<BHHHB",
                1 if message.armed else 0,
                int(message.faults) & 0xFFFF,
                min(0xFFFF, max(0, round(message.voltage * 1000))),
                min(0xFFFF, message.rx_errors),
                len(message.thrusters),
            )
        ]
        for thruster in message.thrusters:
            _check_i16((thruster.rpm,))
            current = min(0xFFFF, max(0, round(thruster.current * 100)))
            parts.append(struct.pack("<hH", thruster.rpm, current))
        return encode_frame(MsgId.TELEMETRY, b"".join(parts))
    raise TypeError(f"not a protocol message: {message!r}")


def decode(frame: Frame) -> Message:
    """The message in a valid frame; ProtocolError when the id or the payload is wrong."""
    p = frame.payload
    try:
        if frame.msg_id == MsgId.SET_THRUST:
            kind, n = struct.unpack_from("<BB", p)
            if len(p) != 2 + 2 * n:
                raise ProtocolError(f"SET_THRUST: {len(p)} bytes for {n} setpoints")
            values = struct.unpack_from(f"<{n}h", p, 2)
            return SetThrust(SetpointKind(kind), tuple(values))
        if frame.msg_id == MsgId.ARM:
            if len(p) != 1 or p[0] > 1:
                raise ProtocolError(f"ARM: bad payload {p.hex()}")
            return Arm(bool(p[0]))
        if frame.msg_id == MsgId.HEARTBEAT:
            if len(p) != 1:
                raise ProtocolError(f"HEARTBEAT: {len(p)} bytes, expected 1")
            return Heartbeat(p[0])
        if frame.msg_id == MsgId.TELEMETRY:
            flags, faults, millivolts, rx_errors, n = struct.unpack_from("<BHHHB", p)
            if len(p) != 8 + 4 * n:
                raise ProtocolError(f"TELEMETRY: {len(p)} bytes for {n} thrusters")
            thrusters = tuple(
                ThrusterTelemetry(rpm, centiamps / 100.0)
                for rpm, centiamps in struct.iter_unpack("<hH", p[8:])
            )
            return Telemetry(
                bool(flags & 1), Fault(faults), millivolts / 1000.0, rx_errors, thrusters
            )
    except (struct.error, ValueError) as error:
        if isinstance(error, ProtocolError):
            raise
        raise ProtocolError(f"message 0x{frame.msg_id:02x}: {error}") from None
    raise ProtocolError(f"unknown message id 0x{frame.msg_id:02x}")
