"""runtime/mcap_log.py's message path: the same file bytes as mcap's own ``add_message``, and
readable back with the mcap library."""

from __future__ import annotations

from mcap.reader import make_reader

from runtime.codec import Registry
from runtime.mcap_log import McapLog

REGISTRY = Registry()


def write(path, public: bool) -> None:
    """Three channels, chunks closed by size, one log time out of order, a seq past 32 bits."""
    log = McapLog(path, REGISTRY, "sirene", chunk_size=2048, flush_period=1e9)
    if public:
        log._add_message = log._writer.add_message
    for k in range(600):
        topic = ("nav/state", "sensors/gyro", "stats/vehicle")[k % 3]
        t = 1_000_000_000 + k * 20_000_000 - (5_000_000 if k == 300 else 0)
        data = REGISTRY.encode("demo.Signal", {"value": k / 7}, t, k)
        log.write(topic, "demo.Signal", data, t, t + 1, k + (1 << 32 if k == 599 else 0))
    log.finish({"note": "test"})


def test_fast_message_path_writes_the_bytes_mcap_writes(tmp_path):
    write(tmp_path / "fast.mcap", public=False)
    write(tmp_path / "public.mcap", public=True)
    assert (tmp_path / "fast.mcap").read_bytes() == (tmp_path / "public.mcap").read_bytes()


def test_the_file_reads_back_with_its_index(tmp_path):
    write(tmp_path / "run.mcap", public=False)
    with open(tmp_path / "run.mcap", "rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        assert summary.statistics.message_count == 600
        assert len(summary.chunk_indexes) > 3, "chunks closed by size"
        messages = list(reader.iter_messages(log_time_order=True))
    assert len(messages) == 600
    times = [m.log_time for _, _, m in messages]
    assert times == sorted(times)
    assert {c.topic for _, c, _ in messages} == {"nav/state", "sensors/gyro", "stats/vehicle"}
    assert messages[-1][2].sequence == 599
