"""Failures a user can meet, each one sentence and an exit code; anything else is a bug.

``hil``'s ``main()`` turns these (and config errors, unreadable run files, Zenoh errors that
escaped classification) into one line on stderr and the documented exit code via
``explain``; a traceback is printed only with ``--debug`` or ``HIL_DEBUG=1``.
"""

from __future__ import annotations

import errno
import re
import struct
from pathlib import Path

from runtime.config import ConfigError
from runtime.executors import EXIT_CONFIG, EXIT_MISSION_FAILED, EXIT_NETWORK, EXIT_RUNTIME

MCAP_MAGIC = b"\x89MCAP0\r\n"
"""The eight bytes every MCAP file starts with."""


class HilError(Exception):
    """A failure the user can fix, with the exit code it maps to."""

    code = EXIT_RUNTIME

    def __init__(self, message: str, code: int | None = None) -> None:
        super().__init__(message)
        if code is not None:
            self.code = code


class NetworkError(HilError):
    """An endpoint that cannot be bound or a router that cannot be reached."""

    code = EXIT_NETWORK


class NoClock(HilError, TimeoutError):
    """No orchestrator answered for the run's clock: it is not running, or it gave up."""


class UnreadableRun(HilError, ValueError):
    """The input is not an MCAP file at all (no magic, no header), or is missing."""

    code = EXIT_MISSION_FAILED


def require_mcap(path: Path) -> None:
    """Raise UnreadableRun unless ``path`` is a file that starts with the MCAP magic."""
    try:
        with open(path, "rb") as stream:
            head = stream.read(len(MCAP_MAGIC))
    except FileNotFoundError:
        raise UnreadableRun(f"{path}: no such file") from None
    except OSError as error:
        raise UnreadableRun(f"{path}: {error.strerror}") from None
    if head != MCAP_MAGIC:
        raise UnreadableRun(f"{path}: not an MCAP file (no MCAP magic)")


_RUST_LOCATION = re.compile(r"\s+at \S+\.rs:\d+\.?")


def zenoh_text(error: BaseException) -> str:
    """Zenoh's message without the Rust source locations it appends."""
    return _RUST_LOCATION.sub("", str(error)).strip()


def explain(error: BaseException) -> tuple[int, str] | None:
    """The exit code and one-line message for a failure a user can meet; None for a bug."""
    from mcap.exceptions import McapError

    if isinstance(error, HilError):
        return error.code, str(error)
    if isinstance(error, ConfigError):
        return EXIT_CONFIG, f"config error: {error}"
    if isinstance(error, (McapError, EOFError, struct.error)):
        return EXIT_MISSION_FAILED, f"unreadable run file ({type(error).__name__}: {error})"
    if type(error).__name__ == "ZError":
        return EXIT_RUNTIME, f"zenoh: {zenoh_text(error)}"
    if isinstance(error, OSError) and (
        error.errno == errno.EADDRINUSE or "address already in use" in str(error).lower()
    ):
        return EXIT_NETWORK, f"{error} (another program holds that port: pick another)"
    if isinstance(error, OSError) and error.filename is not None:
        return EXIT_CONFIG, f"{error.filename}: {error.strerror}"
    return None
