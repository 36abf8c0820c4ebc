"""Progress of a long command (``hil sim``, ``hil up``, ``hil campaign``), for a person or a log.

On a terminal a command redraws its progress in place, as often as it has news. On a pipe or in
a file a redrawn line becomes one line of hundreds of carriage returns, so there the command
writes one plain line at each tenth of the way (when it knows where the end is) or every
``PLAIN_PERIOD_S`` seconds of wall time (when it does not): a log of any run reads as about
ten lines. ``Pace`` says when a plain line is due; ``ProgressLine`` is the one-line display
built on it.
"""

from __future__ import annotations

import math
import sys
import time
from collections.abc import Callable
from typing import TextIO

PLAIN_STEPS = 10
"""Plain lines over a run whose end is known: one at each tenth of the way."""

PLAIN_PERIOD_S = 10.0
"""Plain lines over a run whose end is not known: one every this many seconds of wall time."""


class Pace:
    """When the next plain progress line is due.

    With a ``total``, a line is due each time ``done`` passes another of ``steps`` equal parts
    of it (one line, however many parts a single update passes); without, once ``period``
    seconds of ``clock`` have gone by since the last line.
    """

    def __init__(
        self,
        total: float | None,
        period: float = PLAIN_PERIOD_S,
        steps: int = PLAIN_STEPS,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        self.total = total if total else None
        self.period = period
        self.steps = steps
        self.clock = clock
        self.shown = 0
        """Parts of ``total`` passed at the last line (with a total)."""
        self.last = clock()
        """``clock`` at the last line (without a total), or at the start."""

    def part(self, done: float) -> int:
        """How many whole parts of the total ``done`` has passed (rounding slack allowed)."""
        assert self.total is not None
        return min(self.steps, math.floor(done / self.total * self.steps + 1e-9))

    def due(self, done: float) -> bool:
        """True when a plain line is due at ``done``; the line is then counted as shown."""
        if self.total is not None:
            part = self.part(done)
            if part > self.shown:
                self.shown = part
                return True
            return False
        now = self.clock()
        if now - self.last >= self.period:
            self.last = now
            return True
        return False

    def finished(self, done: float) -> bool:
        """True when the last line should still be written at the end (``done`` is further
        than the last line said, or nothing was said)."""
        if self.total is not None:
            return self.part(done) > self.shown or self.shown == 0
        return True


class ProgressLine:
    """One line of progress on ``stream``: redrawn after a carriage return on a terminal, a
    plain line when ``Pace`` says so anywhere else (a pipe, a file, a CI log)."""

    def __init__(
        self,
        total: float | None,
        stream: TextIO | None = None,
        period: float = PLAIN_PERIOD_S,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        self.stream = stream or sys.stderr
        self.tty = self.stream.isatty()
        self.pace = Pace(total, period, clock=clock)

    def update(self, done: float, text: str) -> None:
        """Where the command stands: ``done`` (in the total's unit), described by ``text``."""
        if self.tty:
            print(f"\r{text}", end="", file=self.stream, flush=True)
        elif self.pace.due(done):
            print(text, file=self.stream, flush=True)

    def close(self, done: float | None = None, text: str | None = None) -> None:
        """End the display: a terminal's line is ended; elsewhere ``text`` (where the command
        ended, at ``done``) is the last plain line unless the last one already said as much."""
        if self.tty:
            print(file=self.stream, flush=True)
        elif text is not None and done is not None and self.pace.finished(done):
            print(text, file=self.stream, flush=True)
