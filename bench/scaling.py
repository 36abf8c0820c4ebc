"""Scaling: lockstep real-time factor of the way-point stack as the number of vehicles grows
1, 2, 4, 8, all running at once.

    python bench/scaling.py [--vehicles 1,2,4,8] [--window 15] [--json]

Each vehicle is an independent copy of configs/waypoints_current.yaml under its own
``vehicle.id`` (v0, v1, ...), run as its own ``hil up --clock lockstep --no-record`` (the same
orchestrator code, one worker process each) with its own router on its own port: no traffic is
shared between vehicles. Every copy waits, once all its nodes are ready, for a common start;
then each runs its clock for ``--window`` wall seconds and reports the sim time it covered.
Real-time factor per vehicle = sim seconds / wall seconds over that common window; the
aggregate is the sum over vehicles (vehicle-seconds simulated per wall second).
"""

from __future__ import annotations

import multiprocessing as mp
import queue
import threading
import time
from typing import Any

from _common import emit, free_port, load_text, median, parser, say, table

CONFIG = "waypoints_current"


def vehicle(index: int, window: float, ready, start, out) -> None:  # type: ignore[no-untyped-def]
    """One ``hil up`` of the stack as vehicle v<index>; reports sim time over the window."""
    from _common import timed_orchestrator

    result: dict[str, Any] = {}

    def before_loop(orchestrator) -> None:  # type: ignore[no-untyped-def]
        ready.put(index)
        start.wait(300)

        def watch() -> None:
            t0, w0 = orchestrator.status.sim_time, time.perf_counter()
            time.sleep(window)
            result["sim_s"] = orchestrator.status.sim_time - t0
            result["wall_s"] = time.perf_counter() - w0
            orchestrator.interrupted.set()

        threading.Thread(target=watch, daemon=True).start()

    overrides = {
        "vehicle.id": f"v{index}",
        "zenoh.listen": [f"tcp/127.0.0.1:{free_port()}"],
        "clock.start_timeout": 120.0,
    }
    run = timed_orchestrator(CONFIG, overrides, "lockstep", 1.0e6, before_loop=before_loop)
    out.put({"index": index, "reason": run["reason"], **result})


def fleet(ctx, n: int, window: float) -> dict[str, Any]:  # type: ignore[no-untyped-def]
    ready, out, start = ctx.Queue(), ctx.Queue(), ctx.Event()
    procs = [ctx.Process(target=vehicle, args=(i, window, ready, start, out)) for i in range(n)]
    t0 = time.perf_counter()
    for p in procs:
        p.start()
    waiting = n
    while waiting:
        try:
            ready.get(timeout=1.0)
            waiting -= 1
        except queue.Empty:
            dead = [p for p in procs if p.exitcode is not None]
            if dead or time.perf_counter() - t0 > 300:
                start.set()
                raise RuntimeError(f"{len(dead)} vehicle worker(s) died before the start") from None
    startup = time.perf_counter() - t0
    load = load_text()
    start.set()
    results = [out.get(timeout=window + 120) for _ in procs]
    for p in procs:
        p.join(30)
    rtf = [r["sim_s"] / r["wall_s"] for r in results]
    return {
        "vehicles": n,
        "processes": n * 8,
        "startup_s": startup,
        "rtf_median": median(rtf),
        "rtf_min": min(rtf),
        "rtf_max": max(rtf),
        "aggregate": sum(rtf),
        "load": load,
    }


def measure(counts: list[int], window: float) -> dict[str, Any]:
    ctx = mp.get_context("spawn")
    rows = []
    for n in counts:
        say(f"{n} vehicle(s) (load {load_text()})")
        row = fleet(ctx, n, window)
        say(f"  per vehicle RTF {row['rtf_median']:.2f}, aggregate {row['aggregate']:.2f}")
        rows.append(row)
    one = rows[0]["aggregate"]
    for row in rows:
        row["aggregate_vs_1"] = row["aggregate"] / one
    return {"config": CONFIG, "window_s": window, "rows": rows}


def render(result: dict[str, Any]) -> str:
    head = (
        f"{result['config']}, lockstep, one hil up (own router, own port) per vehicle, all at "
        f"once; {result['window_s']:g} s common wall window"
    )
    cols = [
        ("vehicles", "vehicles"),
        ("processes", "processes"),
        ("rtf_median", "RTF per vehicle (median)"),
        ("rtf_min", "min"),
        ("rtf_max", "max"),
        ("aggregate", "aggregate RTF"),
        ("aggregate_vs_1", "x 1 vehicle"),
        ("startup_s", "start-up [s]"),
        ("load", "load at start"),
    ]
    return f"{head}\n{table(result['rows'], cols)}"


def main() -> int:
    p = parser(__doc__)
    p.add_argument("--vehicles", default="1,2,4,8", help="fleet sizes")
    p.add_argument("--window", type=float, default=15.0, help="wall seconds per fleet")
    args = p.parse_args()
    counts = [int(n) for n in args.vehicles.split(",")]
    emit(args, measure(counts, args.window), render)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
