"""Writing runs to MCAP: one channel per topic, json + jsonschema, schema name = message type.

Chunks are zstd-compressed and closed at ``chunk_size`` bytes or every ``flush_period`` seconds
of wall time, whichever comes first, so a crash loses at most the last second: every finished
chunk, with its message index, is already on disk and readable.
"""

from __future__ import annotations

import json
import struct
import time
from collections.abc import Callable, Iterable
from pathlib import Path
from typing import Any

from mcap.records import MessageIndex
from mcap.writer import CompressionType, Writer

from runtime.codec import Registry

PROFILE = ""

_MESSAGE = struct.Struct("<BQHIQQ")
"""A Message record's head: opcode 0x05, record length, channel, sequence, log and publish time."""

AddMessage = Callable[[int, int, bytes, int, int], None]

Record = tuple[str, "str | None", bytes, int, int, int]
"""A message for ``McapLog.write_many``: topic, type, data, log time, publish time, seq."""


class _MessageIndex(MessageIndex):
    """mcap's MessageIndex written in one ``struct`` call instead of two per message: the same
    bytes (opcode 0x07, length, channel, records length, then (log time, offset) pairs)."""

    def write(self, stream: Any) -> None:
        records = self.records
        size = 16 * len(records)
        flat = [value for pair in records for value in pair]
        stream.write(
            struct.pack(f"<BQHI{len(flat)}Q", 0x07, 6 + size, self.channel_id, size, *flat)
        )


def fast_add_message(writer: Writer) -> AddMessage:
    """``writer.add_message`` on its chunked path in one ``struct`` call per message instead of
    a record object and five: the same bytes (a test compares the files). Falls back to the
    public method when this mcap version keeps its state elsewhere."""
    try:
        stats = writer._Writer__statistics  # type: ignore[attr-defined]
        chunk = writer._Writer__chunk_builder  # type: ignore[attr-defined]
        chunk_size = writer._Writer__chunk_size  # type: ignore[attr-defined]
        finalize = writer._Writer__finalize_chunk  # type: ignore[attr-defined]
        counts = stats.channel_message_counts
        indices = chunk.message_indices
        chunk.record_writer._buffer.tell()
    except AttributeError:
        return writer.add_message
    pack = _MESSAGE.pack

    def add(channel: int, log_time: int, data: bytes, publish_time: int, sequence: int) -> None:
        if stats.message_count == 0 or log_time < stats.message_start_time:
            stats.message_start_time = log_time
        if log_time > stats.message_end_time:
            stats.message_end_time = log_time
        counts[channel] += 1
        stats.message_count += 1
        if chunk.num_messages == 0 or log_time < chunk.message_start_time:
            chunk.message_start_time = log_time
        if log_time > chunk.message_end_time:
            chunk.message_end_time = log_time
        index = indices.get(channel)
        if not index:
            index = indices[channel] = _MessageIndex(channel_id=channel, records=[])
        buffer = chunk.record_writer._buffer
        index.records.append((log_time, buffer.tell()))
        chunk.num_messages += 1
        buffer.write(pack(0x05, 22 + len(data), channel, sequence, log_time, publish_time))
        buffer.write(data)
        if buffer.tell() > chunk_size:
            finalize()

    return add


class McapLog:
    """An open MCAP file for one run. Not thread-safe: one writer thread owns it."""

    def __init__(
        self,
        path: Path,
        registry: Registry,
        vehicle: str,
        chunk_size: int = 262144,
        flush_period: float = 1.0,
    ) -> None:
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self.registry = registry
        self.vehicle = vehicle
        self._file = open(self.path, "wb")  # noqa: SIM115  (closed in finish)
        self._writer = Writer(self._file, chunk_size=chunk_size, compression=CompressionType.ZSTD)
        self._writer.start(profile=PROFILE, library="auv-hil")
        self._add_message = fast_add_message(self._writer)
        self._schemas: dict[str, int] = {}
        self._channels: dict[str, int] = {}
        self.flush_period = flush_period
        self._last_flush = time.monotonic()
        self.count = 0
        self.seq_gaps: dict[str, int] = {}
        self._last_seq: dict[str, int] = {}
        self.first_seq: dict[str, int] = {}
        self.finished = False

    def _channel(self, topic: str, type_name: str | None) -> int:
        channel = self._channels.get(topic)
        if channel is not None:
            return channel
        schema_id = 0
        if type_name is not None and type_name in self.registry.types:
            schema_id = self._schemas.get(type_name, 0)
            if not schema_id:
                kind = self.registry.types[type_name]
                schema_id = self._writer.register_schema(type_name, "jsonschema", kind.schema_text)
                self._schemas[type_name] = schema_id
        channel = self._writer.register_channel(
            topic=topic,
            message_encoding="json",
            schema_id=schema_id,
            metadata={"key": f"hil/{self.vehicle}/{topic}", "type": type_name or ""},
        )
        self._channels[topic] = channel
        return channel

    def write(
        self,
        topic: str,
        type_name: str | None,
        data: bytes,
        log_time: int,
        publish_time: int,
        seq: int,
    ) -> None:
        """Append one message; track seq gaps per publisher (one publisher per topic)."""
        self.write_many(((topic, type_name, data, log_time, publish_time, seq),))

    def write_many(self, messages: Iterable[Record]) -> None:
        """``write`` each of ``messages`` in order, in one call (a tick's worth in ``hil sim``);
        the flush period is looked at once, after them."""
        channels = self._channels
        add = self._add_message
        last_seq = self._last_seq
        n = 0
        for topic, type_name, data, log_time, publish_time, seq in messages:
            channel = channels.get(topic)
            if channel is None:
                channel = self._channel(topic, type_name)
            add(channel, log_time, data, publish_time, seq & 0xFFFFFFFF)
            n += 1
            last = last_seq.get(topic)
            if last is None:
                self.first_seq[topic] = last_seq[topic] = seq
            elif seq > last:
                if seq > last + 1:
                    self.seq_gaps[topic] = self.seq_gaps.get(topic, 0) + (seq - last - 1)
                last_seq[topic] = seq
        self.count += n
        self.maybe_flush()

    def maybe_flush(self) -> None:
        """Close the current chunk if the flush period has passed."""
        now = time.monotonic()
        if now - self._last_flush >= self.flush_period:
            self._writer.flush()
            self._last_flush = now

    def metadata(self, name: str, values: dict[str, Any]) -> None:
        """Write a metadata record; non-string values are stored as JSON text."""
        self._writer.add_metadata(
            name,
            {
                k: v if isinstance(v, str) else json.dumps(v, sort_keys=True)
                for k, v in values.items()
            },
        )

    def last_seqs(self) -> dict[str, int]:
        return dict(self._last_seq)

    def finish(self, extra: dict[str, Any] | None = None) -> None:
        """Write the gap counts and the summary, and close the file."""
        if self.finished:
            return
        self.metadata(
            "recording",
            {
                "messages": self.count,
                "seq_gaps": self.seq_gaps,
                "first_seq": self.first_seq,
                "last_seq": self._last_seq,
                **(extra or {}),
            },
        )
        self._writer.finish()
        self._file.close()
        self.finished = True
