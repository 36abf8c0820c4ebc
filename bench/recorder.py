"""Recorder: the highest offered message rate a ``hil record`` process sustains with zero seq
gaps, against the MCAP writer alone (``McapLog.write`` in a tight loop, one process).

    python bench/recorder.py [--rates 10000,20000,...] [--probe 5] [--hold 30] [--json]

Topology (what ``hil up`` does): this process opens the router-mode session and plays the
orchestrator (answers ``@clock/info``, sends ``@clock/finish`` with the last seq, reads the
recorder's final acknowledgement); the recorder is a real ``hil record demo`` process; a
separate load-generator process publishes demo.Signal on ``hil/demo/signal/raw`` with the
runtime's encoding (``Registry.encode``) and attachment (stamp, seq, origin) through a
``reliable_publisher``, paced on absolute deadlines. All clients, loopback TCP, no multicast.

A step passes when the MCAP holds every message, seq has zero gaps, the achieved rate (from
the publish stamps in the file) is within 1 % of the offered rate, and the recorder finished
draining within ``--lag`` seconds of the last message (so it kept up, not only buffered).
Rates are probed for ``--probe`` seconds each, upward until one fails; the best passing rate
is then held for ``--hold`` seconds (30 by default) and verified the same way.
"""

from __future__ import annotations

import json
import multiprocessing as mp
import queue
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

from _common import ROOT, emit, free_port, load_text, parser, say, table

VEHICLE = "demo"
TOPIC = "signal/raw"


TEMPLATE = b'{"stamp":{"sec":%d,"nsec":%d},"seq":%d,"value":0.5}'
"""The bytes ``Registry.encode("demo.Signal", {"value": 0.5}, t, seq)`` writes (checked at start
of every generator), for a generator that must outrun the recorder."""


def generator(port: int, rate: float, seconds: float, template: bool, out) -> None:  # type: ignore[no-untyped-def]
    """Publish ``rate`` msg/s for ``seconds`` with the runtime's encoding and attachment
    (``template``: the same bytes from a format string instead of ``Registry.encode``)."""
    from runtime import keys, transport
    from runtime.codec import Registry, attachment

    session = transport.client({}, [f"tcp/127.0.0.1:{port}"])
    pub = transport.reliable_publisher(session, keys.data(VEHICLE, TOPIC))
    registry = Registry()
    encode, put = registry.encode, pub.put
    if template:
        for t_ns, seq in ((time.time_ns(), 0), (10**18 + 7, 123456)):
            expected = registry.encode("demo.Signal", {"value": 0.5}, t_ns, seq)
            if TEMPLATE % (t_ns // 10**9, t_ns % 10**9, seq) != expected:
                raise RuntimeError("the template no longer matches Registry.encode")

        def encode(type_name: str, payload: dict, t_ns: int, seq: int) -> bytes:
            return TEMPLATE % (t_ns // 1_000_000_000, t_ns % 1_000_000_000, seq)

    time.sleep(1.0)  # let the recorder's subscription reach this session
    total = int(rate * seconds)
    period = 1e9 / rate
    started = time.perf_counter_ns()
    behind_max = 0.0
    for i in range(total):
        deadline = started + i * period
        now = time.perf_counter_ns()
        if deadline - now > 200_000:
            time.sleep((deadline - now) / 1e9)
        elif now - deadline > behind_max:
            behind_max = now - deadline
        t_ns = time.time_ns()
        put(encode("demo.Signal", {"value": 0.5}, t_ns, i), attachment=attachment(t_ns, i, t_ns))
    send_s = (time.perf_counter_ns() - started) / 1e9
    out.put({"sent": total, "send_s": send_s, "behind_max_s": behind_max / 1e9})
    time.sleep(0.5)
    session.close()


def verify(path: Path) -> dict[str, Any]:
    """Count, seq gaps and rate of signal/raw in an MCAP file."""
    from mcap.reader import make_reader

    count, gaps, last, first_t, last_t = 0, 0, -1, None, 0
    with open(path, "rb") as handle:
        for _, _, message in make_reader(handle).iter_messages(topics=[TOPIC]):
            seq = json.loads(message.data)["seq"]
            if last >= 0 and seq != last + 1:
                gaps += max(0, seq - last - 1)
            last = seq
            count += 1
            first_t = message.publish_time if first_t is None else first_t
            last_t = message.publish_time
    span = (last_t - (first_t or 0)) / 1e9
    return {"count": count, "gaps": gaps, "rate": (count - 1) / span if span > 0 else 0.0}


def step(ctx, rate: float, seconds: float, lag_limit: float, template: bool) -> dict[str, Any]:  # type: ignore[no-untyped-def]
    """One offered rate: a fresh recorder and file; returns what the file says."""
    from runtime import keys, transport

    port = free_port()
    folder = Path(tempfile.mkdtemp(prefix="bench-recorder-"))
    path = folder / "rec.mcap"
    session = transport.router({}, [f"tcp/127.0.0.1:{port}"])
    epoch = time.time_ns()
    info = {"mode": "realtime", "warp": 1.0, "epoch_ns": epoch, "epoch_wall_ns": epoch}
    info.update(started=True, base_period_ns=20_000_000)
    acks: queue.SimpleQueue = queue.SimpleQueue()
    alive = queue.SimpleQueue()
    subs = [
        session.declare_queryable(
            keys.clock(VEHICLE, "info"),
            lambda q: q.reply(keys.clock(VEHICLE, "info"), json.dumps(info)),
        ),
        session.declare_subscriber(
            keys.ack(VEHICLE, "recorder"), lambda s: acks.put(s.payload.to_bytes())
        ),
        session.liveliness().declare_subscriber(
            keys.node_tokens(VEHICLE), lambda s: alive.put(str(s.key_expr)), history=True
        ),
    ]
    finish = transport.reliable_publisher(session, keys.clock(VEHICLE, "finish"))
    argv = [sys.executable, "-m", "runtime.cli", "--log-level", "WARNING", "record", "demo"]
    argv += ["--out", str(path), "--connect", f"tcp/127.0.0.1:{port}"]
    rec = subprocess.Popen(argv, cwd=ROOT, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        alive.get(timeout=30)
        out = ctx.Queue()
        gen = ctx.Process(target=generator, args=(port, rate, seconds, template, out))
        gen.start()
        sent = out.get(timeout=seconds * 4 + 60)
        t_end = time.perf_counter()
        finish.put(json.dumps({"expect": {TOPIC: sent["sent"] - 1}, "timeout": 60.0}))
        ack = json.loads(acks.get(timeout=90))
        lag = time.perf_counter() - t_end
        gen.join(10)
        rec.wait(30)
    finally:
        if rec.poll() is None:
            rec.terminate()
            rec.wait(10)
        del subs
        session.close()
    found = verify(path)
    achieved = found["rate"]
    ok = (
        found["count"] == sent["sent"]
        and found["gaps"] == 0
        and abs(achieved - rate) <= 0.01 * rate
        and lag <= lag_limit
    )
    return {
        "offered": rate,
        "seconds": seconds,
        "sent": sent["sent"],
        "generator_rate": sent["sent"] / sent["send_s"],
        "recorded": found["count"],
        "gaps": found["gaps"],
        "achieved": achieved,
        "drain_lag_s": lag,
        "recorder_gaps": ack.get("seq_gaps"),
        "pass": ok,
        "load": load_text(),
    }


def writer_alone(messages: int) -> dict[str, Any]:
    """``McapLog.write`` in a tight loop in this process (the same payloads, one topic)."""
    from runtime.codec import Registry
    from runtime.mcap_log import McapLog

    registry = Registry()
    folder = Path(tempfile.mkdtemp(prefix="bench-mcap-"))
    payloads = [registry.encode("demo.Signal", {"value": 0.5}, 10**18 + i, i) for i in range(1000)]
    log = McapLog(folder / "alone.mcap", registry, VEHICLE)
    write = log.write
    started = time.perf_counter()
    for i in range(messages):
        t = 10**18 + i * 10_000
        write(TOPIC, "demo.Signal", payloads[i % 1000], t, t, i)
    log.finish()
    wall = time.perf_counter() - started
    return {"messages": messages, "wall_s": wall, "rate": messages / wall}


def measure(
    rates: list[float], probe: float, hold: float, lag: float, template: bool
) -> dict[str, Any]:
    ctx = mp.get_context("spawn")
    alone = writer_alone(300_000)
    say(f"McapLog.write alone: {alone['rate']:.0f} msg/s (load {load_text()})")
    steps = []
    best = None
    for rate in rates:
        res = step(ctx, rate, probe, lag, template)
        steps.append(res)
        say(
            f"  probe {rate:.0f}/s for {probe:g} s: {'pass' if res['pass'] else 'FAIL'} "
            f"(recorded {res['recorded']}/{res['sent']}, gaps {res['gaps']}, "
            f"achieved {res['achieved']:.0f}/s, generator {res['generator_rate']:.0f}/s, "
            f"drain {res['drain_lag_s']:.2f} s, load {res['load']})"
        )
        if not res["pass"]:
            break
        best = rate
    confirm = None
    passing = [s["offered"] for s in steps if s["pass"]]
    tries = 0
    while passing and hold > 0 and tries < 2:  # hold the best probe; if it fails, the next down
        tries += 1
        best = passing.pop()
        confirm = step(ctx, best, hold, lag, template)
        say(f"  hold {best:.0f}/s for {hold:g} s: {'pass' if confirm['pass'] else 'FAIL'}")
        steps.append(confirm)
        if confirm["pass"]:
            break
    sustained = best if confirm is None or confirm["pass"] else None
    return {
        "writer_alone": alone,
        "steps": steps,
        "sustained": sustained,
        "hold_s": hold,
        "generator_encoding": "template (checked == Registry.encode)" if template else "Registry",
        "targets": {"recorder>=50000/s zero loss": (sustained or 0) >= 50_000},
    }


def render(result: dict[str, Any]) -> str:
    cols = [
        ("offered", "offered [msg/s]"),
        ("seconds", "for [s]"),
        ("generator_rate", "generator [msg/s]"),
        ("recorded", "in MCAP"),
        ("gaps", "seq gaps"),
        ("achieved", "achieved [msg/s]"),
        ("drain_lag_s", "drain lag [s]"),
        ("pass", "pass"),
        ("load", "load"),
    ]
    alone = result["writer_alone"]
    best = result["sustained"]
    ratio = f" ({best / alone['rate']:.2f} x the writer alone)" if best else ""
    targets = ", ".join(f"{k}: {'met' if v else 'NOT met'}" for k, v in result["targets"].items())
    return (
        f"load generator encoding: {result['generator_encoding']}\n"
        f"{table(result['steps'], cols)}\n"
        f"McapLog.write alone, one process: {alone['rate']:,.0f} msg/s "
        f"({alone['messages']} messages)\n"
        f"hil record sustained for {result['hold_s']:g} s with zero gaps: "
        f"{'-' if best is None else f'{best:,.0f} msg/s'}{ratio}\ntargets: {targets}"
    )


def main() -> int:
    p = parser(__doc__)
    p.add_argument(
        "--rates", default="20000,40000,50000,60000,80000,100000,120000", help="msg/s steps"
    )
    p.add_argument("--probe", type=float, default=4.0, help="seconds per probe step")
    p.add_argument("--hold", type=float, default=30.0, help="seconds of the confirming step")
    p.add_argument("--lag", type=float, default=1.5, help="largest drain lag that passes [s]")
    p.add_argument(
        "--registry-encode",
        action="store_true",
        help="generator encodes with Registry.encode (default: the same bytes from a template)",
    )
    args = p.parse_args()
    rates = [float(r) for r in args.rates.split(",")]
    emit(args, measure(rates, args.probe, args.hold, args.lag, not args.registry_encode), render)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
