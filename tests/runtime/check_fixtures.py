"""Helpers of the check, replay and Foxglove tests: recorded runs and doctored copies of them.

The doctored files are written with the ``mcap`` library from a real recording: the same
schemas, channels and metadata, with messages dropped, replaced or re-timed, so ``hil check``
meets exactly the fault a test names and nothing else.
"""

from __future__ import annotations

import json
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any

import yaml
from mcap.reader import make_reader
from mcap.records import Message
from mcap.writer import CompressionType, Writer

REPO = Path(__file__).resolve().parents[2]
SPECS = REPO / "configs" / "specs"
SCENARIO = "waypoints_current"

Edit = Callable[[str, Message], Message | None]
"""Given (topic, message), the message to write instead, or None to drop it."""


def rewrite(source: Path, target: Path, edit: Edit) -> Path:
    """Copy ``source`` to ``target`` message by message through ``edit``."""
    with open(source, "rb") as stream:
        reader = make_reader(stream)
        summary = reader.get_summary()
        metadata = [(m.name, dict(m.metadata)) for m in reader.iter_metadata()]
        with open(target, "wb") as out:
            writer = Writer(out, compression=CompressionType.ZSTD)
            writer.start(profile="", library="check-fixtures")
            schema_ids = {
                sid: writer.register_schema(s.name, s.encoding, s.data)
                for sid, s in summary.schemas.items()
            }
            channel_ids = {
                cid: writer.register_channel(
                    c.topic, c.message_encoding, schema_ids.get(c.schema_id, 0), c.metadata
                )
                for cid, c in summary.channels.items()
            }
            for name, values in metadata:
                writer.add_metadata(name, values)
            for _, channel, message in reader.iter_messages(log_time_order=False):
                kept = edit(channel.topic, message)
                if kept is None:
                    continue
                writer.add_message(
                    channel_ids[message.channel_id],
                    log_time=kept.log_time,
                    data=kept.data,
                    publish_time=kept.publish_time,
                    sequence=kept.sequence,
                )
            writer.finish()
    return target


def truncate(source: Path, target: Path, fraction: float = 0.6) -> Path:
    """The first ``fraction`` of ``source``'s bytes: a recorder killed mid-run."""
    data = source.read_bytes()
    target.write_bytes(data[: int(len(data) * fraction)])
    return target


def write_spec(path: Path, extends: Path, **sections: Mapping[str, Any]) -> Path:
    """A spec file that ``extends`` a shipped one and adds ``sections``."""
    path.write_text(yaml.safe_dump({"extends": str(extends), **sections}, sort_keys=False))
    return path


def short_run_spec(folder: Path, duration: float) -> Path:
    """Bounds for a ``duration``-second run of the scenario: every runtime bound of the default
    spec, the run must have lasted, the first ball must be reached and no failsafe happen."""
    return write_spec(
        folder / "short.yaml",
        SPECS / "default.yaml",
        run={"duration_s": {"min": duration - 1.0}},
        supervisor={"balls_reached": {"min": 1}, "failsafe_events": 0},
    )


def check_json(path: Path, spec: Path, run_hil: Callable, cwd: Path) -> tuple[int, dict]:
    """``hil check --json`` of ``path``: exit code and the parsed report."""
    result = run_hil("check", str(path), "--spec", str(spec), "--json", cwd=cwd)
    return result.returncode, json.loads(result.stdout)
