"""The three ways to run one stack: in-process, lockstep over Zenoh, real time over Zenoh."""

from __future__ import annotations

import threading
from collections.abc import Callable
from dataclasses import dataclass, field

EXIT_OK = 0
EXIT_MISSION_FAILED = 1
EXIT_CONFIG = 2
EXIT_RUNTIME = 3
EXIT_NETWORK = 4
EXIT_RECORDING = 5
"""The mission ran (and would have exited 0), but its recording is incomplete."""
EXIT_INTERRUPTED = 130


@dataclass
class RunResult:
    """How a run ended: exit code, reason, run time reached [s] and message count."""

    code: int
    reason: str
    t_end: float = 0.0
    messages: int = 0
    details: dict = field(default_factory=dict)


@dataclass
class Watch:
    """What a clock's watcher in ``hil up`` uses of the orchestrator while the run goes on."""

    interrupted: threading.Event
    health: Callable[[], str | None]
    """Why the run must end (a node died and its policy says abort), or None."""
    chores: Callable[[], None]
    """The main loop's chores: queued fault requests, the health topic."""
    set_time: Callable[[float], None]
    """Tell the status line the run time [s]."""

    def verdict(self, t: float) -> tuple[int, str, float] | None:
        """(exit code, reason, ``t``) when the run must end now (interrupted, or a death that
        ends it); else do the chores and return None."""
        if self.interrupted.is_set():
            return EXIT_INTERRUPTED, "interrupted", t
        reason = self.health()
        if reason:
            return EXIT_RUNTIME, reason, t
        self.chores()
        return None
