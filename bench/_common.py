"""Shared plumbing of the bench scripts: machine and load, free ports, bare Zenoh sessions,
a timed orchestrator, percentiles, and the closing table (or ``--json``).

Not part of the test suite. Every script prints its figures last, as a table.
"""

from __future__ import annotations

import argparse
import json
import os
import socket
import statistics
import sys
import tempfile
import time
from collections.abc import Callable, Iterable, Sequence
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]
BENCH = Path(__file__).resolve().parent
if str(BENCH) not in sys.path:
    sys.path.insert(0, str(BENCH))


def load_average() -> tuple[float, float, float]:
    """The 1, 5 and 15 minute load averages (what ``uptime`` prints)."""
    return os.getloadavg()


def load_text() -> str:
    """Load averages as ``uptime`` shows them."""
    one, five, fifteen = load_average()
    return f"{one:.2f}, {five:.2f}, {fifteen:.2f}"


def machine() -> dict[str, Any]:
    """nproc, CPU model and the load averages now."""
    model = "unknown"
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                model = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    return {
        "nproc": os.cpu_count(),
        "cpu": model,
        "python": sys.version.split()[0],
        "load_start": load_text(),
    }


MACHINE_AT_START = machine()
"""The machine and its load when the script started (``emit`` adds the load at the end)."""


def free_port() -> int:
    """A TCP port on 127.0.0.1 that nobody listens on right now."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as sock:
        sock.bind(("127.0.0.1", 0))
        return int(sock.getsockname()[1])


def bare_config(mode: str, listen: str | None = None, connect: str | None = None) -> Any:
    """A bare zenoh.Config: multicast scouting off, explicit loopback endpoints only."""
    import zenoh

    conf: dict[str, Any] = {
        "mode": mode,
        "scouting": {"multicast": {"enabled": False}, "gossip": {"enabled": mode != "client"}},
        "listen": {"endpoints": [listen] if listen else []},
    }
    if connect:
        conf["connect"] = {"endpoints": [connect]}
    return zenoh.Config.from_json5(json.dumps(conf))


def pct(values: Sequence[float], q: float) -> float:
    """The q-th percentile (0..100) of ``values`` (nan when empty)."""
    import numpy as np

    if not len(values):
        return float("nan")
    return float(np.percentile(np.asarray(values, dtype=float), q))


def median(values: Iterable[float]) -> float:
    """Median, nan when empty."""
    items = [v for v in values if v == v]
    return statistics.median(items) if items else float("nan")


def parser(doc: str | None) -> argparse.ArgumentParser:
    """An argument parser with ``--json`` and ``--repeat``."""
    p = argparse.ArgumentParser(description=(doc or "").splitlines()[0])
    p.add_argument("--json", action="store_true", help="print the figures as JSON")
    return p


def fmt(value: Any, digits: int = 2) -> str:
    """A table cell."""
    if value is None:
        return "-"
    if isinstance(value, bool):
        return "yes" if value else "no"
    if isinstance(value, float):
        if value != value:
            return "-"
        if abs(value) >= 1000:
            return f"{value:,.0f}"
        return f"{value:.{digits}f}"
    return str(value)


def table(rows: list[dict[str, Any]], columns: list[tuple[str, str]], digits: int = 2) -> str:
    """A markdown table of ``rows``; ``columns`` are (key, header) pairs."""
    cells = [[fmt(row.get(key), digits) for key, _ in columns] for row in rows]
    heads = [head for _, head in columns]
    widths = [max(len(h), *(len(c[i]) for c in cells)) for i, h in enumerate(heads)]
    out = ["| " + " | ".join(h.ljust(w) for h, w in zip(heads, widths, strict=True)) + " |"]
    out.append("|" + "|".join("-" * (w + 2) for w in widths) + "|")
    for c in cells:
        rest = zip(c[1:], widths[1:], strict=True)
        just = [c[0].ljust(widths[0])] + [v.rjust(w) for v, w in rest]
        out.append("| " + " | ".join(just) + " |")
    return "\n".join(out)


def emit(args: argparse.Namespace, result: dict[str, Any], render: Callable[[dict], str]) -> None:
    """Print the figures last: JSON with ``--json``, else the table."""
    result.setdefault("machine", dict(MACHINE_AT_START))
    result["machine"]["load_end"] = load_text()
    if args.json:
        print(json.dumps(result, indent=1, default=str))
        return
    m = result["machine"]
    print(
        f"\nmachine: {m['nproc']} x {m['cpu']}, Python {m['python']}; "
        f"load average start {m['load_start']}, end {m['load_end']}"
    )
    print(render(result))


def say(*parts: Any) -> None:
    """Progress on stderr, so stdout keeps only the figures."""
    print(*parts, file=sys.stderr, flush=True)


def timed_orchestrator(
    config: str,
    overrides: dict[str, Any],
    clock: str = "lockstep",
    duration: float | None = None,
    record: Path | None = None,
    before_loop: Callable[[Any], None] | None = None,
    profile_dir: Path | None = None,
    after_loop: Callable[[Any], None] | None = None,
) -> dict[str, Any]:
    """Run a stack exactly as ``hil up`` does (real ``hil node`` children) in this process and
    time the clock loop apart from start-up and shutdown.

    ``overrides`` are ``--set`` style keys (``zenoh.listen`` should name a free port).
    ``before_loop(orchestrator)`` runs once every node is ready, just before the run starts.
    With ``profile_dir``, every child runs under cProfile (``<name>.prof``) and the clock loop
    of this process is profiled into ``orchestrator.prof``.
    """
    import cProfile
    import os
    import subprocess

    from runtime import cli
    from runtime import config as config_mod
    from runtime.orchestrator import Orchestrator, UpOptions

    stack = config_mod.load(cli.find_config(config), {"clock.mode": clock, **overrides})
    logs = Path(tempfile.mkdtemp(prefix=f"bench-{stack.name}-"))
    timing: dict[str, float] = {}

    class Timed(Orchestrator):
        def _spawn(self, name: str, argv: list[str]) -> None:
            if profile_dir is None:
                return super()._spawn(name, argv)
            from runtime.orchestrator import Child

            self.log_dir.mkdir(parents=True, exist_ok=True)
            log_path = self.log_dir / f"{name}.log"
            prof = ["-m", "cProfile", "-o", str(profile_dir / f"{name}.prof")]
            with open(log_path, "wb") as out:
                popen = subprocess.Popen(
                    [sys.executable, *prof, "-m", "runtime.cli", *argv],
                    stdout=out,
                    stderr=subprocess.STDOUT,
                    stdin=subprocess.DEVNULL,
                    env=dict(os.environ, PYTHONUNBUFFERED="1"),
                    start_new_session=True,
                )
            self.children[name] = Child(name, popen, log_path)
            return None

        def _lockstep(self):  # type: ignore[no-untyped-def]
            if before_loop is not None:
                before_loop(self)
            profiler = cProfile.Profile() if profile_dir is not None else None
            started = time.perf_counter()
            if profiler is not None:
                profiler.enable()
            try:
                return super()._lockstep()
            finally:
                timing["loop_wall_s"] = time.perf_counter() - started
                if after_loop is not None:
                    after_loop(self)
                if profiler is not None:
                    profiler.disable()
                    profiler.dump_stats(str(profile_dir / "orchestrator.prof"))

        def _realtime(self):  # type: ignore[no-untyped-def]
            if before_loop is not None:
                before_loop(self)
            started = time.perf_counter()
            try:
                return super()._realtime()
            finally:
                timing["loop_wall_s"] = time.perf_counter() - started
                if after_loop is not None:
                    after_loop(self)

    options = UpOptions(
        clock=clock, duration=duration, record=record, status_period=3600.0, log_dir=logs
    )
    orchestrator = Timed(stack, options)
    stack_file = cli.write_resolved(stack, logs)
    started = time.perf_counter()
    result = orchestrator.run(stack_file)
    total = time.perf_counter() - started
    return {
        "code": result.code,
        "reason": result.reason,
        "t_end_s": result.t_end,
        "total_wall_s": total,
        "loop_wall_s": timing.get("loop_wall_s", float("nan")),
        "processes": len(orchestrator.children),
        "orchestrator": orchestrator,
        "logs": str(logs),
    }


CLK_TCK = os.sysconf("SC_CLK_TCK")


def _proc_stat(pid: int) -> tuple[int, float] | None:
    """(parent pid, CPU seconds user + system) of ``pid``, or None when it is gone."""
    try:
        text = Path(f"/proc/{pid}/stat").read_text()
    except OSError:
        return None
    fields = text[text.rindex(")") + 2 :].split()
    return int(fields[1]), (int(fields[11]) + int(fields[12])) / CLK_TCK


def _vm_hwm_kb(pid: int) -> int:
    try:
        for line in Path(f"/proc/{pid}/status").read_text().splitlines():
            if line.startswith("VmHWM:"):
                return int(line.split()[1])
    except OSError:
        pass
    return 0


def _switches(pid: int) -> int:
    """Context switches (voluntary and not) of every live thread of ``pid`` so far."""
    total = 0
    try:
        tasks = os.listdir(f"/proc/{pid}/task")
    except OSError:
        return 0
    for task in tasks:
        try:
            text = Path(f"/proc/{pid}/task/{task}/status").read_text()
        except OSError:
            continue
        total += sum(int(line.split()[1]) for line in text.splitlines() if "ctxt_switches" in line)
    return total


def process_tree(root: int) -> list[int]:
    """``root`` and every process under it."""
    kids: dict[int, list[int]] = {}
    for entry in os.listdir("/proc"):
        if entry.isdigit():
            try:
                text = Path(f"/proc/{entry}/stat").read_text()
            except OSError:
                continue
            parent = int(text[text.rindex(")") + 2 :].split()[1])
            kids.setdefault(parent, []).append(int(entry))
    out, todo = [], [root]
    while todo:
        pid = todo.pop()
        out.append(pid)
        todo.extend(kids.get(pid, []))
    return out


def _label(pid: int) -> str:
    """``node NAME`` (or ``node --process NAME``), ``record`` or the command, from
    /proc/<pid>/cmdline (a forked process's title, ``hil node NAME ...``, runtime/forkserver.py)."""
    try:
        argv = Path(f"/proc/{pid}/cmdline").read_bytes().split(b"\0")
    except OSError:
        return str(pid)
    words = " ".join(a.decode(errors="replace") for a in argv if a).split()
    if "runtime.forkserver" in words:
        return "fork server"
    if any(word.endswith("wakeup_probe.py") for word in words):
        return "host probe"
    for i, word in enumerate(words):
        if word == "node" and i + 1 < len(words):
            if words[i + 1] == "--process" and i + 2 < len(words):
                return words[i + 2]
            return words[i + 1]
        if word == "record":
            return "recorder"
        if word == "up":
            return "orchestrator"
    return " ".join(words[-2:])


class ProcSampler:
    """Samples CPU time, context switches and peak RSS (VmHWM) of ``root`` and its children
    from /proc.

    ``start()`` begins a background thread; ``mark()`` opens the measuring window (CPU shares
    are CPU seconds over wall seconds between ``mark()`` and ``stop()``).
    """

    def __init__(self, root: int, period: float = 0.25, include_root: bool = True) -> None:
        import threading

        self.root = root
        self.period = period
        self.include_root = include_root
        self.first: dict[int, float] = {}
        self.last: dict[int, float] = {}
        self.hwm: dict[int, int] = {}
        self.first_switches: dict[int, int] = {}
        self.last_switches: dict[int, int] = {}
        self.names: dict[int, str] = {}
        self.t_mark = 0.0
        self.t_stop = 0.0
        self._marked = threading.Event()
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._loop, name="proc-sampler", daemon=True)

    def _pids(self) -> list[int]:
        out = process_tree(self.root)
        return out if self.include_root else out[1:]

    def sample(self) -> None:
        for pid in self._pids():
            stat = _proc_stat(pid)
            if stat is None:
                continue
            if pid not in self.names:
                self.names[pid] = "orchestrator" if pid == self.root else _label(pid)
            if self._marked.is_set():
                self.first.setdefault(pid, stat[1])
                self.last[pid] = stat[1]
                switches = _switches(pid)
                self.first_switches.setdefault(pid, switches)
                self.last_switches[pid] = switches
            self.hwm[pid] = max(self.hwm.get(pid, 0), _vm_hwm_kb(pid))

    def _loop(self) -> None:
        while not self._stop.wait(self.period):
            self.sample()

    def start(self) -> ProcSampler:
        self._thread.start()
        return self

    def mark(self) -> None:
        self.t_mark = time.perf_counter()
        self._marked.set()
        self.sample()

    def stop(self) -> dict[str, dict[str, float]]:
        """Per process name: cpu_s, cpu_share (of one core), switches (context switches of its
        threads) and peak_rss_mb, over the window."""
        self.sample()
        self.t_stop = time.perf_counter()
        self._stop.set()
        self._thread.join(2)
        wall = max(1e-9, self.t_stop - self.t_mark)
        out: dict[str, dict[str, float]] = {}
        for pid, name in self.names.items():
            cpu = self.last.get(pid, 0.0) - self.first.get(pid, 0.0)
            row = out.setdefault(
                name, {"cpu_s": 0.0, "cpu_share": 0.0, "switches": 0, "peak_rss_mb": 0.0}
            )
            row["cpu_s"] += cpu
            row["switches"] += self.last_switches.get(pid, 0) - self.first_switches.get(pid, 0)
            row["cpu_share"] += cpu / wall
            row["peak_rss_mb"] = max(row["peak_rss_mb"], self.hwm.get(pid, 0) / 1024)
        return out
