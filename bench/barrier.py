"""Lockstep barrier: ticks per second of the runtime's lockstep (``hil up --clock lockstep
--no-record``) with the demo stack (3 processes), the way-point stack with its process groups
(4) and one process per node (7), against a bare zenoh-python barrier with the same process
count, side by side in one run.

    python bench/barrier.py [--ticks 3000] [--rounds 2] [--json]

Bare barrier (as in DESIGN.md): the parent opens a router-mode session and is the clock; it
publishes one tick on ``bench/tick``, N client processes answer on ``bench/ack/<i>``, every
publisher BLOCK + reliable; the next tick goes out when all N answers are in. ``+data``: each
process also publishes a 100-byte message per tick that every other process subscribes to
(all-to-all). ``express``: the same with Zenoh's express flag (no batching) on every publisher.
Multicast scouting off, loopback TCP endpoints, sessions opened in the children after start.

Runtime: the data-driven lockstep (runtime/executors/lockstep.py: no clock; each process steps
when the progress markers of the nodes it waits for are in, and publishes its own), timed from
the start of the run until every process is done. The bare barrier has a central clock, so it
costs two sequential hops per tick; the runtime costs one hop per tick on its critical path, and
more work (the nodes' steps, JSON, the router forwarding every data message). Every node of
both stacks runs at 50 Hz or divides it, so one tick = one 20 ms base period.
"""

from __future__ import annotations

import multiprocessing as mp
import queue
import time
from typing import Any

from _common import (
    bare_config,
    emit,
    free_port,
    load_text,
    median,
    parser,
    say,
    table,
    timed_orchestrator,
)

STACKS = (
    ("demo", "demo", 3, {"nodes.sink.stop_after": 1.0e6}),
    ("waypoints_current", "waypoints_current", 4, {}),
    ("waypoints_current per node", "waypoints_current", 7, {"processes": {}}),
)
BASE_S = 0.02


def member(index: int, port: int, data: bool, express: bool, ready) -> None:  # type: ignore[no-untyped-def]
    """One bare barrier process: answer every tick (and publish/receive all-to-all data)."""
    import zenoh

    session = zenoh.open(bare_config("client", connect=f"tcp/127.0.0.1:{port}"))
    block = zenoh.CongestionControl.BLOCK
    reliable = zenoh.Reliability.RELIABLE
    ack = session.declare_publisher(
        f"bench/ack/{index}", congestion_control=block, reliability=reliable, express=express
    )
    out = session.declare_publisher(
        f"bench/data/{index}", congestion_control=block, reliability=reliable, express=express
    )
    payload = b"x" * 100
    received = [0]
    stop = [False]

    def on_data(sample) -> None:  # type: ignore[no-untyped-def]
        sample.payload.to_bytes()
        received[0] += 1

    def on_tick(sample) -> None:  # type: ignore[no-untyped-def]
        k = sample.payload.to_bytes()
        if k == b"stop":
            stop[0] = True
            return
        if data:
            out.put(payload)
        ack.put(k)

    subs = [session.declare_subscriber("bench/tick", on_tick)]
    if data:
        subs.append(session.declare_subscriber("bench/data/*", on_data))
    ready.put(index)
    while not stop[0]:
        time.sleep(0.05)
    del subs
    session.close()


def bare(ctx, n: int, ticks: int, data: bool, express: bool) -> dict[str, Any]:  # type: ignore[no-untyped-def]
    """Ticks per second of a bare barrier with a clock and ``n`` answering processes."""
    import zenoh

    port = free_port()
    session = zenoh.open(bare_config("router", listen=f"tcp/127.0.0.1:{port}"))
    acks: queue.SimpleQueue = queue.SimpleQueue()
    sub = session.declare_subscriber(
        "bench/ack/*", lambda s: acks.put((str(s.key_expr), s.payload.to_bytes()))
    )
    tick = session.declare_publisher(
        "bench/tick",
        congestion_control=zenoh.CongestionControl.BLOCK,
        reliability=zenoh.Reliability.RELIABLE,
        express=express,
    )
    ready = ctx.Queue()
    procs = [ctx.Process(target=member, args=(i, port, data, express, ready)) for i in range(n)]
    for p in procs:
        p.start()
    for _ in procs:
        ready.get(timeout=60)

    def barrier(k: int, timeout: float) -> bool:
        tag = b"%d" % k
        tick.put(tag)
        seen: set[str] = set()
        deadline = time.monotonic() + timeout
        while len(seen) < n:
            try:
                key, value = acks.get(timeout=max(0.0, deadline - time.monotonic()))
            except queue.Empty:
                return False
            if value == tag:
                seen.add(key)
        return True

    warm = 0
    while not barrier(-1 - warm, 0.5):  # until every subscription has reached the router
        warm += 1
        if warm > 40:
            raise RuntimeError("bare barrier: members never answered")
    for k in range(100):
        barrier(k, 10.0)
    started = time.perf_counter()
    for k in range(100, 100 + ticks):
        if not barrier(k, 10.0):
            raise RuntimeError(f"bare barrier hung at tick {k}")
    wall = time.perf_counter() - started
    tick.put(b"stop")
    for p in procs:
        p.join(10)
    del sub
    session.close()
    return {"ticks": ticks, "wall_s": wall, "ticks_per_s": ticks / wall}


def runtime(config: str, overrides: dict[str, Any], ticks: int) -> dict[str, Any]:
    """Ticks per second of ``hil up --clock lockstep --no-record`` on ``config``."""
    port = free_port()
    duration = ticks * BASE_S
    run = timed_orchestrator(
        config,
        {"zenoh.listen": [f"tcp/127.0.0.1:{port}"], **overrides},
        "lockstep",
        duration,
    )
    if run["code"] != 0:
        raise RuntimeError(f"{config}: {run['reason']}")
    n_ticks = round(run["t_end_s"] / BASE_S)
    return {
        "ticks": n_ticks,
        "wall_s": run["loop_wall_s"],
        "ticks_per_s": n_ticks / run["loop_wall_s"],
        "processes": run["processes"],
    }


def measure(ticks: int, rounds: int) -> dict[str, Any]:
    ctx = mp.get_context("spawn")
    variants = [
        ("bare", False, False),
        ("bare +data", True, False),
        ("bare +data express", True, True),
    ]
    results: dict[tuple[str, int], list[float]] = {}
    loads = []
    for r in range(rounds):
        load = load_text()
        loads.append(load)
        say(f"round {r + 1}/{rounds} (load {load})")
        for label, config, n, overrides in STACKS:
            res = runtime(config, overrides, ticks)
            if res["processes"] != n:
                raise RuntimeError(f"{label}: {res['processes']} processes, expected {n}")
            results.setdefault((f"runtime {label}", n), []).append(res["ticks_per_s"])
            say(f"  runtime {label} ({n} processes): {res['ticks_per_s']:.0f} ticks/s")
            for name, data, express in variants:
                res = bare(ctx, n, ticks, data, express)
                results.setdefault((name, n), []).append(res["ticks_per_s"])
                say(f"  {name} n={n}: {res['ticks_per_s']:.0f} ticks/s")
    rows = []
    for (name, n), values in results.items():
        rate = median(values)
        bare_rate = median(results[("bare +data", n)])
        rows.append(
            {
                "barrier": name,
                "processes": f"{n} + clock",
                "ticks_per_s": rate,
                "rtf": rate * BASE_S,
                "vs_bare_data": rate / bare_rate,
                "per_tick_ms": 1e3 / rate,
            }
        )
    rows.sort(key=lambda row: (int(row["processes"].split()[0]), row["barrier"]))
    return {"ticks": ticks, "rounds": rounds, "loads": loads, "rows": rows}


def render(result: dict[str, Any]) -> str:
    head = (
        f"{result['ticks']} ticks per measurement, median of {result['rounds']} round(s); "
        f"loads per round: {', '.join(result['loads'])}; real-time factor = ticks/s x 20 ms"
    )
    cols = [
        ("barrier", "barrier"),
        ("processes", "processes"),
        ("ticks_per_s", "ticks/s"),
        ("per_tick_ms", "ms/tick"),
        ("rtf", "real-time factor"),
        ("vs_bare_data", "x bare +data"),
    ]
    return f"{head}\n{table(result['rows'], cols)}"


def main() -> int:
    p = parser(__doc__)
    p.add_argument("--ticks", type=int, default=3000, help="ticks per measurement")
    p.add_argument("--rounds", type=int, default=2, help="rounds (default 2)")
    args = p.parse_args()
    emit(args, measure(args.ticks, args.rounds), render)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
