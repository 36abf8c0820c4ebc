"""Lockstep progress markers: what ``parse_marker`` takes and what it drops (anyone may put on
the progress keys), and that a marker reads back as it was written."""

from __future__ import annotations

import pytest

from runtime.executors.lockstep import Marker, StopNote, encode_marker, parse_marker


def test_a_marker_reads_back_as_written_and_says_only_what_it_holds():
    plain = Marker(40_000_000, ["sensors", "vehicle"], {"truth/state": 2})
    assert (
        encode_marker(plain)
        == b'{"t":40000000,"nodes":["sensors","vehicle"],"seqs":{"truth/state":2}}'
    )
    assert parse_marker(encode_marker(plain)) == plain
    last = Marker(60_000_000, ["supervisor"], {}, StopNote("supervisor", True, "done"), True)
    assert parse_marker(encode_marker(last)) == last
    assert parse_marker(b'{"t": 0, "nodes": [], "extra": [1]}') == Marker(0, [])


@pytest.mark.parametrize(
    "data",
    [
        b"not json",
        b"[1, 2]",
        b'{"nodes": ["a"]}',
        b'{"t": true, "nodes": ["a"]}',
        b'{"t": 1.5, "nodes": ["a"]}',
        b'{"t": 1, "nodes": "a"}',
        b'{"t": 1, "nodes": [1]}',
        b'{"t": 1, "nodes": ["a"], "seqs": {"x": "7"}}',
        b'{"t": 1, "nodes": ["a"], "seqs": {"x": false}}',
        b'{"t": 1, "nodes": ["a"], "stop": [1]}',
        b'{"t": 1, "nodes": ["a"], "stop": {"node": "a", "ok": 1, "reason": "r"}}',
        b'{"t": 1, "nodes": ["a"], "stop": {"node": "a", "ok": true}}',
        b'{"t": 1, "nodes": ["a"], "done": "yes"}',
        b"\xff\xfe",
    ],
)
def test_garbage_is_no_marker(data: bytes):
    assert parse_marker(data) is None
