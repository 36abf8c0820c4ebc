"""Writing runs to MCAP: one channel per topic, json + jsonschema, schema name = message type;
and reading their messages back fast (``read_messages``).

Chunks are zstd-compressed and closed at ``chunk_size`` bytes or every ``flush_period`` seconds
of wall time, whichever comes first, so a crash loses at most the last second: every finished
chunk, with its message index, is already on disk and readable.

A write that fails (no space, an I/O error, a read-only file system, the file deleted) stops the
writing, not the run: ``McapLog`` raises the error once, drops what comes after, and ``finish``
closes the file as far as the disk allows: the half-written chunk is cut off, then the summary
and indexes of what was written go in; where even that fails, the file ends after its last
complete record (a clean cut that ``hil recover`` reads to the end).
"""

from __future__ import annotations

import contextlib
import errno as errno_codes
import json
import os
import select
import signal
import struct
import subprocess
import sys
import threading
import time
from array import array
from collections.abc import Callable, Collection, Iterable, Iterator
from dataclasses import asdict, dataclass
from io import BytesIO
from pathlib import Path
from typing import Any, NamedTuple

from mcap.data_stream import ReadDataStream, RecordBuilder
from mcap.exceptions import EndOfFile, InvalidMagic
from mcap.opcode import Opcode
from mcap.records import Channel, Chunk, ChunkIndex, MessageIndex, Metadata, Schema
from mcap.stream_reader import get_chunk_data_stream
from mcap.writer import MCAP0_MAGIC, CompressionType, Writer

from runtime.codec import Registry

PROFILE = ""

_MESSAGE = struct.Struct("<BQHIQQ")
"""A Message record's head: opcode 0x05, record length, channel, sequence, log and publish time."""

_RECORD = struct.Struct("<BQ")
"""Any record's head: opcode and length."""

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


class _PackedChunkIndex(NamedTuple):
    """One chunk's index as the bytes of its ChunkIndex record (what mcap's summary writes)."""

    message_end_time: int
    record: bytes

    def write(self, stream: RecordBuilder) -> None:
        stream.write(self.record)


class _PackedChunkIndexes:
    """mcap's list of chunk indexes, kept as their records' bytes end to end: about 400 bytes a
    chunk for a stack's thirty channels, where mcap's object with its dict of offsets takes
    about 2.5 kB, and a long run keeps one for every chunk (one a second) until the summary."""

    def __init__(self) -> None:
        self._records = bytearray()
        self._starts = array("Q")
        self._end_times = array("Q")

    def append(self, index: ChunkIndex) -> None:
        builder = RecordBuilder()
        index.write(builder)
        self._starts.append(len(self._records))
        self._records += builder.end()
        self._end_times.append(index.message_end_time)

    def __len__(self) -> int:
        return len(self._starts)

    def __iter__(self) -> Iterator[_PackedChunkIndex]:
        ends = [*self._starts[1:], len(self._records)][: len(self)]
        for start, end, end_time in zip(self._starts, ends, self._end_times, strict=True):
            yield _PackedChunkIndex(end_time, bytes(self._records[start:end]))


def pack_chunk_indexes(writer: Writer) -> None:
    """Have ``writer`` keep its chunk indexes packed (``_PackedChunkIndexes``): the same
    summary bytes (a test compares the files), a sixth of the memory. Nothing changes where
    this mcap version keeps them elsewhere."""
    if getattr(writer, "_Writer__chunk_indices", None) == []:
        writer._Writer__chunk_indices = _PackedChunkIndexes()  # type: ignore[attr-defined]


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


class Recorded(NamedTuple):
    """One message read back from an MCAP file (``read_messages``)."""

    topic: str
    sequence: int
    log_time: int
    publish_time: int
    data: bytes
    type: str = ""
    """The message type the recorder named on the channel ("" when it named none)."""


def read_messages(path: Path, topics: Collection[str] | None = None) -> Iterator[Recorded]:
    """The messages of ``topics`` (every topic when None) in file order, over every file of a
    split run when ``path`` is a folder or a glob (``run_files``).

    What mcap's reader gives with ``log_time_order=False``, several times faster (``scan``). A
    file cut short yields what it holds, then raises (``EndOfFile``, a ``McapError``; a record
    that does not parse, ``ValueError``)."""
    for one in run_files(path):
        yield from _read_file(one, topics)


def _read_file(path: Path, topics: Collection[str] | None) -> Iterator[Recorded]:
    """``read_messages`` of one file."""
    want = None if topics is None else set(topics)
    channels: dict[int, tuple[str, str]] = {}
    """Channel id -> (topic, type) of a wanted channel."""
    unwanted: set[int] = set()
    """The other channels: ``scan`` passes their messages over."""
    for record in scan(path, unwanted):
        if record.__class__ is Scanned:
            channel_id, sequence, log_time, publish_time, data = record
            topic, type_name = channels[channel_id]
            yield Recorded(topic, sequence, log_time, publish_time, data, type_name)
        elif isinstance(record, Channel):
            if want is None or record.topic in want:
                channels[record.id] = (record.topic, record.metadata.get("type", ""))
            else:
                unwanted.add(record.id)


class Scanned(NamedTuple):
    """A Message record as ``scan`` gives it: its channel id, not its topic."""

    channel_id: int
    sequence: int
    log_time: int
    publish_time: int
    data: bytes


def scan(
    path: Path, skip: Collection[int] = frozenset()
) -> Iterator[Scanned | Channel | Schema | Metadata]:
    """The schemas, channels, messages and metadata of one MCAP file in file order, chunks
    opened in place: mcap's record classes read the schemas, channels, chunks and metadata and
    chunks are decompressed as mcap does, but a chunk's messages are split with one ``struct``
    call each and the indexes and summary are skipped, not parsed. Several times faster than
    mcap's ``StreamReader``; a file cut short yields what it holds, then raises (``EndOfFile``,
    a ``McapError``; a record that does not parse, ``ValueError``). The messages of the
    channels in ``skip`` are passed over (a set the caller may add to as channels come, since
    a channel comes before its messages)."""
    with open(path, "rb") as stream:
        if stream.read(len(MCAP0_MAGIC)) != MCAP0_MAGIC:
            raise InvalidMagic(0)
        try:
            while True:
                head = stream.read(_RECORD.size)
                if len(head) < _RECORD.size:
                    raise EndOfFile()
                opcode, length = _RECORD.unpack(head)
                if opcode == Opcode.FOOTER:  # a file whose end is cut off is cut short
                    if len(stream.read(length + len(MCAP0_MAGIC))) < length + len(MCAP0_MAGIC):
                        raise EndOfFile()
                    return
                if opcode not in _SCANNED:
                    stream.seek(length, os.SEEK_CUR)
                    continue
                body = stream.read(length)
                if len(body) < length:
                    raise EndOfFile()
                if opcode == Opcode.CHUNK:
                    chunk = Chunk.read(ReadDataStream(BytesIO(body)))
                    yield from _chunk_records(
                        get_chunk_data_stream(chunk)[0].read(chunk.uncompressed_size), skip
                    )
                elif opcode == Opcode.MESSAGE:
                    fields = _MESSAGE_FIELDS.unpack_from(body)
                    if fields[0] not in skip:
                        yield Scanned(*fields, body[22:])
                else:
                    yield _PARSED[opcode].read(ReadDataStream(BytesIO(body)))
        except struct.error as error:
            raise ValueError(f"{path}: a record does not parse (cut short?): {error}") from None


_PARSED: dict[int, Any] = {
    Opcode.SCHEMA: Schema,
    Opcode.CHANNEL: Channel,
    Opcode.METADATA: Metadata,
}
"""The records ``scan`` gives as mcap's record objects."""

_SCANNED = {Opcode.CHUNK, Opcode.MESSAGE, *_PARSED}
"""The records ``scan`` reads; it skips the others (indexes, statistics, summary...)."""

_MESSAGE_FIELDS = struct.Struct("<HIQQ")
"""A Message record's fields before its data: channel, sequence, log and publish time."""


def _chunk_records(data: bytes, skip: Collection[int]) -> Iterator[Scanned | Channel | Schema]:
    """The records of one chunk's decompressed data (``scan``)."""
    head, record_head = _MESSAGE.unpack_from, _RECORD.unpack_from
    pos, end = 0, len(data)
    while pos < end:
        opcode, length = record_head(data, pos)
        if opcode == Opcode.MESSAGE:
            _, _, channel_id, sequence, log_time, publish_time = head(data, pos)
            if channel_id not in skip:
                payload = data[pos + 31 : pos + 9 + length]
                yield Scanned(channel_id, sequence, log_time, publish_time, payload)
        elif opcode in _PARSED:
            body = ReadDataStream(BytesIO(data[pos + 9 : pos + 9 + length]))
            yield _PARSED[opcode].read(body)
        pos += 9 + length
    if pos != end:
        raise struct.error(f"the last record runs {pos - end} bytes past the chunk")


class RunLog:
    """What the executors write a run through: ``McapLog`` in this process, ``WriterProcess``
    in a child. Both track seq gaps per publisher (one publisher per topic)."""

    _last_seq: dict[str, int]
    busy_s: float | None = None
    """Wall time this process spent writing and finishing the file [s], where it is measured
    (``McapLog``); None where the writing is elsewhere."""

    def write_many(self, messages: Iterable[Record]) -> None:
        raise NotImplementedError

    def write(
        self,
        topic: str,
        type_name: str | None,
        data: bytes,
        log_time: int,
        publish_time: int,
        seq: int,
    ) -> None:
        """Append one message."""
        self.write_many(((topic, type_name, data, log_time, publish_time, seq),))

    def last_seqs(self) -> dict[str, int]:
        """Last seq written per topic."""
        return dict(self._last_seq)


@dataclass
class WriteFailure:
    """Why writing a run file stopped, when, and what the file kept."""

    reason: str
    """What went wrong, in a few words: ``no space left on device``, ``the file was deleted``."""
    errno: int | None
    log_time: int
    """Log time of the last message handed over before the failure [ns]."""
    kept: int = 0
    """Messages in the file (the half-written chunk's are not)."""
    lost: int = 0
    """Messages handed over that are not in the file (the cut chunk's, and every later one)."""
    closed: bool = False
    """The file got its summary and indexes after the failure (else it ends in a clean cut)."""
    kept_until: int = 0
    """Log time of the last message the file kept [ns] (0: none, or not known)."""

    def as_dict(self) -> dict[str, Any]:
        return asdict(self)


def failure_reason(error: OSError) -> str:
    """An ``OSError`` in a few lower-case words (``no space left on device``)."""
    if error.errno is not None:
        return os.strerror(error.errno).lower()
    return str(error) or type(error).__name__


class _Disk:
    """The file under mcap's writer: every ``write`` goes to the disk whole or raises (no short
    writes lost), and it notes where the last complete write ended (``good``), where it began
    and with which record, and since when a write is under way (``busy_since``, for a stall)."""

    def __init__(self, path: Path) -> None:
        self.fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o644)
        self.pos = 0
        self.good = 0
        self.last_start = 0
        self.last_opcode = -1
        self.busy_since: float | None = None

    def write(self, data: bytes) -> int:
        view = memoryview(data)
        start = self.pos
        self.busy_since = time.monotonic()
        try:
            while view:
                view = view[os.write(self.fd, view) :]
                self.pos = start + len(data) - len(view)
        finally:
            self.busy_since = None
        self.last_start, self.good = start, self.pos
        self.last_opcode = data[0] if data else -1
        return len(data)

    def tell(self) -> int:
        return self.pos

    def flush(self) -> None:
        pass

    def cut(self, offset: int) -> bool:
        """Shorten the file to ``offset`` and write on from there; False where the disk refuses
        (a read-only file system: nothing past ``good`` reached it then)."""
        try:
            os.ftruncate(self.fd, offset)
            os.lseek(self.fd, offset, os.SEEK_SET)
        except OSError:
            return False
        self.pos = self.good = self.last_start = offset
        return True

    def gone(self) -> bool:
        """The file has no name any more (deleted, or its folder removed)."""
        try:
            return os.fstat(self.fd).st_nlink == 0
        except OSError:
            return True

    def close(self) -> None:
        with contextlib.suppress(OSError):
            os.close(self.fd)


RESERVE_BYTES = 262144
"""Room held beside a run file (``.<name>.reserve``) and given back when a write fails, so that
a full disk still takes the summary and indexes of what was written [bytes]."""


def _reserve(path: Path) -> Path | None:
    """Hold ``RESERVE_BYTES`` of the disk in a hidden file beside ``path``; None where the disk
    has not that much room, or does not allocate ahead."""
    spare = path.with_name(f".{path.name}.reserve")
    try:
        fd = os.open(spare, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600)
    except OSError:
        return None
    try:
        os.posix_fallocate(fd, 0, RESERVE_BYTES)
    except OSError:
        with contextlib.suppress(OSError):
            spare.unlink()
        return None
    finally:
        os.close(fd)
    return spare


class McapLog(RunLog):
    """An open MCAP file for one run. Not thread-safe: one writer thread owns it.

    A failed write raises once (``failure`` then says why and when); later writes are dropped
    and counted, and ``finish`` closes the file as far as the disk allows."""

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
        self._file = _Disk(self.path)
        self._spare = _reserve(self.path)
        self._writer = Writer(self._file, chunk_size=chunk_size, compression=CompressionType.ZSTD)
        self._writer.start(profile=PROFILE, library="auv-hil")
        self._add_message = fast_add_message(self._writer)
        pack_chunk_indexes(self._writer)
        self._schemas: dict[str, int] = {}
        self._channels: dict[str, int] = {}
        self.flush_period = flush_period
        self._last_flush = time.monotonic()
        self.count = 0
        self.seq_gaps: dict[str, int] = {}
        self._last_seq: dict[str, int] = {}
        self.first_seq: dict[str, int] = {}
        self.finished = False
        self.failure: WriteFailure | None = None
        self.busy_s = 0.0
        """Wall time spent writing and finishing the file [s]."""
        self._last_log_time = 0
        self._cut = True
        """The file could be cut back after the failure (not on a read-only file system)."""

    def written(self) -> int:
        """Bytes of the file so far, the chunk being built included."""
        chunk = getattr(self._writer, "_Writer__chunk_builder", None)
        building = getattr(getattr(chunk, "record_writer", None), "_buffer", None)
        return self._file.pos + (building.tell() if building is not None else 0)

    def busy_since(self) -> float | None:
        """Monotonic time a write under way began (None: none is)."""
        return self._file.busy_since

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

    def write_many(self, messages: Iterable[Record]) -> None:
        """``write`` each of ``messages`` in order, in one call (a tick's worth in ``hil sim``);
        the flush period is looked at once, after them. After a failed write each message is
        only counted as lost. The wall time it takes adds to ``busy_s``."""
        start = time.perf_counter()
        try:
            self._write_many(messages)
        finally:
            self.busy_s += time.perf_counter() - start

    def _write_many(self, messages: Iterable[Record]) -> None:
        if self.failure is not None:
            self._drop(messages)
            return
        channels = self._channels
        add = self._add_message
        last_seq = self._last_seq
        n = 0
        log_time = self._last_log_time
        try:
            for topic, type_name, data, log_time, publish_time, seq in messages:
                channel = channels.get(topic)
                if channel is None:
                    channel = self._channel(topic, type_name)
                n += 1
                add(channel, log_time, data, publish_time, seq & 0xFFFFFFFF)
                last = last_seq.get(topic)
                if last is None:
                    self.first_seq[topic] = last_seq[topic] = seq
                elif seq > last:
                    if seq > last + 1:
                        self.seq_gaps[topic] = self.seq_gaps.get(topic, 0) + (seq - last - 1)
                    last_seq[topic] = seq
        except OSError as error:
            self.count += n
            self._last_log_time = log_time
            self._fail(failure_reason(error), error.errno)
            raise
        self.count += n
        self._last_log_time = log_time
        self.maybe_flush()

    def _drop(self, messages: Iterable[Record]) -> None:
        """Count messages that come after a failure (and keep their seqs: they did arrive)."""
        assert self.failure is not None
        for topic, _, _, _, _, seq in messages:
            self.failure.lost += 1
            if seq > self._last_seq.get(topic, -1):
                self._last_seq[topic] = seq

    def maybe_flush(self) -> None:
        """Close the current chunk if the flush period has passed (and see that the file still
        has a name: a deleted file or folder takes every later write with it)."""
        now = time.monotonic()
        if self.failure is None and now - self._last_flush >= self.flush_period:
            self._last_flush = now
            if self._file.gone():
                folder = self.path.parent.is_dir()
                reason = "the file was deleted" if folder else "its folder was removed"
                self._fail(reason, errno_codes.ENOENT)
                raise FileNotFoundError(errno_codes.ENOENT, reason, str(self.path))
            try:
                self._writer.flush()
            except OSError as error:
                self._fail(failure_reason(error), error.errno)
                raise

    def _unwritten(self) -> int:
        """Messages in the chunk being built (not on disk yet)."""
        chunk = getattr(self._writer, "_Writer__chunk_builder", None)
        return int(getattr(chunk, "num_messages", 0))

    def _fail(self, reason: str, errno: int | None) -> None:
        """Stop writing: cut the half-written chunk off, forget it, and note what was kept."""
        lost = self._unwritten()
        self.failure = WriteFailure(reason, errno, self._last_log_time, self.count - lost, lost)
        disk = self._file
        if disk.last_opcode == Opcode.CHUNK and lost:  # its chunk is in, its index is not
            disk.good = disk.last_start
        self._cut = disk.cut(disk.good)
        self._forget_chunk()
        self._release()
        stats = getattr(self._writer, "_Writer__statistics", None)
        self.failure.kept_until = int(getattr(stats, "message_end_time", 0))

    def _forget_chunk(self) -> None:
        """Drop the chunk being built from mcap's writer, and its messages from the statistics,
        so that the summary written after a failure describes exactly what is in the file."""
        writer = self._writer
        chunk = getattr(writer, "_Writer__chunk_builder", None)
        stats = getattr(writer, "_Writer__statistics", None)
        indices = getattr(writer, "_Writer__chunk_indices", None)
        builder = getattr(writer, "_Writer__record_builder", None)
        if chunk is None or stats is None or indices is None:
            return
        for channel, index in chunk.message_indices.items():
            stats.channel_message_counts[channel] -= len(index.records)
            stats.message_count -= len(index.records)
        stats.chunk_count = len(indices)
        stats.message_end_time = max((c.message_end_time for c in indices), default=0)
        chunk.reset()
        if builder is not None:
            builder.end()  # records that never reached the disk

    def metadata(self, name: str, values: dict[str, Any]) -> None:
        """Write a metadata record; non-string values are stored as JSON text."""
        self._writer.add_metadata(
            name,
            {
                k: v if isinstance(v, str) else json.dumps(v, sort_keys=True)
                for k, v in values.items()
            },
        )

    def finish(self, extra: dict[str, Any] | None = None) -> None:
        """Write the gap counts and the summary, and close the file. After a failure: as far as
        the disk allows (``failure.closed`` says whether the summary went in); a failure here
        is raised after that. The wall time it takes adds to ``busy_s``."""
        if self.finished:
            return
        start = time.perf_counter()
        try:
            self._finish(extra)
        finally:
            self.busy_s += time.perf_counter() - start

    def _finish(self, extra: dict[str, Any] | None) -> None:
        self.finished = True
        record = {
            "messages": self.count,
            "seq_gaps": self.seq_gaps,
            "first_seq": self.first_seq,
            "last_seq": self._last_seq,
            **(extra or {}),
        }
        raised: OSError | None = None
        try:
            if self.failure is None:
                try:
                    self._close(record)
                    return
                except OSError as error:
                    self._fail(failure_reason(error), error.errno)
                    raised = error
            failure = self.failure
            assert failure is not None
            # as the file will say once this goes in (if it does not, nothing says otherwise)
            record.update(messages=failure.kept, failure={**failure.as_dict(), "closed": True})
            if self._cut and not self._file.gone():
                try:
                    self._close(record)
                    failure.closed = True
                except OSError:
                    pass
        finally:
            self._file.close()
            self._release()
        if raised is not None:
            raise raised

    def _release(self) -> None:
        """Give the reserve back to the disk."""
        if self._spare is not None:
            with contextlib.suppress(OSError):
                self._spare.unlink()
            self._spare = None

    def _close(self, record: dict[str, Any]) -> None:
        """The last chunk, the ``recording`` metadata and the summary; a failed write after the
        chunk cuts the file back to the chunk's end, and mcap's writer forgets the metadata."""
        writer = self._writer
        writer.flush()  # the last chunk: a failure here loses it as any other
        mark = self._file.good
        indexes = getattr(writer, "_Writer__metadata_indexes", [])
        stats = getattr(writer, "_Writer__statistics", None)
        held = len(indexes), getattr(stats, "metadata_count", 0)
        try:
            self.metadata("recording", record)
            writer.finish()
        except OSError:
            self._cut = self._file.cut(mark)
            del indexes[held[0] :]
            if stats is not None:
                stats.metadata_count = held[1]
            raise


def part_path(path: Path, index: int) -> Path:
    """The ``index``-th file of a run split from ``path``: ``run.mcap`` -> ``run-003.mcap``."""
    path = Path(path)
    return path.with_name(f"{path.stem}-{index:03d}{path.suffix or '.mcap'}")


def run_files(path: Path | str) -> list[Path]:
    """The files of one run: ``path`` itself, every ``*.mcap`` of a folder (recovered copies and
    hidden files left out), or what a glob matches; in name order, which is recording order."""
    text = str(path)
    if any(c in text for c in "*?["):
        import glob

        found = sorted(Path(p) for p in glob.glob(text) if Path(p).is_file())
    elif Path(text).is_dir():
        found = sorted(
            p
            for p in Path(text).glob("*.mcap")
            if not p.name.startswith(".") and not p.name.endswith(".recovered.mcap")
        )
    else:
        return [Path(text)]
    if not found:
        from runtime.errors import UnreadableRun

        raise UnreadableRun(f"{text}: no MCAP files there")
    return found


class SplitLog(RunLog):
    """A run written as a set of files (``part_path``): the next one is opened when the current
    one reaches ``size`` bytes or ``duration`` of log time, between two messages, so that no
    message is lost or written twice across a cut. Each file is a complete MCAP file of its
    own: the run's metadata records, its own schemas and channels, a ``recording`` record with
    its part number and counts."""

    def __init__(
        self,
        path: Path,
        registry: Registry,
        vehicle: str,
        chunk_size: int = 262144,
        flush_period: float = 1.0,
        size: int | None = None,
        duration: float | None = None,
    ) -> None:
        self.path = Path(path)
        self.args = (registry, vehicle, chunk_size, flush_period)
        self.size = size
        self.duration_ns = round(duration * 1e9) if duration else None
        self.paths: list[Path] = []
        self._meta: list[tuple[str, dict[str, Any]]] = []
        self._before = 0
        """Messages in the files closed so far."""
        self.count = 0
        self.seq_gaps: dict[str, int] = {}
        self.first_seq: dict[str, int] = {}
        self._last_seq: dict[str, int] = {}
        self.finished = False
        self._start = 0
        """Log time of the current file's first message [ns]."""
        self._part: McapLog = self._open()

    def _open(self) -> McapLog:
        path = part_path(self.path, len(self.paths))
        self.paths.append(path)
        part = McapLog(path, *self.args)
        for name, values in self._meta:
            part.metadata(name, values)
        return part

    @property
    def failure(self) -> WriteFailure | None:
        failure = self._part.failure
        if failure is None:
            return None
        return WriteFailure(**{**failure.as_dict(), "kept": self._before + failure.kept})

    def busy_since(self) -> float | None:
        return self._part.busy_since()

    def write_many(self, messages: Iterable[Record]) -> None:
        """Each message to the current file, the next file opened before a message that would
        take the current one past its size or duration."""
        last_seq = self._last_seq
        for message in messages:
            topic, _, _, log_time, _, seq = message
            part = self._part
            if part.failure is None and part.count:
                full = self.size is not None and part.written() >= self.size
                late = self.duration_ns is not None and log_time - self._start >= self.duration_ns
                if full or late:
                    self._next()
            if not self._part.count:
                self._start = log_time
            self._part.write_many((message,))
            if self._part.failure is None:
                self.count += 1
            last = last_seq.get(topic)
            if last is None:
                self.first_seq[topic] = last_seq[topic] = seq
            elif seq > last:
                if seq > last + 1:
                    self.seq_gaps[topic] = self.seq_gaps.get(topic, 0) + (seq - last - 1)
                last_seq[topic] = seq

    def _next(self) -> None:
        part = self._part
        part.finish({"part": len(self.paths) - 1})
        self._before += part.count
        self._part = self._open()

    def maybe_flush(self) -> None:
        self._part.maybe_flush()

    def metadata(self, name: str, values: dict[str, Any]) -> None:
        """A metadata record in the current file and in every later one."""
        self._meta.append((name, values))
        self._part.metadata(name, values)

    def finish(self, extra: dict[str, Any] | None = None) -> None:
        """Close the last file; its ``recording`` record also holds the whole set's counts."""
        if self.finished:
            return
        self.finished = True
        failure = self._part.failure
        if failure is not None:
            self.count = self._before + failure.kept
        whole = {"files": [p.name for p in self.paths], "messages": self.count}
        self._part.finish({**(extra or {}), "part": len(self.paths) - 1, "set": whole})
        if self._part.failure is not None:
            self.count = self._before + self._part.failure.kept


def open_log(
    path: Path, registry: Registry, vehicle: str, record: dict[str, Any]
) -> McapLog | SplitLog:
    """The run log the ``record`` section asks for: one file, or a split set of them."""
    split = record.get("split") or {}
    args = (path, registry, vehicle, record["chunk_size"], record["flush_period"])
    if not split:
        return McapLog(*args)
    from runtime.config import parse_size

    size = parse_size(split["size"]) if "size" in split else None
    return SplitLog(*args, size=size, duration=split.get("duration"))


class WriterProcess(RunLog):
    """``McapLog``'s writing calls, run by a child process on the other core: ``hil sim``
    hands each batch to it over a pipe (msgpack frames, one per ``batch`` messages or quarter
    second, or quarter ``flush_period`` if shorter) and goes on stepping. The child finishes
    the file when told to or when the pipe closes (this process raised or was killed), so a
    crash still leaves a readable run; a write error in the child is raised here at the next
    hand-over or at ``finish``. The child is ``python -m runtime.mcap_log``: a fresh
    interpreter, nothing inherited."""

    def __init__(
        self,
        path: Path,
        schema_dirs: Iterable[Path],
        vehicle: str,
        chunk_size: int = 262144,
        flush_period: float = 1.0,
        batch: int = 128,
    ) -> None:
        import msgspec

        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._encode = msgspec.msgpack.Encoder().encode
        self._decode = msgspec.msgpack.Decoder().decode
        argv = [sys.executable, "-m", "runtime.mcap_log", str(self.path), vehicle]
        argv += [str(chunk_size), repr(flush_period), *(str(d) for d in schema_dirs)]
        here = str(Path(__file__).resolve().parents[1])  # where this runtime package lives
        env = {
            **os.environ,
            "PYTHONPATH": os.pathsep.join(filter(None, [here, os.environ.get("PYTHONPATH")])),
        }
        self._child = subprocess.Popen(  # a session of its own: Ctrl-C is for this process
            argv, stdin=subprocess.PIPE, stdout=subprocess.PIPE, start_new_session=True, env=env
        )
        self._to_child = self._child.stdin.fileno()  # type: ignore[union-attr]
        _widen(self._to_child)
        self._from_child = self._child.stdout  # type: ignore[union-attr]
        self.finished = False
        try:
            self._receive()  # the child's hello: the file is open (or why it is not)
        except OSError:
            self._child.kill()
            self._child.wait()
            self._from_child.close()
            self._child.stdin.close()  # type: ignore[union-attr]
            raise
        self._pending: list[Record] = []
        self._batch = batch
        self._wall_period = min(0.25, flush_period / 4)
        self._last_send = time.monotonic()
        self.count = 0
        self.seq_gaps: dict[str, int] = {}
        self.first_seq: dict[str, int] = {}
        self._last_seq: dict[str, int] = {}

    def write_many(self, messages: Iterable[Record]) -> None:
        """Queue ``messages`` in order; hand the queue over when it is full or old enough."""
        pending = self._pending
        pending.extend(messages)
        if len(pending) >= self._batch or time.monotonic() - self._last_send >= self._wall_period:
            self._flush_pending()

    def metadata(self, name: str, values: dict[str, Any]) -> None:
        """Write a metadata record after the messages queued so far."""
        self._flush_pending()
        with _interrupts_held():
            self._send(("m", name, values))

    def finish(self, extra: dict[str, Any] | None = None) -> None:
        """Hand over what is queued, let the child write the summary and close the file, and
        take its counts (``count``, ``seq_gaps``, ``first_seq``, last seqs)."""
        if self.finished:
            return
        self.finished = True
        try:
            self._flush_pending()
            with _interrupts_held():
                self._send(("f", extra or {}))
            reply = self._receive()
        finally:
            self._child.stdin.close()  # type: ignore[union-attr]
            try:
                self._child.wait(10)
            except subprocess.TimeoutExpired:
                self._child.kill()
                self._child.wait()
            self._from_child.close()
        self.count = reply["count"]
        self.seq_gaps = reply["seq_gaps"]
        self.first_seq = reply["first_seq"]
        self._last_seq = reply["last_seq"]

    def _flush_pending(self) -> None:
        """Hand the queue over and empty it, both or neither (see ``_interrupts_held``)."""
        if self._pending:
            with _interrupts_held():
                self._send(("w", self._pending))
                self._pending.clear()

    def _send(self, message: tuple) -> None:
        if select.select([self._from_child], [], [], 0)[0]:
            self._receive()  # before finish the child only speaks to report an error
        data = self._encode(message)
        try:
            view = memoryview(_FRAME.pack(len(data)) + data)
            while view:
                view = view[os.write(self._to_child, view) :]
        except (BrokenPipeError, ConnectionResetError):
            self._receive()
            raise
        self._last_send = time.monotonic()

    def _receive(self) -> dict[str, Any]:
        data = _read_frame(self._from_child)
        if data is None:
            code = self._child.poll()
            raise OSError(f"{self.path}: the MCAP writer process ended (exit {code})")
        reply = self._decode(data)
        if "errno" in reply:  # an OSError in the child: the same error here
            raise OSError(reply["errno"], reply["error"], reply.get("filename"))
        if "error" in reply:
            raise OSError(f"{self.path}: {reply['error']}")
        return reply


PIPE_SIZE = 1 << 20
"""Bytes the pipe to the writer child holds (Linux' default limit for a user): room for
seconds of a run, so that a child the scheduler holds back does not hold back the run."""


@contextlib.contextmanager
def _interrupts_held() -> Iterator[None]:
    """Hold Ctrl-C back while a frame goes into the pipe and the queue is emptied: raised
    there, it would leave half a frame or a batch sent twice. SIGINT's handler is swapped
    for one that only takes note (a signal already pending then lands there too), and the
    previous handler gets the signal once the frame is in."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    caught: list[Any] = []
    previous = signal.signal(signal.SIGINT, lambda signum, frame: caught.append(frame))
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, previous)
        if caught and callable(previous):
            previous(signal.SIGINT, caught[0])
        elif caught and previous == signal.SIG_DFL:
            os.kill(os.getpid(), signal.SIGINT)


def _widen(fd: int) -> None:
    """Give the pipe ``fd`` ``PIPE_SIZE`` bytes where the system allows it (Linux)."""
    import fcntl

    try:
        fcntl.fcntl(fd, getattr(fcntl, "F_SETPIPE_SZ", 1031), PIPE_SIZE)
    except OSError:
        pass  # a smaller limit: the default size works, only with less slack


_FRAME = struct.Struct("<I")
"""The length in front of each msgpack frame between ``WriterProcess`` and its child."""


def _read_frame(stream: Any) -> bytes | None:
    """One length-prefixed frame from ``stream``; None at the end of the stream."""
    head = stream.read(_FRAME.size)
    if len(head) < _FRAME.size:
        return None
    (size,) = _FRAME.unpack(head)
    data = stream.read(size)
    return data if len(data) == size else None


def _write_frame(data: bytes) -> None:
    """One length-prefixed frame to stdout (the child's side of the pipe)."""
    sys.stdout.buffer.write(_FRAME.pack(len(data)) + data)
    sys.stdout.buffer.flush()


def _write_from_pipe(argv: list[str]) -> int:
    """The child of ``WriterProcess`` (argv: path, vehicle, chunk size, flush period, schema
    folders): write what arrives on stdin until told to finish or until stdin closes, then
    answer on stdout. Ctrl-C is left to the parent, which then finishes the file through here."""
    import msgspec

    signal.signal(signal.SIGINT, signal.SIG_IGN)
    path, vehicle, chunk_size, flush_period, *schema_dirs = argv
    decode = msgspec.msgpack.Decoder().decode
    encode = msgspec.msgpack.Encoder().encode
    source = sys.stdin.buffer
    log = None
    try:
        registry = Registry([Path(d) for d in schema_dirs])
        log = McapLog(Path(path), registry, vehicle, int(chunk_size), float(flush_period))
        _write_frame(encode({"ready": True}))
        extra: dict[str, Any] = {}
        while (frame := _read_frame(source)) is not None:
            message = decode(frame)
            if message[0] == "w":
                log.write_many(message[1])
            elif message[0] == "m":
                log.metadata(message[1], message[2])
            else:
                extra = message[1]
                break
        log.finish(extra)
        reply = {
            "count": log.count,
            "seq_gaps": log.seq_gaps,
            "first_seq": log.first_seq,
            "last_seq": log.last_seqs(),
        }
    except Exception as error:  # sent to the parent, which raises it
        reply = {"error": f"{type(error).__name__}: {error}"}
        if isinstance(error, OSError) and error.errno is not None:
            reply = {"errno": error.errno, "error": error.strerror, "filename": error.filename}
        if log is not None and not log.finished:
            try:
                log.finish()
            except Exception:  # the first error is the one to report
                pass
    try:
        _write_frame(encode(reply))
    except (BrokenPipeError, ConnectionResetError):
        pass
    return 0 if "error" not in reply else 1


if __name__ == "__main__":
    sys.exit(_write_from_pipe(sys.argv[1:]))
