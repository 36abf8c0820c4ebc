"""Transport: one-hop latency and throughput through the runtime's publish/subscribe path
against bare zenoh-python with the same payload size, measured side by side in one run.

    python bench/transport.py [--rounds 3] [--pings 3000] [--messages 100000]
                              [--topology router|peer] [--profile DIR] [--json]

Runtime path, per hop: the per-type encoder of a demo.Signal (``Registry.encoder``: what a node
process encodes an output with when no reader in that process takes it, ``Binding.wire_only``),
``reliable_publisher`` (BLOCK, reliable, application/json) ``put`` with the (stamp, seq, origin)
attachment, as ``ProcessHost`` puts every output; at the receiver, the input FIFO a node process
declares and one thread that takes the samples from it, as the stepping thread does
(``ProcessHost.drain``: ``process.wire_reader``, i.e. the attachment and ``Binding.receiver``:
the schema check, which yields stamp and seq, and the buffer, where the bytes wait to be
decoded by the step that reads them; the receiver trims its buffer every 1000 messages as a
step would, so most are superseded unread; when the FIFO is empty it blocks on it). The pinger
and ponger decode every message (``Binding.receive``).
Bare path: the same bytes, a BLOCK + reliable publisher, a callback that touches the payload.

Every endpoint is its own process (multiprocessing ``spawn``); sessions open inside the
child, after it starts. Multicast scouting is off and endpoints are explicit loopback TCP.
Topology ``router`` (default, what ``hil up`` does): the parent opens a router-mode session
and both children connect to it as clients, so a hop is client -> router -> client.
Topology ``peer``: no router; one child listens, the other connects to it (one TCP hop).

Latency is half the round trip of a ping-pong (pinger -> ponger -> pinger), timed from before
the pinger encodes to the end of the pinger's decode (in its callback). Throughput is counted
at the subscriber, from its first to its last message, with no message lost (BLOCK).

Codec: the per-message cost of decode-and-validate (``Registry.decode``) beside ``json.loads``
alone and beside the alternatives that keep the same rules (the reference ``json`` + compiled
check, orjson + the same check when orjson is installed, msgspec decoding into the generated
Struct), for a small (demo.Signal) and a large (auv.NavState, hil.NodeStats) message; and the
encoder beside ``json.dumps``.

Each throughput run also reports the CPU time per message of the sender and of the receiver
process (every thread, Zenoh's included: the receiver's from its first to its last message).
With ``--profile DIR`` the codec loop runs under cProfile (``codec.prof``), and after the
measured rounds one more throughput run of each path profiles the sender's loop and the
receiver's callback or taking thread (``bare-sender.prof``, ``runtime-receiver.prof``...),
uncounted.
"""

from __future__ import annotations

import cProfile
import json
import multiprocessing as mp
import threading
import time
from pathlib import Path
from typing import Any

from _common import bare_config, emit, free_port, load_text, median, parser, pct, say, table

VEHICLE = "bench"
PING, PONG = "signal/raw", "signal/filtered"


def _open(kind: str, mode: str, listen: str | None, connect: str | None):  # type: ignore[no-untyped-def]
    """A session as the runtime opens one (``runtime.transport``) or a bare one."""
    if kind == "runtime":
        from runtime import transport

        conf = transport.session_config(
            {}, mode, listen=[listen] if listen else None, connect=[connect] if connect else None
        )
        return transport.open_session(conf)
    import zenoh

    return zenoh.open(bare_config(mode, listen, connect))


def _endpoint_args(topology: str, port: int, role: int) -> tuple[str, str | None, str | None]:
    """(mode, listen, connect) of child ``role`` (0 or 1) in ``topology``."""
    ep = f"tcp/127.0.0.1:{port}"
    if topology == "router":
        return "client", None, ep
    return ("peer", ep, None) if role == 0 else ("peer", None, ep)


def _runtime_bits(node_type: str):  # type: ignore[no-untyped-def]
    """A Registry and a Binding around a demo node (Filter reads signal/raw, Sink reads
    signal/filtered), exactly as a node process holds them."""
    from runtime import demo
    from runtime.binding import Binding
    from runtime.codec import Registry
    from runtime.node import NodeSpec

    registry = Registry()
    if node_type == "filter":
        node = demo.Filter(
            NodeSpec("filter", {"rate": 50, "tau": 0.2}, {"vehicle": {"id": VEHICLE}})
        )
    else:
        node = demo.Sink(NodeSpec("sink", {"rate": 10}, {"vehicle": {"id": VEHICLE}}))
    return registry, Binding(node, registry, 0, "realtime")


def _publisher(kind: str, session, key: str):  # type: ignore[no-untyped-def]
    import zenoh

    from runtime import transport

    if kind == "runtime":
        return transport.reliable_publisher(session, key)
    return session.declare_publisher(
        key,
        congestion_control=zenoh.CongestionControl.BLOCK,
        reliability=zenoh.Reliability.RELIABLE,
    )


def ponger(kind: str, topology: str, port: int, ready, done) -> None:  # type: ignore[no-untyped-def]
    """Answer every ping on signal/raw with a pong on signal/filtered."""
    from runtime import keys

    mode, listen, connect = _endpoint_args(topology, port, 0)
    session = _open(kind, mode, listen, connect)
    pub = _publisher(kind, session, keys.data(VEHICLE, PONG))
    if kind == "runtime":
        from runtime.codec import attachment, parse_attachment

        registry, binding = _runtime_bits("filter")
        receive, encode = binding.receive, registry.encoder("demo.Signal")

        def on_ping(sample) -> None:  # type: ignore[no-untyped-def]
            extra = sample.attachment
            header = parse_attachment(extra.to_bytes() if extra is not None else None)
            message = receive(PING, sample.payload.to_bytes(), header[2] if header else None)
            if message is None:
                return
            t_ns, seq, origin = header or (0, 0, 0)
            data = encode({"value": message["value"]}, t_ns, seq)
            pub.put(data, attachment=attachment(t_ns, seq, origin))
            if seq % 1000 == 0:
                binding.buffers[PING].latest_before(t_ns + 1)

    else:

        def on_ping(sample) -> None:  # type: ignore[no-untyped-def]
            pub.put(sample.payload.to_bytes())

    sub = session.declare_subscriber(keys.data(VEHICLE, PING), on_ping)
    ready.put("ponger")
    done.wait(300)
    del sub
    session.close()


def pinger(kind: str, topology: str, port: int, pings: int, ready, out) -> None:  # type: ignore[no-untyped-def]
    """Send ``pings`` pings one at a time; put the one-hop latencies [s] (RTT / 2) on ``out``."""
    from runtime import keys

    mode, listen, connect = _endpoint_args(topology, port, 1)
    session = _open(kind, mode, listen, connect)
    pub = _publisher(kind, session, keys.data(VEHICLE, PING))
    got = threading.Event()
    t_back = [0]
    if kind == "runtime":
        from runtime.codec import attachment, parse_attachment

        registry, binding = _runtime_bits("sink")
        receive, encode = binding.receive, registry.encoder("demo.Signal")

        def on_pong(sample) -> None:  # type: ignore[no-untyped-def]
            extra = sample.attachment
            header = parse_attachment(extra.to_bytes() if extra is not None else None)
            if receive(PONG, sample.payload.to_bytes(), header[2] if header else None):
                t_back[0] = time.perf_counter_ns()
                got.set()

    else:
        registry = None

        def on_pong(sample) -> None:  # type: ignore[no-untyped-def]
            sample.payload.to_bytes()
            t_back[0] = time.perf_counter_ns()
            got.set()

    sub = session.declare_subscriber(keys.data(VEHICLE, PONG), on_pong)
    from runtime.codec import Registry, attachment

    reference = Registry()
    size = len(reference.encode("demo.Signal", {"value": 0.5}, time.time_ns(), 1))
    bare_payload = reference.encode("demo.Signal", {"value": 0.5}, time.time_ns(), 1)
    ready.put("pinger")
    samples: list[float] = []
    warmup = 200
    misses = 0
    for i in range(pings + warmup):
        got.clear()
        t_ns = time.time_ns()
        started = time.perf_counter_ns()
        if registry is not None:
            data = encode({"value": 0.5}, t_ns, i)
            pub.put(data, attachment=attachment(t_ns, i, t_ns))
        else:
            pub.put(bare_payload)
        if not got.wait(2.0):
            misses += 1  # discovery not finished yet (warm-up) or a lost pong: resend
            continue
        if i >= warmup:
            samples.append((t_back[0] - started) / 2e9)
        if registry is not None and i % 1000 == 0:
            binding.buffers[PONG].latest_before(t_ns + 1)
    out.put({"latency_s": samples, "misses": misses, "payload_bytes": size})
    del sub
    session.close()


def sender(kind: str, topology: str, port: int, messages: int, go, out, profile=None) -> None:  # type: ignore[no-untyped-def]
    """Publish ``messages`` demo.Signal messages as fast as the path allows (under cProfile,
    written to ``profile``, when given)."""
    from runtime import keys
    from runtime.codec import Registry, attachment

    mode, listen, connect = _endpoint_args(topology, port, 1)
    session = _open(kind, mode, listen, connect)
    pub = _publisher(kind, session, keys.data(VEHICLE, PING))
    registry = Registry()
    payload = registry.encode("demo.Signal", {"value": 0.5}, time.time_ns(), 1)
    go.wait(60)
    profiler = cProfile.Profile() if profile else None
    if profiler is not None:
        profiler.enable()
    cpu = time.process_time()
    started = time.perf_counter()
    if kind == "runtime":
        encode, put = registry.encoder("demo.Signal"), pub.put
        for i in range(messages):
            t_ns = time.time_ns()
            put(encode({"value": 0.5}, t_ns, i), attachment=attachment(t_ns, i, t_ns))
    else:
        put = pub.put
        for _ in range(messages):
            put(payload)
    send_s = time.perf_counter() - started
    cpu = time.process_time() - cpu
    if profiler is not None:
        profiler.disable()
        profiler.dump_stats(profile)
    out.put({"send_s": send_s, "send_cpu_us": 1e6 * cpu / messages})
    time.sleep(1.0)
    session.close()


def receiver(kind: str, topology: str, port: int, messages: int, ready, out, profile=None) -> None:  # type: ignore[no-untyped-def]
    """Count ``messages`` messages; report the rate and this process's CPU time per message
    (every thread: Zenoh's and the callback's or the taking thread's) between the first and the
    last; with ``profile``, that thread runs under cProfile (written there)."""
    from runtime import keys

    mode, listen, connect = _endpoint_args(topology, port, 0)
    session = _open(kind, mode, listen, connect)
    done = threading.Event()
    state = {"n": 0, "first": 0.0, "last": 0.0, "cpu0": 0.0, "cpu1": 0.0}
    profiler = cProfile.Profile() if profile else None
    if kind == "runtime":
        import zenoh

        from runtime.process import INBOX_CAPACITY, wire_reader

        _, binding = _runtime_bits("filter")
        take = wire_reader(PING, [binding])
        buffer = binding.buffers[PING]
        fifo = zenoh.handlers.FifoChannel(INBOX_CAPACITY)

        def drain(sub) -> None:  # type: ignore[no-untyped-def]
            n = 0
            while n < messages:
                sample = sub.recv()  # the FIFO is empty: wait for the next one
                while sample is not None:
                    take(sample)
                    n = state["n"] = n + 1
                    now = time.perf_counter()
                    if n == 1:
                        _first(now)
                    state["last"] = now
                    if n % 1000 == 0:  # what a node's step does: keep the latest before now
                        buffer.latest_before(time.time_ns())
                    if n >= messages:
                        _last()
                        return
                    sample = sub.try_recv()

    else:

        def on_data(sample) -> None:  # type: ignore[no-untyped-def]
            sample.payload.to_bytes()
            n = state["n"] = state["n"] + 1
            now = time.perf_counter()
            if n == 1:
                _first(now)
            state["last"] = now
            if n >= messages:
                _last()

    def _first(now: float) -> None:
        state["first"], state["cpu0"] = now, time.process_time()
        if profiler is not None:
            profiler.enable()  # in the callback's thread: cProfile follows the enabling thread

    def _last() -> None:
        state["cpu1"] = time.process_time()
        if profiler is not None:
            profiler.disable()
        done.set()

    if kind == "runtime":
        sub = session.declare_subscriber(keys.data(VEHICLE, PING), fifo)
        taker = threading.Thread(target=drain, args=(sub,), daemon=True)
        taker.start()
    else:
        sub = session.declare_subscriber(keys.data(VEHICLE, PING), on_data)
    ready.put("receiver")
    done.wait(120)
    n = state["n"]
    span = state["last"] - state["first"]
    if profiler is not None and done.is_set():
        profiler.dump_stats(profile)
    out.put(
        {
            "received": n,
            "span_s": span,
            "rate": (n - 1) / span if span > 0 else 0.0,
            "recv_cpu_us": 1e6 * (state["cpu1"] - state["cpu0"]) / max(n - 1, 1),
        }
    )
    del sub
    session.close()


def _router(topology: str, port: int):  # type: ignore[no-untyped-def]
    if topology != "router":
        return None
    from runtime import transport

    return transport.router({}, [f"tcp/127.0.0.1:{port}"])


def latency_round(ctx, kind: str, topology: str, pings: int) -> dict[str, Any]:  # type: ignore[no-untyped-def]
    port = free_port()
    router = _router(topology, port)
    ready, out, done = ctx.Queue(), ctx.Queue(), ctx.Event()
    pong = ctx.Process(target=ponger, args=(kind, topology, port, ready, done))
    pong.start()
    ready.get(timeout=60)
    ping = ctx.Process(target=pinger, args=(kind, topology, port, pings, ready, out))
    ping.start()
    ready.get(timeout=60)
    result = out.get(timeout=600)
    done.set()
    ping.join(10)
    pong.join(10)
    if router is not None:
        router.close()
    return result


def throughput_round(
    ctx, kind: str, topology: str, messages: int, profile: Path | None = None
) -> dict[str, Any]:  # type: ignore[no-untyped-def]
    """One throughput run; with ``profile`` (a folder), both ends run under cProfile and write
    ``<kind>-sender.prof`` and ``<kind>-receiver.prof`` there."""
    port = free_port()
    router = _router(topology, port)
    ready, out, out2, go = ctx.Queue(), ctx.Queue(), ctx.Queue(), ctx.Event()
    files = [
        str(profile / f"{kind}-{end}.prof") if profile else None for end in ("receiver", "sender")
    ]
    recv = ctx.Process(target=receiver, args=(kind, topology, port, messages, ready, out, files[0]))
    recv.start()
    ready.get(timeout=60)
    send = ctx.Process(target=sender, args=(kind, topology, port, messages, go, out2, files[1]))
    send.start()
    time.sleep(1.0)  # let the subscriber's interest reach the publisher
    go.set()
    result = out.get(timeout=300)
    result.update(out2.get(timeout=60))
    send.join(10)
    recv.join(10)
    if router is not None:
        router.close()
    return result


def measure(
    rounds: int, pings: int, messages: int, topology: str, profile: Path | None = None
) -> dict[str, Any]:
    """The measured rounds; with ``profile``, one more throughput round of each path runs
    under cProfile afterwards (its figures are not counted)."""
    ctx = mp.get_context("spawn")
    lat: dict[str, list[float]] = {"bare": [], "runtime": []}
    per_round: list[dict[str, Any]] = []
    rates: dict[str, list[float]] = {"bare": [], "runtime": []}
    cpu: dict[str, list[float]] = {
        "bare_send": [],
        "bare_recv": [],
        "runtime_send": [],
        "runtime_recv": [],
    }
    size = 0
    for r in range(rounds):
        load = load_text()
        say(f"round {r + 1}/{rounds} (load {load})")
        row: dict[str, Any] = {"load": load}
        for kind in ("bare", "runtime"):
            res = latency_round(ctx, kind, topology, pings)
            size = res["payload_bytes"]
            lat[kind].extend(res["latency_s"])
            row[f"{kind}_p50_us"] = 1e6 * pct(res["latency_s"], 50)
            row[f"{kind}_p99_us"] = 1e6 * pct(res["latency_s"], 99)
            thr = throughput_round(ctx, kind, topology, messages)
            if thr["received"] < messages:
                raise RuntimeError(f"{kind}: {thr['received']} of {messages} messages arrived")
            rates[kind].append(thr["rate"])
            row[f"{kind}_rate"] = thr["rate"]
            cpu[f"{kind}_send"].append(thr["send_cpu_us"])
            cpu[f"{kind}_recv"].append(thr["recv_cpu_us"])
        say("  " + ", ".join(f"{k} {v:.1f}" for k, v in row.items() if isinstance(v, float)))
        per_round.append(row)
    if profile is not None:
        profile.mkdir(parents=True, exist_ok=True)
        for kind in ("bare", "runtime"):
            throughput_round(ctx, kind, topology, messages, profile)
    rows = []
    for kind in ("bare", "runtime"):
        rows.append(
            {
                "path": kind,
                "p50_us": 1e6 * pct(lat[kind], 50),
                "p99_us": 1e6 * pct(lat[kind], 99),
                "max_us": 1e6 * max(lat[kind]),
                "rate": median(rates[kind]),
                "send_cpu_us": median(cpu[f"{kind}_send"]),
                "recv_cpu_us": median(cpu[f"{kind}_recv"]),
                "samples": len(lat[kind]),
            }
        )
    ratio = {
        "path": "runtime / bare",
        "p50_us": rows[1]["p50_us"] / rows[0]["p50_us"],
        "p99_us": rows[1]["p99_us"] / rows[0]["p99_us"],
        "max_us": rows[1]["max_us"] / rows[0]["max_us"],
        "rate": rows[1]["rate"] / rows[0]["rate"],
        "send_cpu_us": rows[1]["send_cpu_us"] / rows[0]["send_cpu_us"],
        "recv_cpu_us": rows[1]["recv_cpu_us"] / rows[0]["recv_cpu_us"],
    }
    return {
        "topology": topology,
        "payload_bytes": size,
        "rounds": per_round,
        "pings_per_round": pings,
        "messages_per_round": messages,
        "rows": [*rows, ratio],
        "targets": {
            "p99_ratio<=1.5": ratio["p99_us"] <= 1.5,
            "throughput_ratio>=0.5": ratio["rate"] >= 0.5,
        },
    }


def render(result: dict[str, Any]) -> str:
    where = (
        "router in the parent, two clients" if result["topology"] == "router" else "peer to peer"
    )
    head = (
        f"one publisher, one subscriber, separate processes; topology {result['topology']}"
        f" ({where});"
        f" demo.Signal payload {result['payload_bytes']} bytes;"
        f" {len(result['rounds'])} round(s) of "
        f"{result['pings_per_round']} pings and {result['messages_per_round']} messages; loads per "
        f"round: {', '.join(r['load'] for r in result['rounds'])}"
    )
    cols = [
        ("path", "path"),
        ("p50_us", "one-hop p50 [us]"),
        ("p99_us", "one-hop p99 [us]"),
        ("max_us", "max [us]"),
        ("rate", "throughput [msg/s] (median)"),
        ("send_cpu_us", "sender CPU [us/msg]"),
        ("recv_cpu_us", "receiver CPU [us/msg]"),
    ]
    targets = ", ".join(f"{k}: {'met' if v else 'NOT met'}" for k, v in result["targets"].items())
    return f"{head}\n{table(result['rows'], cols)}\ntargets: {targets}"


def _samples(registry) -> dict[str, tuple[str, dict]]:  # type: ignore[no-untyped-def]
    """One real payload per message type measured: (type, payload)."""
    nav = {"x": 12.5, "y": -3.25, "psi": 0.7853981633974483, "u_r": 0.5, "v_r": -0.01, "r": 0.002}
    stats = {
        "node": "navigation",
        "clock": "lockstep",
        "steps": 5000,
        "rate_hz": 50.0,
        "period_hz": 50.0,
        "jitter_p50_s": 1.2e-5,
        "jitter_p99_s": 8.1e-5,
        "jitter_max_s": 2.2e-4,
        "step_p99_s": 3.3e-5,
        "age_p50_s": 0.02,
        "age_p99_s": 0.04,
        "overruns": 0,
        "rejects": 1,
        "reject_detail": [{"topic": "sensors/position", "reason": "range", "count": 1}],
    }
    return {
        "demo.Signal": ("demo.Signal", {"value": 0.5}),
        "auv.NavState": ("auv.NavState", nav),
        "hil.NodeStats": ("hil.NodeStats", stats),
    }


def _per_call_us(fn, arg, n: int) -> float:  # type: ignore[no-untyped-def]
    """Best of 5 runs of ``n`` calls [us per call]."""
    best = float("inf")
    for _ in range(5):
        started = time.perf_counter()
        for _ in range(n):
            fn(arg)
        best = min(best, (time.perf_counter() - started) / n)
    return 1e6 * best


def codec_costs(n: int = 20_000, profile: Path | None = None) -> list[dict[str, Any]]:
    """Per-message decode and encode costs [us] of the runtime's codec and its alternatives."""
    import msgspec

    from runtime.codec import Registry, Reject

    try:
        import orjson
    except ImportError:
        orjson = None
    registry = Registry()
    rows = []
    profiler = cProfile.Profile() if profile is not None else None
    for label, (type_name, payload) in _samples(registry).items():
        kind = registry.types[type_name]
        data = registry.encode(type_name, payload, time.time_ns(), 7)
        assert not isinstance(registry.decode(type_name, data), Reject)
        message = json.loads(data)
        check = kind.check

        def reference(d: bytes, check=check) -> dict:
            value = json.loads(d)
            check(value, "")
            return value

        def with_orjson(d: bytes, check=check) -> dict:
            value = orjson.loads(d)
            check(value, "")
            return value

        fast = getattr(kind, "fast", None)
        struct = msgspec.json.Decoder(fast).decode if fast is not None else None
        decode = registry.decode

        wire_check = registry.header_checker(type_name)

        def runtime_decode(d: bytes, decode=decode, type_name=type_name) -> Any:
            return decode(type_name, d)

        def runtime_encode(body: dict, encode=registry.encode, type_name=type_name) -> bytes:
            return encode(type_name, body, 1, 7)

        def json_dumps(m: dict) -> bytes:
            return json.dumps(m, separators=(",", ":"), allow_nan=False).encode()

        if profiler is not None:
            profiler.enable()
        row = {
            "type": label,
            "bytes": len(data),
            "json_loads": _per_call_us(json.loads, data, n),
            "runtime": _per_call_us(runtime_decode, data, n),
            "wire_check": _per_call_us(wire_check, data, n) if wire_check else float("nan"),
            "reference": _per_call_us(reference, data, n),
            "orjson_check": _per_call_us(with_orjson, data, n) if orjson else float("nan"),
            "msgspec_struct": _per_call_us(struct, data, n) if struct else float("nan"),
            "json_dumps": _per_call_us(json_dumps, message, n),
            "runtime_encode": _per_call_us(runtime_encode, payload, n),
        }
        if profiler is not None:
            profiler.disable()
        rows.append(row)
    if profiler is not None and profile is not None:
        profile.mkdir(parents=True, exist_ok=True)
        profiler.dump_stats(str(profile / "codec.prof"))
    return rows


def render_codec(rows: list[dict[str, Any]]) -> str:
    cols = [
        ("type", "message"),
        ("bytes", "bytes"),
        ("json_loads", "json.loads alone [us]"),
        ("runtime", "Registry.decode: decode+validate [us]"),
        ("wire_check", "wire reader's check (decode deferred) [us]"),
        ("reference", "json + compiled check (before) [us]"),
        ("orjson_check", "orjson + compiled check [us]"),
        ("msgspec_struct", "msgspec into Struct [us]"),
        ("json_dumps", "json.dumps [us]"),
        ("runtime_encode", "Registry.encode [us]"),
    ]
    return "per-message codec cost (best of 5):\n" + table(rows, cols)


def main() -> int:
    p = parser(__doc__)
    p.add_argument("--rounds", type=int, default=3, help="alternating bare/runtime rounds")
    p.add_argument("--pings", type=int, default=3000, help="pings per round and path")
    p.add_argument("--messages", type=int, default=100_000, help="messages per throughput run")
    p.add_argument("--topology", choices=("router", "peer"), default="router")
    p.add_argument(
        "--profile", type=Path, help="write cProfile files here (codec loop, both throughput ends)"
    )
    args = p.parse_args()
    result = measure(args.rounds, args.pings, args.messages, args.topology, args.profile)
    result["codec"] = codec_costs(profile=args.profile)
    emit(args, result, lambda r: render(r) + "\n\n" + render_codec(r["codec"]))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
