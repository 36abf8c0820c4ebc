"""The three ways to run one stack: in-process, lockstep over Zenoh, real time over Zenoh."""

from __future__ import annotations

from dataclasses import dataclass, field

EXIT_OK = 0
EXIT_MISSION_FAILED = 1
EXIT_CONFIG = 2
EXIT_RUNTIME = 3
EXIT_NETWORK = 4
EXIT_INTERRUPTED = 130


@dataclass
class RunResult:
    """How a run ended: exit code, reason, run time reached [s] and message count."""

    code: int
    reason: str
    t_end: float = 0.0
    messages: int = 0
    details: dict = field(default_factory=dict)
