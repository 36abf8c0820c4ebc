"""The framed thruster protocol: CRC test vectors, round trips, resynchronisation."""

from __future__ import annotations

import struct

import pytest
from hypothesis import given
from hypothesis import strategies as st

from nodes.bridge import protocol as proto

TELEMETRY = proto.Telemetry(
    armed=True,
    faults=proto.Fault.OVERCURRENT | proto.Fault.STALL,
    voltage=15.87,
    rx_errors=3,
    thrusters=(proto.ThrusterTelemetry(1234, 4.56), proto.ThrusterTelemetry(-3500, 19.99)),
)


@pytest.mark.parametrize(
    ("data", "crc"),
    [
        # the catalogue check value of CRC-16/CCITT-FALSE (alias IBM-3740); the other values
        # were checked against fastcrc.crc16.ibm_3740, an independent implementation
        (b"123456789", 0x29B1),
        (b"", 0xFFFF),
        (b"A", 0xB915),
        (bytes(range(256)), 0x3FBD),
    ],
)
def test_crc16_ccitt_false_vectors(data, crc):
    assert proto.crc16_ccitt_false(data) == crc


def test_frame_bytes_are_as_documented():
    frame = proto.encode(proto.Arm(True))
    # start, LEN = 1, ID = 0x02, payload 0x01, CRC over (01 02 01) little-endian
    crc = proto.crc16_ccitt_false(bytes([1, 2, 1]))
    assert frame == bytes([0xA5, 1, 2, 1]) + struct.pack("<H", crc)
    assert frame.hex(" ") == "a5 01 02 01 ef 8d"  # the example of docs/thruster-protocol.md
    setpoint = proto.encode(proto.SetThrust(proto.SetpointKind.PWM_US, (1615, 1370)))
    assert setpoint[:3] == bytes([0xA5, 6, 0x01])
    assert setpoint[3:9] == bytes([0, 2]) + struct.pack("<hh", 1615, 1370)


@pytest.mark.parametrize(
    "message",
    [
        proto.SetThrust(proto.SetpointKind.PWM_US, (1100, 1900)),
        proto.SetThrust(proto.SetpointKind.RPM, (-3500, 0, 42)),
        proto.Arm(False),
        proto.Arm(True),
        proto.Heartbeat(255),
        TELEMETRY,
    ],
)
def test_round_trip(message):
    (frame,) = proto.FrameDecoder().feed(proto.encode(message))
    assert proto.decode(frame) == message


def test_byte_by_byte_feed_gives_the_frame_once():
    decoder = proto.FrameDecoder()
    data = proto.encode(TELEMETRY)
    got = [f for b in data for f in decoder.feed(bytes([b]))]
    assert [proto.decode(f) for f in got] == [TELEMETRY]
    assert decoder.pending == 0


def test_resynchronises_after_garbage_bad_crc_and_bad_length():
    good = proto.encode(proto.Heartbeat(7))
    corrupted = bytearray(proto.encode(proto.Heartbeat(8)))
    corrupted[-1] ^= 0x55
    fake_start = bytes([0xA5, 200, 1, 2, 3])  # LEN 200 > MAX_PAYLOAD
    stream = b"\x00\xff\x13" + fake_start + bytes(corrupted) + good + b"\xa5" + good
    decoder = proto.FrameDecoder()
    frames = decoder.feed(stream)
    assert [proto.decode(f) for f in frames] == [proto.Heartbeat(7), proto.Heartbeat(7)]
    assert decoder.crc_errors == 1  # the corrupted frame
    assert decoder.length_errors == 2  # LEN 200, and the lone 0xA5 whose LEN byte is 0xA5
    assert decoder.frames == 2


@given(st.binary(max_size=300), st.binary(max_size=300))
def test_any_garbage_around_a_frame_never_hides_it(before, after):
    frame = proto.encode(TELEMETRY)
    decoder = proto.FrameDecoder()
    # a garbage prefix may end in a false header that swallows the frame start; the decoder
    # must still find the frame, since it drops only one byte per failed header, and a false
    # header still waiting for its bytes is resolved when the line goes idle
    frames = decoder.feed(before + frame + after + frame)
    frames += decoder.idle()
    decoded = [proto.decode(f) for f in frames if f.msg_id == proto.MsgId.TELEMETRY]
    assert decoded.count(TELEMETRY) >= 1
    assert frames[-1] == proto.Frame(proto.MsgId.TELEMETRY, frame[3:-2])
    assert decoder.pending == 0


@pytest.mark.parametrize(
    ("msg_id", "payload", "why"),
    [
        (0x7F, b"\x00", "unknown message id"),
        (proto.MsgId.TELEMETRY, b"\x01\x02", "message 0x81"),
        (proto.MsgId.TELEMETRY, bytes(8) + b"\x00", "TELEMETRY: 9 bytes"),
        (proto.MsgId.SET_THRUST, b"\x00\x02\x01", "SET_THRUST"),
        (proto.MsgId.ARM, b"\x07", "ARM"),
        (proto.MsgId.SET_THRUST, b"\x09\x00", "message 0x01"),  # kind 9 does not exist
    ],
)
def test_malformed_payloads_raise_protocol_error(msg_id, payload, why):
    with pytest.raises(proto.ProtocolError, match=why):
        proto.decode(proto.Frame(msg_id, payload))
    decoder = proto.FrameDecoder()
    frames = decoder.feed(proto.encode_frame(msg_id, payload))
    if not proto.plausible(msg_id, len(payload)):  # refused at the header, before the CRC
        assert frames == [] and decoder.length_errors == 1 and decoder.pending == 0
    else:
        assert frames == [proto.Frame(msg_id, payload)]


def test_an_implausible_header_does_not_wait_for_its_bytes():
    """A false start whose LEN cannot belong to its id is dropped at once, not after LEN bytes."""
    frame = proto.encode(TELEMETRY)
    decoder = proto.FrameDecoder()
    assert decoder.feed(bytes([proto.START, 40, proto.MsgId.ARM]) + frame) == [
        proto.Frame(proto.MsgId.TELEMETRY, frame[3:-2])
    ]
    assert decoder.length_errors == 1


def test_encode_refuses_what_does_not_fit():
    with pytest.raises(ValueError, match="int16"):
        proto.encode(proto.SetThrust(proto.SetpointKind.RPM, (40000, 0)))
    with pytest.raises(ValueError, match="exceeds"):
        proto.encode_frame(1, bytes(proto.MAX_PAYLOAD + 1))
