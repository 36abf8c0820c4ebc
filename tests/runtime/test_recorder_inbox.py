"""The lockstep recorder's inbox: a Zenoh FIFO its writer drains. A burst far larger than the
FIFO is held back by the transport, never dropped, and recorded in order."""

from __future__ import annotations

from hil_testkit import DEMO, read_mcap

from runtime import recorder as recorder_mod
from runtime import transport
from runtime.codec import Registry, attachment
from runtime.config import load

MS = 1_000_000


def test_a_burst_larger_than_the_fifo_is_recorded_whole_and_in_order(tmp_path, monkeypatch):
    monkeypatch.setattr(recorder_mod, "INBOX_CAPACITY", 4)
    stack = load(DEMO)
    registry = Registry(stack.schema_dirs())
    endpoint = transport.free_local_endpoint()
    info = {"mode": "lockstep", "warp": 0.0, "epoch_ns": 0}
    path = tmp_path / "burst.mcap"
    count = 3000
    with transport.router({"listen": [endpoint]}) as router:
        rec = recorder_mod.Recorder(stack, path, router, info, identity=None)
        rec.start(info)
        with transport.client({"listen": [endpoint]}, connect=[endpoint]) as client:
            pub = transport.reliable_publisher(client, "hil/demo/signal/raw")
            for seq in range(count):
                t_ns = (seq + 1) * 20 * MS
                data = registry.encode("demo.Signal", {"value": seq / count}, t_ns, seq)
                pub.put(data, attachment=attachment(t_ns, seq, t_ns))
            summary = rec.close({"signal/raw": count - 1}, timeout=30.0)
    assert summary["messages"] == count and summary["missing_at_end"] == {}
    raw = read_mcap(path).messages["signal/raw"]
    assert [m.sequence for m in raw] == list(range(count))
    assert [m.log_time for m in raw] == [(s + 1) * 20 * MS for s in range(count)]
