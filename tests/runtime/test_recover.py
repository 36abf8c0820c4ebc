"""``hil recover`` (runtime/recover.py) and ``hil check`` on run files cut short.

A real run of the demo is recorded with ``hil sim`` in small chunks, then cut at many offsets
(inside the header, inside metadata, on and between chunk boundaries, inside the summary). For
every cut: ``hil check``'s reader and ``hil recover`` keep exactly the messages of the chunks
that end before the cut, byte for byte with their times and sequence, and the recovered file is
complete (summary, chunk and message indexes, statistics) and says what was kept.
"""

from __future__ import annotations

import struct
from pathlib import Path

import pytest
from hil_testkit import DEMO, EPOCH_NS, read_mcap, run_hil
from mcap.exceptions import McapError
from mcap.reader import make_reader
from mcap.records import Chunk, Footer, Message
from mcap.stream_reader import StreamReader, breakup_chunk

from runtime.check import read_run
from runtime.recover import default_output, recover

CHUNK = 4096
"""A small chunk so that the short demo run spans many chunks."""


def chunk_ends(path: Path) -> list[tuple[int, int]]:
    """(offset where each chunk ends, messages in the file up to it), read independently of
    runtime/recover.py: mcap's stream reader with chunks left whole."""
    out = []
    total = 0
    with open(path, "rb") as stream:
        try:
            for record in StreamReader(stream, emit_chunks=True).records:
                if isinstance(record, Chunk):
                    total += sum(isinstance(r, Message) for r in breakup_chunk(record))
                    out.append((stream.tell(), total))
                elif isinstance(record, Footer):
                    break
        except (McapError, struct.error):  # the end of a file cut short
            pass
    return out


def kept_before(ends: list[tuple[int, int]], cut: int) -> int:
    """Messages in the chunks that end at or before byte ``cut``."""
    return max([n for end, n in ends if end <= cut], default=0)


def file_messages(path: Path) -> list[tuple[str, int, int, int, bytes]]:
    """(topic, log_time, publish_time, sequence, data) of every message, in file order."""
    with open(path, "rb") as stream:
        reader = make_reader(stream)
        return [
            (c.topic, m.log_time, m.publish_time, m.sequence, m.data)
            for _, c, m in reader.iter_messages(log_time_order=False)
        ]


@pytest.fixture(scope="module")
def demo_run(tmp_path_factory) -> Path:
    """The demo recorded in-process, closed properly, in 4 KiB chunks."""
    tmp = tmp_path_factory.mktemp("recover")
    path = tmp / "demo.mcap"
    done = run_hil(
        "sim", str(DEMO), "--record", str(path), "--quiet", "--epoch-ns", str(EPOCH_NS),
        "--duration", "6", "--set", f"record.chunk_size={CHUNK}",
        cwd=tmp,
    )  # fmt: skip
    assert done.returncode == 0, done.stdout + done.stderr
    return path


def cuts_of(path: Path) -> list[int]:
    """Offsets to cut at: header, metadata, each side of several chunk ends, the summary."""
    ends = [end for end, _ in chunk_ends(path)]
    size = path.stat().st_size
    picked = [ends[0], ends[1], ends[len(ends) // 2], ends[-1]]
    return sorted({20, 300, *picked, *(e - 1 for e in picked), *(e + 5 for e in picked),
                   (ends[3] + ends[4]) // 2, size - 100, size - 1})  # fmt: skip


def test_a_complete_file_is_rewritten_whole(demo_run, tmp_path):
    result = recover(demo_run, tmp_path / "whole.mcap")
    assert result.complete and result.cut is None
    assert file_messages(result.output) == file_messages(demo_run)
    assert result.messages == len(file_messages(demo_run)) > 500
    original, again = read_mcap(demo_run), read_mcap(result.output)
    for topic in original.messages:
        assert again.channels[topic].metadata == original.channels[topic].metadata
        assert again.channels[topic].message_encoding == original.channels[topic].message_encoding
        if topic in original.schemas:
            assert again.schemas[topic].name == original.schemas[topic].name
            assert again.schemas[topic].data == original.schemas[topic].data
    assert {k: v for k, v in again.metadata.items() if k != "recovery"} == original.metadata
    assert again.metadata["recovery"]["complete"] == "true"


def test_every_cut_keeps_every_finished_chunk(demo_run, tmp_path):
    data = demo_run.read_bytes()
    ends = chunk_ends(demo_run)
    assert len(ends) > 10, "the demo run should span many chunks"
    reference = file_messages(demo_run)
    for cut in cuts_of(demo_run):
        cut_file = tmp_path / f"cut-{cut}.mcap"
        cut_file.write_bytes(data[:cut])
        expected = kept_before(ends, cut)

        run = read_run(cut_file)  # what `hil check` reads from the file as it is
        assert run.truncated, cut
        assert sum(len(t.sequence) for t in run.topics.values()) == expected, cut

        result = recover(cut_file)
        assert result.output == default_output(cut_file)
        assert not result.complete and result.cut, cut
        assert result.messages == expected, (cut, result.summary())
        assert file_messages(result.output) == reference[:expected], cut
        with open(result.output, "rb") as stream:
            summary = make_reader(stream).get_summary()
        assert summary is not None and summary.statistics.message_count == expected
        assert (len(summary.chunk_indexes) > 0) == (expected > 0)
        assert all(i.message_index_offsets for i in summary.chunk_indexes)
        recovery = read_mcap(result.output).metadata["recovery"]
        assert recovery["messages"] == str(expected) and recovery["complete"] == "false"
        assert data[:cut] == cut_file.read_bytes(), "the input is left as it was"


def test_hil_check_reads_the_recovered_file_as_a_complete_one(demo_run, tmp_path):
    ends = chunk_ends(demo_run)
    cut_file = tmp_path / "cut.mcap"
    cut_file.write_bytes(demo_run.read_bytes()[: ends[len(ends) // 2][0] + 7])
    result = recover(cut_file, tmp_path / "fixed.mcap")
    run = read_run(result.output)
    assert run.truncated is None
    assert run.hygiene["summary"] and run.hygiene["statistics"]
    assert sum(len(t.sequence) for t in run.topics.values()) == ends[len(ends) // 2][1]


def test_hil_recover_command(demo_run, tmp_path):
    cut_file = tmp_path / "cut.mcap"
    cut_file.write_bytes(demo_run.read_bytes()[: chunk_ends(demo_run)[5][0] + 3])
    done = run_hil("recover", str(cut_file), "-o", str(tmp_path / "out.mcap"), cwd=tmp_path)
    assert done.returncode == 0, done.stdout + done.stderr
    assert (
        "cut short" in done.stdout and f"kept {chunk_ends(demo_run)[5][1]} messages" in done.stdout
    )
    assert (tmp_path / "out.mcap").exists()
    (tmp_path / "junk.mcap").write_bytes(b"not an mcap file at all")
    done = run_hil("recover", str(tmp_path / "junk.mcap"), cwd=tmp_path)
    assert done.returncode == 1 and "not an MCAP file" in done.stdout
    assert not default_output(tmp_path / "junk.mcap").exists()
