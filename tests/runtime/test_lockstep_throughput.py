"""A lockstep throughput figure, printed for the record (not a benchmark).

``hil up demo --duration 200 --no-record`` is 10,000 ticks of 20 ms; the figure printed is
ticks per wall-clock second of the whole command (start-up and shutdown included) and of the
run alone (start-up estimated from a 1-tick run).
"""

from __future__ import annotations

import time

import pytest
from hil_testkit import DEMO, listen, run_hil

pytestmark = pytest.mark.slow


def timed_up(tmp_path, port: int, duration: float) -> float:
    started = time.perf_counter()
    done = run_hil(
        "up", str(DEMO), "--duration", f"{duration:g}", "--no-record",
        "--set", "nodes.sink.stop_after=1000", *listen(port), cwd=tmp_path, timeout=300,
    )  # fmt: skip
    wall = time.perf_counter() - started
    assert done.returncode == 0, done.stdout + done.stderr
    assert f"duration {duration:g} s reached" in done.stdout
    return wall


def test_lockstep_ticks_per_second(tmp_path, port):
    ticks = 10_000
    wall = timed_up(tmp_path, port, 200)
    overhead = timed_up(tmp_path, port, 0.02)
    run = max(wall - overhead, 1e-9)
    print(
        f"\nlockstep demo (3 nodes, no recorder): {ticks} ticks in {wall:.2f} s wall ="
        f" {ticks / wall:.0f} ticks/s; start-up+shutdown {overhead:.2f} s, so"
        f" {ticks / run:.0f} ticks/s for the run alone"
    )
    assert ticks / wall > 0
