"""The live status board of ``hil up``: one line per node with rate, jitter, drops and state.

On a terminal the block is redrawn in place once per period; otherwise (a pipe, a CI log) a
plain block with the run time is printed every ``plain_every`` periods, so the log stays
readable.
"""

from __future__ import annotations

import sys
import threading
from typing import TextIO


class StatusBoard:
    """Latest ``hil.NodeStats`` per node, printed by a background thread."""

    def __init__(
        self, nodes: list[str], period: float = 1.0, out: TextIO | None = None, plain_every: int = 5
    ) -> None:
        self.nodes = list(nodes)
        self.period = period
        self.out = out or sys.stderr
        self.tty = self.out.isatty()
        self.plain_every = plain_every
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
        n = 0
        while not self._stop.wait(self.period):
            n += 1
            if self.tty or n % self.plain_every == 0:
                self.draw()

    def start(self) -> None:
        self._thread = threading.Thread(target=self._loop, name="status", daemon=True)
        self._thread.start()

    def stop(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=2)
        self.draw()
