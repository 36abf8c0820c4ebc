"""The host's wake-up floor: how late a thread that waits for an absolute deadline runs, the way
a real-time process waits (runtime/executors/realtime.py), with nothing else of the runtime.

    python bench/wakeup.py [--seconds 4] [--periods 0.02,0.04,0.1] [--json]

For each period, a fresh process waits for ``--seconds`` worth of deadlines, one period apart,
in four ways: ordinary scheduling and ``Event.wait`` (the real-time loop before clock.priority
and clock.spin), ``SCHED_FIFO`` and ``Event.wait``, ``SCHED_FIFO`` and the runtime's
``wait_until`` with the default ``clock.spin``, and the same with a spin of 1 ms. Lateness is
wall time after the deadline when the wait returns (p50, p99, max); CPU is the process's CPU
time per wall second of one core while it waits.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import threading
import time
from typing import Any

from _common import ROOT, emit, parser, pct, say, table

WAYS = {
    "ordinary, Event.wait": (0, 0.0),
    "SCHED_FIFO, Event.wait": (10, 0.0),
    "SCHED_FIFO, wait_until, default spin": (10, None),
    "SCHED_FIFO, wait_until, spin 1 ms": (10, 0.001),
}
"""(clock.priority, clock.spin [s]; None: the runtime's default) of each way of waiting."""


def child(priority: int, spin_s: float, period_s: float, seconds: float) -> dict[str, Any]:
    """Wait for the deadlines in this process; the lateness figures [ms] and CPU share."""
    from runtime.executors.realtime import raise_priority, wait_until

    raise_priority("bench", priority)
    stop = threading.Event()
    spin_ns = round(spin_s * 1e9)
    count = max(20, int(seconds / period_s))
    first = time.time_ns() + 50_000_000
    late = []
    cpu0 = time.process_time()
    for k in range(count):
        deadline = first + round(k * period_s * 1e9)
        wait_until(deadline, stop, spin_ns)
        late.append((time.time_ns() - deadline) / 1e6)
    cpu = (time.process_time() - cpu0) / (count * period_s)
    return {
        "p50_ms": pct(late, 50),
        "p99_ms": pct(late, 99),
        "max_ms": max(late),
        "cpu": cpu,
        "waits": count,
    }


def measure(periods: list[float], seconds: float) -> dict[str, Any]:
    from runtime.config import RUNTIME_SCHEMA

    default_spin = RUNTIME_SCHEMA["properties"]["clock"]["properties"]["spin"]["default"]
    rows = []
    for period in periods:
        for way, (priority, spin) in WAYS.items():
            spin_s = default_spin if spin is None else spin
            say(f"period {1e3 * period:g} ms: {way}")
            argv = [sys.executable, __file__, "--child", json.dumps([priority, spin_s, period])]
            argv += ["--seconds", str(seconds)]
            done = subprocess.run(argv, cwd=ROOT, capture_output=True, text=True, check=True)
            figures = json.loads(done.stdout)
            rows.append({"period_ms": 1e3 * period, "way": way, "spin_ms": 1e3 * spin_s} | figures)
    return {"rows": rows, "default_spin_ms": 1e3 * default_spin}


def render(result: dict[str, Any]) -> str:
    columns = [
        ("way", "way of waiting"),
        ("period_ms", "period [ms]"),
        ("spin_ms", "spin [ms]"),
        ("p50_ms", "late p50 [ms]"),
        ("p99_ms", "late p99 [ms]"),
        ("max_ms", "late max [ms]"),
        ("cpu", "CPU [cores]"),
    ]
    return table(result["rows"], columns, digits=3)


def main() -> int:
    p = parser(__doc__)
    p.add_argument("--seconds", type=float, default=4.0, help="wall time per way [s] (4)")
    p.add_argument("--periods", default="0.02,0.04,0.1", help="periods [s], comma-separated")
    p.add_argument("--child", help=argparse.SUPPRESS)
    args = p.parse_args()
    if args.child:
        priority, spin_s, period = json.loads(args.child)
        print(json.dumps(child(priority, spin_s, period, args.seconds)))
        return 0
    periods = [float(x) for x in args.periods.split(",")]
    emit(args, measure(periods, args.seconds), render)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
