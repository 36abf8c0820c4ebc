"""Garbage on the runtime's own control keys (acknowledgements, stop requests, lockstep progress
markers) is dropped and logged, never raised: a lockstep run and a real-time run both finish."""

from __future__ import annotations

import time
from pathlib import Path

import pytest
from hil_testkit import DEMO, listen, pick_port, raw_client, run_hil_async

GARBAGE = [b"not json", b"[1, 2]", b'{"final": "x"}', b'{"seqs": {"signal/raw": "7"}}',
           b'{"ok": 1, "reason": 5}', b'{"stop": [1]}', b"\xff\xfe"]  # fmt: skip


@pytest.mark.slow
@pytest.mark.parametrize(
    "clock", ["lockstep", pytest.param("realtime", marks=pytest.mark.cores(0.5))]
)  # a real-time demo stack mostly waits (0.3 cores); a lockstep one runs flat out
def test_garbage_on_control_keys_is_dropped(tmp_path: Path, clock: str) -> None:
    port = pick_port()
    duration = "6" if clock == "realtime" else "300"  # lockstep: several seconds of wall time
    args = ["--clock", clock, "--duration", duration, "--set", "nodes.sink.stop_after=1000"]
    up = run_hil_async("up", str(DEMO), *args, "--no-record", *listen(port), cwd=tmp_path)
    try:
        with raw_client(port) as session:
            time.sleep(1.5)
            for key in ("hil/demo/@clock/ack/filter", "hil/demo/@clock/ack/nobody",
                        "hil/demo/@clock/request/sink", "hil/demo/@clock/progress/filter",
                        "hil/demo/@clock/progress/nobody"):  # fmt: skip
                for payload in GARBAGE:
                    session.put(key, payload)
            time.sleep(0.5)
        out, err = up.communicate(timeout=120)
    finally:
        if up.poll() is None:
            up.kill()
            up.wait()
    assert up.returncode == 0, out + err
    assert f"duration {duration} s reached" in out
    assert "dropped a malformed" in err
