"""Soak: the way-point stack in real time for a long run (``--duration``, 300 s by default;
3600 for the hour), recorded, with every process sampled while it runs.

    python bench/soak.py [--duration 300] [--window 60] [--sample 5] [--priority N]
                         [--profile DIR] [--json]

Every ``--sample`` seconds: per process (orchestrator, recorder, each node group) the resident
set (VmRSS), open file descriptors and threads, from /proc; and the recorder's queue (messages
waiting for its writer, which it reports on its acknowledgement key every 5 s). After the run,
from the MCAP file: seq gaps over every topic, the nodes' period jitter per ``--window`` (the
median over the window's 1 s ``stats/<node>`` p99 figures, worst node) beside what else the
machine did in the window (CPU stolen by the hypervisor, CPU of processes outside the run, and
the host's own floor: the same figure of a process beside the run that waits for 50 Hz
deadlines as the nodes do, ``tests/wakeup_probe.py``), and the file's size per hour. Targets:
RSS growth under 5 % after the first minute, zero seq gaps, the jitter of the last window
within 20 % of the first's.

The mission's ``timeout`` is set past ``--duration`` so that the run lasts the whole duration.
``--profile DIR`` runs every child under cProfile (``DIR/<process>.prof``).
"""

from __future__ import annotations

import importlib.util
import json
import os
import tempfile
import threading
import time
from pathlib import Path
from typing import Any

from _common import (
    CLK_TCK,
    ROOT,
    _label,
    _proc_stat,
    emit,
    fmt,
    free_port,
    load_text,
    median,
    parser,
    process_tree,
    say,
    table,
    timed_orchestrator,
)


def _wakeup_probe() -> type:
    """The host probe the timing tests run beside (tests/wakeup_probe.py), loaded by its path:
    tests/ on sys.path would shadow the project's packages with the tests' folders."""
    path = ROOT / "tests" / "wakeup_probe.py"
    spec = importlib.util.spec_from_file_location("wakeup_probe", path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module.WakeupProbe


CONFIG = "waypoints_current"
PROBE_PERIOD_S = 0.02
"""The host probe's period [s]: the plant's and the navigation's 50 Hz."""
WARM_S = 60.0
"""RSS growth is measured from this long after the start [s]: imports, buffers and caches
settle in the first minute."""


def _status(pid: int) -> dict[str, int]:
    """VmRSS [kB] and Threads of ``pid`` from /proc/<pid>/status."""
    out = {"rss_kb": 0, "threads": 0}
    try:
        for line in Path(f"/proc/{pid}/status").read_text().splitlines():
            if line.startswith("VmRSS:"):
                out["rss_kb"] = int(line.split()[1])
            elif line.startswith("Threads:"):
                out["threads"] = int(line.split()[1])
    except OSError:
        pass
    return out


def _machine_cpu() -> tuple[float, float]:
    """The machine's busy CPU (all but idle, iowait and steal) and stolen CPU since boot [s]."""
    fields = [int(v) for v in Path("/proc/stat").read_text().split("\n", 1)[0].split()[1:9]]
    user, nice, system, _idle, _iowait, irq, softirq, steal = fields
    return (user + nice + system + irq + softirq) / CLK_TCK, steal / CLK_TCK


class Series:
    """One process's samples, kept as running figures so that the bench's own process (the
    orchestrator's) does not grow with the run: RSS after the first minute and now, open files
    and threads (min, max), and RSS at the end of every minute."""

    def __init__(self, name: str) -> None:
        self.name = name
        self.first: tuple[float, int] | None = None
        self.warm: tuple[float, int] | None = None
        self.last = (0.0, 0)
        self.files = self.threads = (0, 0)
        self.files_end = 0
        self.per_minute: dict[int, int] = {}

    def add(self, t: float, since_start: float, rss_kb: int, files: int, threads: int) -> None:
        if self.first is None:
            self.first, self.files, self.threads = (t, rss_kb), (files, files), (threads, threads)
        if self.warm is None and since_start >= WARM_S:
            self.warm = (t, rss_kb)
        self.last, self.files_end = (t, rss_kb), files
        self.files = (min(self.files[0], files), max(self.files[1], files))
        self.threads = (min(self.threads[0], threads), max(self.threads[1], threads))
        self.per_minute[int(since_start // 60)] = rss_kb

    def row(self) -> dict[str, Any]:
        """RSS after the first minute and at the end, growth, files and threads."""
        first = self.warm or self.first or self.last
        span_h = max(1e-9, (self.last[0] - first[0]) / 3600)
        growth = (self.last[1] - first[1]) / max(1, first[1])
        return {
            "process": self.name,
            "rss_warm_mb": first[1] / 1024,
            "rss_end_mb": self.last[1] / 1024,
            "rss_growth_pct": 100 * growth,
            "rss_growth_pct_per_h": 100 * growth / span_h,
            "files_min": self.files[0],
            "files_max": self.files[1],
            "files_end": self.files_end,
            "threads_min": self.threads[0],
            "threads_max": self.threads[1],
            "rss_mb_per_minute": [round(kb / 1024, 2) for _, kb in sorted(self.per_minute.items())],
        }


class Sampler:
    """Samples every process of the run (RSS, open files, threads) every ``period`` s."""

    def __init__(self, root: int, period: float) -> None:
        self.root, self.period = root, period
        self.series: dict[int, Series] = {}
        self.queue_max = -1
        self.queue_last: int | None = None
        self.queue_reports = 0
        self.host: list[tuple[float, float, float, float]] = []
        """(s since the start, the machine's busy and stolen CPU [s], the run's CPU [s]) at
        every sample once the run started: what else the machine did in each window."""
        self.t0 = time.monotonic()
        self.t_start: float | None = None
        """When the run started [s after t0]: RSS growth counts from a minute after it."""
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._loop, name="soak-sampler", daemon=True)

    def _loop(self) -> None:
        while not self._stop.wait(self.period):
            t = time.monotonic() - self.t0
            since_start = t - (self.t_start if self.t_start is not None else t)
            busy, stolen = _machine_cpu()
            run_cpu = 0.0
            for pid in process_tree(self.root):
                try:
                    files = len(os.listdir(f"/proc/{pid}/fd"))
                except OSError:
                    continue
                series = self.series.get(pid)
                if series is None:
                    name = "orchestrator" if pid == self.root else _label(pid)
                    series = self.series[pid] = Series(name)
                status = _status(pid)
                series.add(t, since_start, status["rss_kb"], files, status["threads"])
                run_cpu += (_proc_stat(pid) or (0, 0.0))[1]
            if self.t_start is not None:
                self.host.append((since_start, busy, stolen, run_cpu))

    def host_load(self, start: float, end: float) -> dict[str, float | None]:
        """Between ``start`` and ``end`` [s since the start]: CPU stolen by the hypervisor and
        used by processes outside the run, in cores (2.0: both cores of this machine)."""
        inside = [h for h in self.host if start <= h[0] <= end]
        if len(inside) < 2:
            return {"steal_cores": None, "other_cores": None}
        (t0, busy0, steal0, run0), (t1, busy1, steal1, run1) = inside[0], inside[-1]
        wall = max(1e-9, t1 - t0)
        return {
            "steal_cores": (steal1 - steal0) / wall,
            "other_cores": max(0.0, (busy1 - busy0) - (run1 - run0)) / wall,
        }

    def on_queue(self, sample: Any) -> None:
        try:
            report = json.loads(sample.payload.to_bytes())
        except ValueError:
            return
        if "queue" in report:
            self.queue_last = int(report["queue"])
            self.queue_max = max(self.queue_max, self.queue_last)
            self.queue_reports += 1

    def start(self) -> Sampler:
        self._thread.start()
        return self

    def stop(self) -> None:
        self._stop.set()
        self._thread.join(5)

    def processes(self) -> list[dict[str, Any]]:
        """A row per process of the run (not the helpers a profiled run starts, nor the host
        probe)."""
        rows = [
            s.row()
            for s in self.series.values()
            if not (s.name.startswith(("-m cProfile", "python")) and "hil" not in s.name)
            and s.name != "host probe"
        ]
        return sorted(rows, key=lambda r: r["process"])


def from_file(path: Path, window_s: float) -> dict[str, Any]:
    """Seq gaps per topic, jitter per window (worst node) and the file's size, from the MCAP."""
    from runtime.check import collect, read_run
    from runtime.mcap_log import read_messages

    figures = collect(read_run(path, validate=False))
    gaps = {t: f["seq_gaps"] for t, f in figures["topics"].items() if f["seq_gaps"]}
    epoch = figures["run"]["epoch_ns"] or 0
    per_window: dict[int, dict[str, list[float]]] = {}
    for m in read_messages(path):
        if not m.topic.startswith("stats/"):
            continue
        stats = json.loads(m.data)
        k = int((m.publish_time - epoch) / 1e9 // window_s)
        per_window.setdefault(k, {}).setdefault(stats["node"], []).append(
            1e3 * stats.get("jitter_p99_s", 0.0)
        )
    windows = []
    for k in sorted(per_window):
        nodes = {node: median(v) for node, v in per_window[k].items()}
        worst = max(nodes, key=nodes.get)
        windows.append({"window": k, "from_s": k * window_s, "jitter_p99_ms": nodes[worst],
                        "node": worst})  # fmt: skip
    full = [w for w in windows if (w["window"] + 1) * window_s <= figures["run"]["duration_s"] + 1]
    return {
        "messages": figures["run"]["messages"],
        "duration_s": figures["run"]["duration_s"],
        "seq_gaps": gaps,
        "windows": full or windows,
        "bytes": path.stat().st_size,
        "epoch_ns": epoch,
        "complete": figures["run"]["summary"] and not figures["run"]["truncated"],
    }


def floor_per_window(seconds: dict[int, float], window_s: float) -> dict[int, float]:
    """The host probe's figure per window, as the nodes' is taken: the median of its seconds'
    p99 lateness (``WakeupProbe.p99_per_second`` [s]) over the window (window index -> ms)."""
    per_window: dict[int, list[float]] = {}
    for second, p99 in seconds.items():
        per_window.setdefault(int(second // window_s), []).append(1e3 * p99)
    return {k: median(v) for k, v in per_window.items()}


def rank_correlation(x: list[float], y: list[float]) -> float | None:
    """Spearman's rank correlation of ``x`` and ``y`` (None for fewer than three pairs or a
    missing value): 1 when one rises wherever the other does."""
    import numpy as np

    if len(x) < 3 or any(v is None for v in (*x, *y)):
        return None
    rx, ry = (np.argsort(np.argsort(np.asarray(v, dtype=float))) for v in (x, y))
    return float(np.corrcoef(rx, ry)[0, 1])


def follows(windows: list[dict[str, Any]]) -> dict[str, float | None]:
    """What the windows' jitter follows: the host's floor in the same windows, or the run's
    age (the window's index). A run that degrades as it ages rises with the second whatever
    the host does; on a shared host it rises and falls with the floor."""
    jitter = [w["jitter_p99_ms"] for w in windows]
    return {
        "host_floor": rank_correlation(jitter, [w.get("floor_p99_ms") for w in windows]),
        "age": rank_correlation(jitter, [float(w["window"]) for w in windows]),
    }


def measure(
    duration: float, window: float, period: float, profile: Path | None, priority: int | None
) -> dict:
    folder = Path(tempfile.mkdtemp(prefix="soak-"))
    record = folder / "soak.mcap"
    port = free_port()
    overrides = {
        "zenoh.listen": [f"tcp/127.0.0.1:{port}"],
        "nodes.supervisor.timeout": duration + 30,
    }
    if priority is not None:
        overrides["clock.priority"] = priority
    sampler = Sampler(os.getpid(), period).start()
    subs: list[Any] = []

    def before_loop(orchestrator: Any) -> None:
        from runtime import keys

        key = keys.ack(orchestrator.vehicle, "recorder")
        subs.append(orchestrator.session.declare_subscriber(key, sampler.on_queue))
        sampler.t_start = time.monotonic() - sampler.t0

    def after_loop(orchestrator: Any) -> None:
        """Undeclare the callback while its session is open (also on Ctrl-C): a callback
        subscriber left to the session's close can hang the interpreter's exit."""
        while subs:
            subs.pop().undeclare()

    if profile is not None:
        profile.mkdir(parents=True, exist_ok=True)
    load_before = load_text()
    say(
        f"soak: {CONFIG} in real time for {duration:g} s, recorded to {record} (load {load_before})"
    )
    from runtime.cli import find_config
    from runtime.config import load

    clock = load(find_config(CONFIG), overrides).config["clock"]
    with _wakeup_probe()(PROBE_PERIOD_S, clock["spin"], clock["priority"]) as probe:
        run = timed_orchestrator(CONFIG, overrides, clock="realtime", duration=duration,
                                 record=record, before_loop=before_loop,
                                 after_loop=after_loop, profile_dir=profile)  # fmt: skip
    sampler.stop()
    recorded = from_file(record, window)
    floor = floor_per_window(probe.p99_per_second(recorded["epoch_ns"]), window)
    rows = sampler.processes()
    windows = recorded["windows"]
    for w in windows:
        w.update(sampler.host_load(w["from_s"], w["from_s"] + window))
        w["floor_p99_ms"] = floor.get(w["window"])
    drift = windows[-1]["jitter_p99_ms"] / windows[0]["jitter_p99_ms"] - 1 if windows else None
    hours = max(1e-9, (recorded["duration_s"] or duration) / 3600)
    return {
        "config": CONFIG,
        "duration_s": duration,
        "priority": priority,
        "exit": run["code"],
        "reason": run["reason"],
        "wall_s": run["total_wall_s"],
        "load_before": load_before,
        "load_end": load_text(),
        "mcap": str(record),
        "messages": recorded["messages"],
        "complete": recorded["complete"],
        "seq_gaps": recorded["seq_gaps"],
        "bytes_per_hour": recorded["bytes"] / hours,
        "queue_max": sampler.queue_max if sampler.queue_reports else None,
        "queue_last": sampler.queue_last,
        "queue_samples": sampler.queue_reports,
        "processes": rows,
        "windows": windows,
        "window_s": window,
        "jitter_drift": drift,
        "jitter_follows": follows(windows),
        "targets": {
            "rss_growth<5% after the first minute": all(r["rss_growth_pct"] < 5 for r in rows),
            "zero seq gaps": not recorded["seq_gaps"],
            "last window jitter within 20% of the first": drift is not None and drift <= 0.2,
        },
    }


def render(result: dict[str, Any]) -> str:
    head = (
        f"{result['config']} in real time for {result['duration_s']:g} s "
        f"(clock.priority {'of the stack' if result['priority'] is None else result['priority']}) "
        f"(exit {result['exit']}: {result['reason']}; wall {result['wall_s']:.0f} s); load "
        f"before {result['load_before']}, end {result['load_end']}\n"
        f"recorded {result['messages']:,} messages, complete {result['complete']}, "
        f"{result['bytes_per_hour'] / 1e6:.1f} MB per hour; seq gaps {result['seq_gaps'] or 0}; "
        f"recorder queue max {result['queue_max']} (last {result['queue_last']}, "
        f"{result['queue_samples']} reports)"
    )
    procs = table(result["processes"], [
        ("process", "process"), ("rss_warm_mb", "RSS at 1 min [MB]"),
        ("rss_end_mb", "RSS at end [MB]"), ("rss_growth_pct", "growth [%]"),
        ("rss_growth_pct_per_h", "growth [%/h]"), ("files_min", "fds min"),
        ("files_max", "fds max"), ("threads_min", "threads min"), ("threads_max", "threads max"),
    ], 2)  # fmt: skip
    wins = table(result["windows"], [
        ("from_s", "window from [s]"), ("jitter_p99_ms", "jitter p99 [ms]"), ("node", "worst node"),
        ("floor_p99_ms", "host floor [ms]"), ("steal_cores", "stolen [cores]"),
        ("other_cores", "others [cores]"),
    ], 3)  # fmt: skip
    drift = result["jitter_drift"]
    targets = ", ".join(f"{k}: {'met' if v else 'NOT met'}" for k, v in result["targets"].items())
    ends = result["windows"][:: max(1, len(result["windows"]) - 1)]
    floors = " -> ".join(fmt(w.get("floor_p99_ms"), 3) for w in ends)
    return (
        f"{head}\n{procs}\n\njitter per {result['window_s']:g} s window (median of the 1 s "
        f"p99, worst node; the host floor the same figure of the host probe):\n{wins}\n"
        f"last window against the first: {'-' if drift is None else f'{100 * drift:+.1f} %'} "
        f"(the host floor {floors} ms)\nthe windows' jitter against the host floor: rank "
        f"correlation {fmt(result['jitter_follows']['host_floor'])}; against the run's age: "
        f"{fmt(result['jitter_follows']['age'])}\ntargets: {targets}"
    )


def main() -> int:
    p = parser(__doc__)
    p.add_argument("--duration", type=float, default=300.0, help="run time [s] (default 300)")
    p.add_argument("--window", type=float, help="jitter window [s] (default: min(300, D/5))")
    p.add_argument("--sample", type=float, default=5.0, help="sampling period [s] (default 5)")
    p.add_argument("--profile", type=Path, metavar="DIR", help="cProfile every child into DIR")
    p.add_argument(
        "--priority", type=int, metavar="N", help="clock.priority N: nodes step under SCHED_FIFO"
    )
    args = p.parse_args()
    window = args.window or min(300.0, args.duration / 5)
    emit(args, measure(args.duration, window, args.sample, args.profile, args.priority), render)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
