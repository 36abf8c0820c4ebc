"""``hil recover``: rewrite a run file that was cut short into a complete, indexed MCAP file.

A recorder killed mid-run (SIGKILL, power loss) leaves a file with every finished chunk on disk
but no summary, no indexes and perhaps half a chunk at the end. This reads the file front to
back with mcap's stream reader, CRCs checked, keeps every intact record and stops at the first
broken one, then writes the kept records anew with mcap's writer: the same schemas, channels
(topic, encoding, metadata), metadata records and attachments, every message with its log time,
publish time and sequence, in file order, plus a summary, chunk and message indexes and
statistics. A ``recovery`` metadata record says what was kept and why reading stopped.

Nothing is written over the input: the output goes next to it unless a path is given.
"""

from __future__ import annotations

import struct
from dataclasses import dataclass, field
from pathlib import Path
from typing import BinaryIO

from mcap.exceptions import McapError
from mcap.records import Attachment, Channel, Footer, Header, Message, Metadata, Schema
from mcap.stream_reader import StreamReader
from mcap.writer import CompressionType, Writer

from runtime.errors import UnreadableRun, require_mcap
from runtime.mcap_log import run_files

CHUNK_SIZE = 262144
"""Chunk size of the rewritten file [bytes], the recorder's default."""

EXIT_OK = 0
EXIT_UNREADABLE = 1


@dataclass
class Recovery:
    """What ``recover`` kept. ``cut`` says why reading stopped early (None: the file was
    complete); ``intact_bytes`` is how far into the input the kept records reach."""

    source: Path
    output: Path
    messages: int = 0
    channels: int = 0
    schemas: int = 0
    metadata: int = 0
    attachments: int = 0
    cut: str | None = None
    intact_bytes: int = 0
    source_bytes: int = 0
    per_topic: dict[str, int] = field(default_factory=dict)

    @property
    def complete(self) -> bool:
        return self.cut is None

    def summary(self) -> str:
        """One line for the terminal."""
        kept = (
            f"kept {self.messages} messages on {self.channels} channels "
            f"({self.schemas} schemas, {self.metadata} metadata records)"
        )
        if self.complete:
            return f"{self.source}: complete; {kept}; rewritten to {self.output}"
        return (
            f"{self.source}: cut short after {self.intact_bytes} of {self.source_bytes} bytes "
            f"({self.cut}); {kept}; rewritten to {self.output}"
        )


def default_output(source: Path) -> Path:
    """``run.mcap`` -> ``run.recovered.mcap`` beside it."""
    return source.with_name(f"{source.stem}.recovered.mcap")


def recover(source: Path, output: Path | None = None) -> Recovery:
    """Rewrite ``source`` into ``output`` (default: beside it) and say what was kept."""
    source = Path(source)
    output = Path(output) if output is not None else default_output(source)
    if output.resolve() == source.resolve():
        raise ValueError(f"{output}: the output must not be the input")
    require_mcap(source)
    result = Recovery(source, output, source_bytes=source.stat().st_size)
    _rewrite(source, output, result)
    return result


def _rewrite(source: Path, output: Path, result: Recovery) -> None:
    with open(source, "rb") as stream, open(output, "wb") as out:
        writer = Writer(out, chunk_size=CHUNK_SIZE, compression=CompressionType.ZSTD)
        _copy(stream, writer, result)
        writer.add_metadata(
            "recovery",
            {
                "source": source.name,
                "messages": str(result.messages),
                "complete": str(result.complete).lower(),
                "cut": result.cut or "",
                "intact_bytes": str(result.intact_bytes),
                "source_bytes": str(result.source_bytes),
            },
        )
        writer.finish()


def _copy(stream: BinaryIO, writer: Writer, result: Recovery) -> None:
    """Copy every intact record of ``stream`` to ``writer`` (started on the way), in order."""
    schema_ids: dict[int, int] = {}
    channel_ids: dict[int, int] = {}
    topics: dict[int, str] = {}
    started = False
    footer = False
    records = StreamReader(stream, validate_crcs=True, record_size_limit=result.source_bytes)
    try:
        for record in records.records:
            if isinstance(record, Header):
                writer.start(profile=record.profile, library=record.library)
                started = True
            elif isinstance(record, Schema) and record.id not in schema_ids:
                schema_ids[record.id] = writer.register_schema(
                    record.name, record.encoding, record.data
                )
            elif isinstance(record, Channel) and record.id not in channel_ids:
                channel_ids[record.id] = writer.register_channel(
                    record.topic,
                    record.message_encoding,
                    schema_ids.get(record.schema_id, 0),
                    dict(record.metadata),
                )
                topics[record.id] = record.topic
            elif isinstance(record, Message):
                writer.add_message(
                    channel_ids[record.channel_id],
                    log_time=record.log_time,
                    data=record.data,
                    publish_time=record.publish_time,
                    sequence=record.sequence,
                )
                topic = topics[record.channel_id]
                result.per_topic[topic] = result.per_topic.get(topic, 0) + 1
                result.messages += 1
            elif isinstance(record, Metadata):
                writer.add_metadata(record.name, dict(record.metadata))
                result.metadata += 1
            elif isinstance(record, Attachment):
                writer.add_attachment(
                    record.create_time, record.log_time, record.name, record.media_type, record.data
                )
                result.attachments += 1
            elif isinstance(record, Footer):
                footer = True
            result.intact_bytes = stream.tell()
    except (McapError, EOFError, ValueError, KeyError, struct.error) as error:
        kind = "EndOfFile" if isinstance(error, struct.error) else type(error).__name__
        result.cut = f"{kind}: {error}".rstrip(": ")[:160]
    if not started:  # cut inside the header: an empty run, but a valid file
        writer.start(profile="", library="auv-hil recover")
    if not footer and result.cut is None:
        result.cut = "no footer"
    result.schemas, result.channels = len(schema_ids), len(channel_ids)


def run_cli(source: Path, output: Path | None) -> int:
    """Entry point of ``hil recover``: 0 when every file was written, 1 when an input is
    unusable. A folder or a glob (a split run) recovers each of its files, into the folder
    ``output`` when given (else beside each)."""
    try:
        files = run_files(source)
        if len(files) > 1 and output is not None:
            output.mkdir(parents=True, exist_ok=True)
        for one in files:
            out = output
            if len(files) > 1 and output is not None:
                out = output / one.name
            print(recover(one, out).summary())
    except (UnreadableRun, ValueError, OSError) as error:
        print(f"hil recover: {error}")
        return EXIT_UNREADABLE
    return EXIT_OK
