"""The live status board of ``hil up``: one line per node with rate, jitter, drops and state.

On a terminal the block is redrawn in place once per period; otherwise (a pipe, a CI log) one
plain line sums it up at each tenth of the run (or every ``PLAIN_PERIOD_S`` of wall time when
the run has no duration; runtime/progress.py), so the log stays readable, and the whole block
is printed once at the end.
"""

from __future__ import annotations

import sys
import threading
from typing import TextIO

from runtime.progress import Pace


class StatusBoard:
    """Latest ``hil.NodeStats`` per node, printed by a background thread."""

    def __init__(
        self,
        nodes: list[str],
        period: float = 1.0,
        out: TextIO | None = None,
        duration: float | None = None,
    ) -> None:
        self.nodes = list(nodes)
        self.period = period
        self.out = out or sys.stderr
        self.tty = self.out.isatty()
        self.duration = duration
        self.pace = Pace(duration)
        self.stats: dict[str, dict] = {}
        self.states: dict[str, str] = dict.fromkeys(nodes, "starting")
        self.sim_time = 0.0
        self.notes: dict[str, str] = {}
        """Lines under the nodes' (the recording's trouble), by what they are about."""
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._drawn = 0

    def update(self, stats: dict) -> None:
        self.stats[stats["node"]] = stats

    def set_state(self, node: str, state: str) -> None:
        if node in self.states:
            self.states[node] = state

    def lines(self) -> list[str]:
        """The board as text, one line per node after a header."""
        out = [f"t = {self.sim_time:9.2f} s"]
        for name in self.nodes:
            s = self.stats.get(name)
            state = self.states.get(name, "?")
            if s is None:
                out.append(f"  {name:<12} {state:<8}")
                continue
            out.append(
                f"  {name:<12} {state:<8} {s['rate_hz']:7.2f}/{s.get('period_hz', 0):g} Hz"
                f"  jitter p99 {1e3 * s.get('jitter_p99_s', 0.0):6.2f} ms"
                f"  overruns {s['overruns']:<4} drops {s['rejects']}"
            )
        out += [f"  {name:<12} {note}" for name, note in list(self.notes.items())]
        return out

    def summary(self) -> str:
        """The board as one plain line: run time, node states (the names of those not alive),
        the worst jitter, and overruns and drops summed over the nodes."""
        end = f" / {self.duration:g}" if self.duration else ""
        states: dict[str, list[str]] = {}
        for name in self.nodes:
            states.setdefault(self.states.get(name, "?"), []).append(name)
        said = [
            f"{len(names)} {state}" + ("" if state == "alive" else f" ({', '.join(names)})")
            for state, names in states.items()
        ]
        stats = [(name, self.stats[name]) for name in self.nodes if name in self.stats]
        line = f"t = {self.sim_time:.2f}{end} s: {', '.join(said)}"
        if stats:
            worst, most = max(stats, key=lambda item: item[1].get("jitter_p99_s", 0.0))
            line += (
                f"; jitter p99 up to {1e3 * most.get('jitter_p99_s', 0.0):.2f} ms ({worst})"
                f"; overruns {sum(one['overruns'] for _, one in stats)}"
                f", drops {sum(one['rejects'] for _, one in stats)}"
            )
        return line

    def draw(self) -> None:
        lines = self.lines()
        if self.tty:
            if self._drawn:
                self.out.write(f"\x1b[{self._drawn}F")
            self.out.write("".join(f"\x1b[2K{line}\n" for line in lines))
            self._drawn = len(lines)
        else:
            self.out.write("\n".join(lines) + "\n")
        self.out.flush()

    def _loop(self) -> None:
        while not self._stop.wait(self.period):
            if self.tty:
                self.draw()
            elif self.pace.due(self.sim_time):
                self.out.write(self.summary() + "\n")
                self.out.flush()

    def start(self) -> None:
        self._thread = threading.Thread(target=self._loop, name="status", daemon=True)
        self._thread.start()

    def stop(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=2)
        self.draw()
