"""Message types, JSON encoding and validating decoding.

Every message is a JSON object whose type is named by its schema file ``schemas/<type>.json``.
The runtime adds ``stamp`` {sec, nsec} and a per-publisher ``seq`` to what a node returns.
Decoding never raises on bad input: it returns a Reject that says why, so the caller can drop,
count and log it.

The hot path is msgspec: its JSON parser and a type generated from each schema at load time
(``schema.fast_type``) check a message in compiled code. Whatever it refuses goes through the
reference path (``json`` and ``schema.compile_schema``), which decides and names the reason, so
the rejection rules and their reasons are the reference's, whatever the fast path does. The
encoder checks only what is its own to refuse (NaN and inf, which msgspec would write as
``null``); the schema is the readers' to check, once.
"""

from __future__ import annotations

import json
import operator
import re
import struct
from collections.abc import Callable, Iterable
from dataclasses import dataclass
from functools import cached_property
from pathlib import Path
from typing import Any

import msgspec

from runtime.schema import Check, Invalid, SchemaError, compile_schema, fast_type

MAX_PAYLOAD = 256 * 1024
"""Largest payload accepted on the wire [bytes]; larger ones are rejected as ``oversize``."""

NS = 1_000_000_000


def builtin_schema_dir() -> Path:
    """The folder of the schemas shipped with auv-hil."""
    import schemas

    return Path(schemas.__file__).parent


def stamp_of(t_ns: int) -> dict[str, int]:
    """The ``stamp`` object for a time in integer nanoseconds."""
    return {"sec": t_ns // NS, "nsec": t_ns % NS}


def stamp_ns(message: dict) -> int:
    """Integer nanoseconds of a decoded message's ``stamp``."""
    stamp = message["stamp"]
    return stamp["sec"] * NS + stamp["nsec"]


@dataclass(frozen=True)
class Reject:
    """Why a payload was dropped: ``reason`` is one of malformed, oversize, schema, nonfinite,
    range, unknown-type; ``detail`` names the offending path."""

    reason: str
    detail: str


FOREIGN_PREFIXES = ("foxglove.",)
"""Types defined by others (Foxglove's well-known schemas) carry no ``stamp``/``seq`` fields:
their stamp and seq travel only in the transport attachment and the MCAP record."""


@dataclass(frozen=True)
class MessageType:
    """A named message type: its JSON Schema text and compiled check. ``envelope`` is True when
    the payload itself carries ``stamp`` and ``seq`` (every auv-hil type)."""

    name: str
    schema: dict
    schema_text: bytes
    check: Check
    envelope: bool = True

    @cached_property
    def fast(self) -> Any:
        """The msgspec type generated from ``schema`` (None: only the reference check runs);
        built on first use, so a process pays only for the types it handles."""
        return fast_type(self.schema, self.name)

    @cached_property
    def strict(self) -> Any:
        """``fast`` refusing also the keys the schema does not name (``fast_type``'s ``strict``)."""
        return fast_type(self.schema, self.name, strict=True)

    @cached_property
    def strict_check(self) -> Callable[[bytes], Any] | None:
        """``fast_check`` into ``strict``: what it accepts, it has parsed whole, so
        ``decode_checked`` cannot fail on it."""
        return msgspec.json.Decoder(self.strict).decode if self.strict is not None else None

    @cached_property
    def fast_check(self) -> Callable[[bytes], Any] | None:
        """Parses JSON bytes into ``fast`` (raising on the first mismatch): the one-pass check."""
        return msgspec.json.Decoder(self.fast).decode if self.fast is not None else None


def _reject_constant(text: str) -> float:
    raise ValueError(f"non-finite literal {text}")


_decoder = json.JSONDecoder(parse_constant=_reject_constant)


def _plain(value: Any) -> Any:
    """json.dumps hook: numpy scalars and arrays become plain numbers and lists."""
    tolist = getattr(value, "tolist", None)
    if tolist is not None:
        return tolist()
    raise TypeError(f"cannot encode {type(value).__name__}")


_fast_decode = msgspec.json.Decoder().decode
_to_builtins = msgspec.to_builtins
_convert = msgspec.convert
_fast_encode = msgspec.json.Encoder(enc_hook=_plain).encode
_FAST_ERRORS = (
    msgspec.DecodeError,
    msgspec.ValidationError,
    TypeError,
    ValueError,
    OverflowError,
    RecursionError,
)
CHECK_ERRORS = _FAST_ERRORS
"""What the fast checks (msgspec) raise on a payload they refuse."""


def encode_plain(message: dict) -> bytes:
    """JSON bytes of a message that ``Registry.checked`` returned (plain and valid)."""
    return _fast_encode(message)


def _envelope(payload: dict, t_ns: int, seq: int) -> dict:
    """``payload`` with ``stamp`` (of ``t_ns``) and ``seq`` first; where the payload had its
    own stamp or seq, ours win."""
    stamp = {"sec": t_ns // NS, "nsec": t_ns % NS}
    message = {"stamp": stamp, "seq": seq, **payload}
    if len(message) != len(payload) + 2:
        message["stamp"], message["seq"] = stamp, seq
    return message


def private_copy(message: dict) -> dict:
    """A deep copy of a plain message, for a reader that must not share another's view."""
    return msgspec.to_builtins(message)


class Registry:
    """All message types known to a run, loaded from schema folders."""

    def __init__(self, folders: Iterable[Path] = ()) -> None:
        self.types: dict[str, MessageType] = {}
        self._decoders: dict[str, Callable[[bytes], dict | Reject]] = {}
        self._checkers: dict[str, Callable[[dict, int, int], dict | None]] = {}
        self._validators: dict[str, Callable[[bytes], Reject | None]] = {}
        self._encoders: dict[str, Callable[[dict, int, int], bytes]] = {}
        for folder in [builtin_schema_dir(), *folders]:
            self.load_folder(Path(folder))

    def load_folder(self, folder: Path) -> None:
        """Load every ``*.json`` in ``folder``; the file stem is the type name."""
        if not folder.is_dir():
            raise FileNotFoundError(f"schema folder {folder} does not exist")
        for path in sorted(folder.glob("*.json")):
            text = path.read_bytes()
            schema = json.loads(text)
            self.add(path.stem, schema, text)

    def add(self, name: str, schema: dict, text: bytes | None = None) -> MessageType:
        """Register a type; schemas must carry ``stamp`` and ``seq`` properties."""
        try:
            check = compile_schema(schema, name)
        except SchemaError as error:
            raise SchemaError(f"schema {name}: {error}") from None
        props = schema.get("properties", {})
        envelope = "stamp" in props and "seq" in props
        if not envelope and not name.startswith(FOREIGN_PREFIXES):
            raise SchemaError(f"schema {name}: every message type needs 'stamp' and 'seq'")
        text = text or json.dumps(schema).encode()
        kind = MessageType(name, schema, text, check, envelope)
        self.types[name] = kind
        self._decoders.pop(name, None)
        self._checkers.pop(name, None)
        self._validators.pop(name, None)
        self._encoders.pop(name, None)
        return kind

    def get(self, name: str) -> MessageType:
        """The type called ``name``; KeyError names the known ones."""
        try:
            return self.types[name]
        except KeyError:
            raise KeyError(f"unknown message type {name!r} (known: {sorted(self.types)})") from None

    def checked(self, type_name: str, payload: dict, t_ns: int, seq: int) -> dict | None:
        """The message as a private tree of plain values that a reader would decode, when the
        fast check passes; None when it does not (``encode`` then decides what happens)."""
        return self.checker(type_name)(payload, t_ns, seq)

    def checker(self, type_name: str) -> Callable[[dict, int, int], dict | None]:
        """``checked`` for one type, with the type's lookups done once (built once per type):
        what a publisher holds per output, since it runs for every message."""
        check = self._checkers.get(type_name)
        if check is not None:
            return check
        kind = self.types[type_name]
        fast = kind.fast
        envelope = kind.envelope

        def check(payload: dict, t_ns: int, seq: int) -> dict | None:
            if fast is None:
                return None
            try:
                message = _envelope(payload, t_ns, seq) if envelope else payload
                message = _to_builtins(message, enc_hook=_plain)
                _convert(message, fast)
            except _FAST_ERRORS:
                return None
            return message

        self._checkers[type_name] = check
        return check

    def encode(self, type_name: str, payload: dict, t_ns: int, seq: int) -> bytes:
        """JSON bytes of ``payload`` with ``stamp`` and ``seq`` first (for types with an envelope);
        NaN/inf raise ValueError. A message that fails its schema is still encoded (the
        readers' decoders reject and count it)."""
        encode = self._encoders.get(type_name) or self.encoder(type_name)
        return encode(payload, t_ns, seq)

    def encoder(self, type_name: str) -> Callable[[dict, int, int], bytes]:
        """``encode`` bound to one type (built once per type): what a publisher calls per message.

        msgspec writes NaN and inf as ``null``, and no schema admits a null: bytes without one
        held neither and are final; the others (a null, or a string holding the word) take the
        reference encoder, which raises on NaN/inf."""
        encode = self._encoders.get(type_name)
        if encode is not None:
            return encode
        kind = self.types[type_name]
        envelope = kind.envelope

        def encode(payload: dict, t_ns: int, seq: int) -> bytes:
            message = _envelope(payload, t_ns, seq) if envelope else payload
            try:
                data = _fast_encode(message)
            except _FAST_ERRORS:
                pass
            else:
                if data.find(b"null") < 0:  # find: ``in`` first tries the needle as an int
                    return data
            return json.dumps(
                message, separators=(",", ":"), allow_nan=False, default=_plain
            ).encode()

        self._encoders[type_name] = encode
        return encode

    def decode(self, type_name: str, data: bytes) -> dict | Reject:
        """The validated message, or a Reject saying why not."""
        decode = self._decoders.get(type_name) or self.decoder(type_name)
        return decode(data)

    def decoder(self, type_name: str) -> Callable[[bytes], dict | Reject]:
        """``decode`` bound to one type (built once per type): what a reader calls per message."""
        decode = self._decoders.get(type_name)
        if decode is not None:
            return decode
        kind = self.types.get(type_name)
        fast_check = kind.fast_check if kind is not None else None
        reference = self._decode_reference

        def decode(data: bytes) -> dict | Reject:
            if len(data) > MAX_PAYLOAD:
                return Reject("oversize", f"{len(data)} bytes > {MAX_PAYLOAD}")
            if kind is None:
                return Reject("unknown-type", type_name)
            if fast_check is not None:
                try:
                    fast_check(data)
                    return _fast_decode(data)
                except _FAST_ERRORS:
                    pass
            return reference(kind, data)

        if kind is not None:
            self._decoders[type_name] = decode
        return decode

    def validator(self, type_name: str) -> Callable[[bytes], Reject | None]:
        """``decode``'s verdict without the message (built once per type): None for a payload
        that ``decode`` accepts, else its Reject. What a checker of recorded files calls."""
        check = self._validators.get(type_name)
        if check is not None:
            return check
        kind = self.types.get(type_name)
        fast_check = kind.fast_check if kind is not None else None
        decode = self.decoder(type_name)

        def check(data: bytes) -> Reject | None:
            if fast_check is not None and len(data) <= MAX_PAYLOAD:
                try:
                    fast_check(data)
                    return None
                except _FAST_ERRORS:
                    pass
            result = decode(data)
            return result if isinstance(result, Reject) else None

        if kind is not None:
            self._validators[type_name] = check
        return check

    def header_checker(self, type_name: str) -> Callable[[bytes], tuple | dict | Reject] | None:
        """For a reader that keeps checked bytes and decodes only what it reads
        (``decode_checked``): ``decode``'s verdict on a payload, without building it when the
        strict check passes: (stamp [ns], seq) then, else what ``decode`` returns (the message
        or the Reject). None when the type's check cannot give the stamp and seq."""
        parts = self.header_parts(type_name)
        if parts is None:
            return None
        strict_check, header = parts
        decode = self.decoder(type_name)

        def check(data: bytes) -> tuple | dict | Reject:
            if len(data) <= MAX_PAYLOAD:
                try:
                    sec, nsec, seq = header(strict_check(data))
                    return sec * NS + nsec, seq
                except _FAST_ERRORS:
                    pass
            return decode(data)

        return check

    def header_parts(
        self, type_name: str
    ) -> tuple[Callable[[bytes], Any], Callable[[Any], tuple[int, int, int]]] | None:
        """(strict check, header getter): ``header_checker``'s fast path as two C calls, for a
        reader that runs it in line (``Binding.receiver``): ``header(strict_check(data))`` is
        (stamp.sec, stamp.nsec, seq) of a payload of at most ``MAX_PAYLOAD`` bytes that passes,
        and raises one of ``CHECK_ERRORS`` otherwise (then ``decode`` has the verdict). None when
        ``header_checker`` is None."""
        kind = self.types.get(type_name)
        if kind is None or kind.strict_check is None:
            return None
        header = _header_getter(kind.strict)
        if header is None:
            return None
        return kind.strict_check, header

    def _decode_reference(self, kind: MessageType, data: bytes) -> dict | Reject:
        """The reference decoder: what it accepts is valid, what it rejects it names."""
        try:
            value = _decoder.decode(data.decode("utf-8"))
        except (UnicodeDecodeError, ValueError, RecursionError) as error:
            text = str(error)
            reason = "nonfinite" if "non-finite" in text else "malformed"
            return Reject(reason, text[:80])
        try:
            kind.check(value, "")
        except Invalid as error:
            return Reject(error.reason, str(error))
        except RecursionError:
            return Reject("malformed", "nesting too deep")
        return value


decode_checked: Callable[[bytes], dict] = _fast_decode
"""The plain message of bytes a ``header_checker`` accepted as (stamp, seq): what ``decode``
would have returned for them."""


def _required_field(struct: Any, field: str) -> msgspec.structs.FieldInfo | None:
    """The required field of msgspec Struct type ``struct`` named ``field`` in JSON, if any."""
    if not (isinstance(struct, type) and issubclass(struct, msgspec.Struct)):
        return None
    for info in msgspec.structs.fields(struct):
        if info.encode_name == field and info.required:
            return info
    return None


def _is_int(hint: Any) -> bool:
    """Whether a field type is ``int`` or ``Annotated[int, ...]``."""
    return getattr(hint, "__origin__", hint) is int


def _header_getter(fast: Any) -> Callable[[Any], tuple[int, int, int]] | None:
    """A getter of (stamp.sec, stamp.nsec, seq) from a checked ``fast`` Struct, or None unless
    all three are required integers there (then every checked message holds them)."""
    stamp, seq = _required_field(fast, "stamp"), _required_field(fast, "seq")
    if stamp is None or seq is None or not _is_int(seq.type):
        return None
    sec, nsec = _required_field(stamp.type, "sec"), _required_field(stamp.type, "nsec")
    if sec is None or nsec is None or not (_is_int(sec.type) and _is_int(nsec.type)):
        return None
    return operator.attrgetter(f"{stamp.name}.{sec.name}", f"{stamp.name}.{nsec.name}", seq.name)


_HEADER = re.compile(rb'^\{"stamp":\{"sec":(\d+),"nsec":(\d+)\},"seq":(\d+)[,}]')


ATTACHMENT = struct.Struct("<QQQ")
"""The transport attachment of every message: stamp [ns], seq and origin [ns], three unsigned
64-bit little-endian integers (24 bytes), packed and read in one C call each."""

attachment: Callable[[int, int, int], bytes] = ATTACHMENT.pack
"""``attachment(stamp_ns, seq, origin_ns)``: the attachment bytes of one message."""

unpack_attachment: Callable[[bytes], tuple[int, int, int]] = ATTACHMENT.unpack
"""(stamp [ns], seq, origin [ns]) of attachment bytes of exactly ``ATTACHMENT_SIZE`` bytes."""

ATTACHMENT_SIZE = ATTACHMENT.size


def parse_attachment(data: bytes | None) -> tuple[int, int, int] | None:
    """(stamp [ns], seq, origin [ns]) from an attachment, or None when absent or malformed."""
    if data is None or len(data) != ATTACHMENT_SIZE:
        return None
    return unpack_attachment(data)


def peek_header(data: bytes) -> tuple[int, int] | None:
    """(stamp [ns], seq) of an encoded message without decoding it all, or None if absent.

    Fast path for the recorder: the encoder always writes ``stamp`` and ``seq`` first; other
    spellings fall back to a full parse.
    """
    match = _HEADER.match(data)
    if match:
        return int(match.group(1)) * NS + int(match.group(2)), int(match.group(3))
    try:
        value = _decoder.decode(data.decode("utf-8"))
        stamp = value["stamp"]
        seq = value["seq"]
        if not (
            isinstance(seq, int)
            and isinstance(stamp["sec"], int)
            and isinstance(stamp["nsec"], int)
        ):
            return None
        return stamp["sec"] * NS + stamp["nsec"], seq
    except (ValueError, KeyError, TypeError, UnicodeDecodeError, RecursionError):
        return None
