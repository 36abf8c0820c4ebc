"""Real time: the full way-point stack (``hil up waypoints_current --clock realtime --duration
60 --record ...``), then its MCAP: per-node period jitter p50/p99/max and overruns (from
``stats/<node>``), the age of the data behind each thrusters/cmd (the controller's
``age_p50_s``/``age_p99_s``), and CPU share and peak RSS per process (sampled from /proc while
the run goes on; a process of several nodes, e.g. ``plant``, has a row of its own).

    python bench/realtime.py [--duration 60] [--processes config|per-node] [--json]

Jitter is the wake-up lateness of each step against its absolute deadline (the period error):
the tick's deadline plus its process's stagger and the node's phase in its process
(runtime/executors/realtime.py; the phase column, each node's ``phase_s``). Overruns are the
ticks a process skipped because it woke a whole base period or more behind (a stall of the
machine or a step longer than the period), counted for every node that was due in them, over
the whole run.
Each node publishes one stats window per second of run time; the table gives the median over
windows of the p50, the median and the worst window of the p99, and the largest lateness seen.
CPU share is CPU seconds (user + system) per wall second of one core, over a window from 5 s
after the start to 5 s before the end; peak RSS is VmHWM.
"""

from __future__ import annotations

import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

from _common import ROOT, ProcSampler, emit, free_port, load_text, median, parser, say, table

CONFIG = "waypoints_current"
CONTROLLER_PERIOD_S = 1 / 25
PRIORITY = 10
"""``clock.priority`` of the measured runs (BENCHMARKS.md's figures: the stepping threads under
``SCHED_FIFO`` 10; the runtime's default is 0)."""


def read_stats(path: Path) -> tuple[dict[str, list[dict]], dict[str, Any]]:
    """Every stats/<node> message per node, and the recording metadata, from an MCAP file."""
    from mcap.reader import make_reader

    stats: dict[str, list[dict]] = {}
    meta: dict[str, Any] = {}
    with open(path, "rb") as handle:
        reader = make_reader(handle)
        for _, channel, message in reader.iter_messages():
            if channel.topic.startswith("stats/"):
                stats.setdefault(channel.topic[6:], []).append(json.loads(message.data))
        for record in reader.iter_metadata():
            meta[record.name] = dict(record.metadata)
    return stats, meta


def summarize(stats: dict[str, list[dict]]) -> list[dict[str, Any]]:
    rows = []
    for node, windows in stats.items():
        rows.append(
            {
                "node": node,
                "rate_hz": median(w["rate_hz"] for w in windows),
                "period_hz": windows[-1].get("period_hz"),
                "phase_ms": 1e3 * windows[-1].get("phase_s", 0.0),
                "jitter_p50_ms": 1e3 * median(w.get("jitter_p50_s", 0.0) for w in windows),
                "jitter_p99_ms": 1e3 * median(w.get("jitter_p99_s", 0.0) for w in windows),
                "jitter_p99_worst_ms": 1e3 * max(w.get("jitter_p99_s", 0.0) for w in windows),
                "jitter_max_ms": 1e3 * max(w.get("jitter_max_s", 0.0) for w in windows),
                "step_p99_ms": 1e3 * max(w.get("step_p99_s", 0.0) for w in windows),
                "overruns": max(w["overruns"] for w in windows),
                "age_p50_ms": 1e3 * median(w.get("age_p50_s", 0.0) for w in windows),
                "age_p99_ms": 1e3 * median(w.get("age_p99_s", 0.0) for w in windows),
                "age_p99_worst_ms": 1e3 * max(w.get("age_p99_s", 0.0) for w in windows),
                "windows": len(windows),
            }
        )
    return rows


def measure(duration: float, processes: str = "config") -> dict[str, Any]:
    folder = Path(tempfile.mkdtemp(prefix="bench-realtime-"))
    path = folder / "run.mcap"
    port = free_port()
    argv = [sys.executable, "-m", "runtime.cli", "--log-level", "WARNING", "up", CONFIG]
    argv += ["--clock", "realtime", "--duration", f"{duration:g}", "--record", str(path)]
    argv += ["--listen", f"tcp/127.0.0.1:{port}", "--status-period", "3600"]
    argv += ["--processes", processes, "--set", f"clock.priority={PRIORITY}"]
    load_before = load_text()
    say(f"hil up {CONFIG} --clock realtime --duration {duration:g} (load {load_before})")
    started = time.perf_counter()
    popen = subprocess.Popen(
        argv, cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True
    )
    sampler = ProcSampler(popen.pid).start()
    margin = 5.0
    time.sleep(margin)
    sampler.mark()
    window = max(1.0, duration - 2 * margin)
    time.sleep(window)
    load_during = load_text()
    cpu = sampler.stop()
    output, _ = popen.communicate(timeout=duration + 60)
    wall = time.perf_counter() - started
    if popen.returncode != 0:
        raise RuntimeError(f"hil up exited {popen.returncode}:\n{output[-2000:]}")
    stats, meta = read_stats(path)
    rows = summarize(stats)
    for row in rows:
        row.update(cpu.get(row["node"], {}))
    named = {row["node"] for row in rows}
    for name in sorted(set(cpu) - named):  # a process of several nodes, the orchestrator...
        rows.append({"node": name, **cpu[name]})
    controller = next((r for r in rows if r["node"] == "controller"), {})
    age_limit_ms = 1e3 * CONTROLLER_PERIOD_S + 5.0
    nodes = [r for r in rows if "jitter_p99_ms" in r]
    recording = meta.get("recording", {})
    return {
        "config": CONFIG,
        "duration_s": duration,
        "wall_s": wall,
        "mcap": str(path),
        "load_before": load_before,
        "load_during": load_during,
        "recording": {k: recording.get(k) for k in ("messages", "seq_gaps", "missing_at_end")},
        "rows": rows,
        "age_limit_ms": age_limit_ms,
        "targets": {
            "jitter_p99<=1ms (every window)": all(r["jitter_p99_worst_ms"] <= 1.0 for r in nodes),
            "jitter_p99<=1ms (median window)": all(r["jitter_p99_ms"] <= 1.0 for r in nodes),
            "zero_overruns": all(r["overruns"] == 0 for r in nodes),
            f"cmd_age_p99<={age_limit_ms:g}ms (every window)": controller.get(
                "age_p99_worst_ms", 1e9
            )
            <= age_limit_ms,
            f"cmd_age_p99<={age_limit_ms:g}ms (median window)": controller.get("age_p99_ms", 1e9)
            <= age_limit_ms,
        },
    }


def render(result: dict[str, Any]) -> str:
    head = (
        f"{result['config']} in real time for {result['duration_s']:g} s "
        f"(wall {result['wall_s']:.1f} s incl. start-up); "
        f"load before {result['load_before']}, during {result['load_during']};"
        f" recording {result['recording']}"
    )
    cols = [
        ("node", "process"),
        ("rate_hz", "rate [Hz]"),
        ("phase_ms", "phase [ms]"),
        ("jitter_p50_ms", "jitter p50 [ms]"),
        ("jitter_p99_ms", "p99 median win [ms]"),
        ("jitter_p99_worst_ms", "p99 worst win [ms]"),
        ("jitter_max_ms", "max [ms]"),
        ("overruns", "overruns"),
        ("step_p99_ms", "step p99 [ms]"),
        ("age_p50_ms", "age p50 [ms]"),
        ("age_p99_ms", "age p99 median win [ms]"),
        ("age_p99_worst_ms", "age p99 worst [ms]"),
        ("cpu_share", "CPU [cores]"),
        ("peak_rss_mb", "peak RSS [MB]"),
    ]
    targets = ", ".join(f"{k}: {'met' if v else 'NOT met'}" for k, v in result["targets"].items())
    note = (
        "data age behind thrusters/cmd = the controller row's age columns; overruns = ticks a"
        " process skipped, a base period or more behind (a stall or a step over the period)"
    )
    return f"{head}\n{table(result['rows'], cols, 3)}\n{note}\ntargets: {targets}"


def main() -> int:
    p = parser(__doc__)
    p.add_argument("--duration", type=float, default=60.0, help="run time [s] (default 60)")
    p.add_argument(
        "--processes",
        default="config",
        choices=["config", "per-node"],
        help="the stack's process groups (default) or one process per node",
    )
    args = p.parse_args()
    emit(args, measure(args.duration, args.processes), render)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
