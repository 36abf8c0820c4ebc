"""A child process that dies with the process that started it (no orphan outlives ``hil up``).

The orchestrator starts its children in sessions of their own (so a Ctrl-C in the terminal
reaches only the orchestrator, which then stops them in order); a SIGKILL of the orchestrator
would leave them running. So a child binds itself: the parent names its pid in the child's
environment (``env()``), and the child, at the top of its entry point, calls ``bind()``, which
watches that pid with a Linux pidfd (woken the instant the parent exits, no polling; a getppid
poll where pidfds are missing) and, when the parent is gone, sends itself SIGTERM: the child
stops exactly as when the orchestrator stops it (its SIGTERM handler runs its clean shutdown,
a thruster bridge its neutral and disarm). If that clean stop takes longer than ``GRACE_S``,
the child exits hard, so that every child is gone within a second.

A child forked by the fork server (runtime/forkserver.py) has the server for its parent, not
the orchestrator: the server opens a pidfd on the orchestrator while it is still its own parent
(``hand_down``), and the children it forks watch that same pidfd, which names the orchestrator
for as long as it lives whatever happens to its pid.

Not PR_SET_PDEATHSIG: that signal fires when the parent *thread* that forked the child ends,
so a child started from a short-lived worker thread of the orchestrator would be killed while
the orchestrator lives. A process started by hand (``hil node NAME`` from a shell joining an
``--only`` run) has no such variable and is not bound: its shell is not its orchestrator.
"""

from __future__ import annotations

import os
import select
import signal
import threading
import time

ENV = "HIL_ORCHESTRATOR_PID"
"""The environment variable that names the pid a child must not outlive."""

GRACE_S = 0.8
"""Time a child has to stop cleanly after its orchestrator died, before it exits hard [s]:
a real-time node (a thruster bridge among them) stops in about 0.1 s; a lockstep node waiting
for inputs that will never come would otherwise wait out its ``step_timeout``."""

POLL_S = 0.1
"""Period of the getppid check where pidfds are not available [s]."""

EXIT_ORPHANED = 70
"""Exit code of a child that had to exit hard after its orchestrator died."""

_handed: tuple[int, int] | None = None
"""(pid, pidfd) of the orchestrator, opened by the fork server for the children it forks."""


def env() -> dict[str, str]:
    """The environment entries that bind a child to this process (the caller is the parent)."""
    return {ENV: str(os.getpid())}


def bind() -> bool:
    """Stop this process the way SIGTERM stops it once the parent named by ``ENV`` is gone.

    Returns True when bound (the variable was set). The variable is removed from this
    process's environment, so that processes this one starts are not bound to our parent."""
    value = os.environ.pop(ENV, None)
    if not value:
        return False
    parent = int(value)
    if _handed is not None and _handed[0] == parent:
        watch, args = _wait_on, (parent, _handed[1])
    elif hasattr(os, "pidfd_open"):
        watch, args = _pidfd_watch, (parent,)
    else:
        watch, args = _poll_watch, (parent,)
    threading.Thread(target=watch, args=args, name="lifeline", daemon=True).start()
    return True


def hand_down() -> None:
    """In the fork server: open a pidfd on the process named by ``ENV`` (its parent, the
    orchestrator) for the children it will fork (``bind``). An orchestrator already gone, or
    no pidfds here: the children fall back to their own watch, which finds it gone."""
    global _handed
    value = os.environ.get(ENV)
    if not value or not hasattr(os, "pidfd_open"):
        return
    parent = int(value)
    try:
        fd = os.pidfd_open(parent)
    except OSError:
        return
    if os.getppid() == parent:  # the pidfd names our parent, not a process that took its pid
        _handed = (parent, fd)
    else:
        os.close(fd)


def _pidfd_watch(parent: int) -> None:
    """Block on a pidfd of ``parent`` until it exits; the getppid check closes the race of a
    parent that died (and whose pid was reused) before the pidfd was opened."""
    try:
        fd = os.pidfd_open(parent)
    except OSError:  # already gone, or pidfds not allowed here
        if os.getppid() == parent:
            _poll_watch(parent)
            return
        _lost(parent)
        return
    if os.getppid() != parent:
        os.close(fd)
        _lost(parent)
        return
    _wait_on(parent, fd)


def _wait_on(parent: int, fd: int) -> None:
    """Block on the pidfd ``fd`` of ``parent`` until it exits."""
    try:
        poller = select.poll()
        poller.register(fd, select.POLLIN)
        while not poller.poll():
            pass
    finally:
        os.close(fd)
    _lost(parent)


def _poll_watch(parent: int) -> None:
    """Check every POLL_S that ``parent`` is still this process's parent."""
    while os.getppid() == parent:
        time.sleep(POLL_S)
    _lost(parent)


def _lost(parent: int) -> None:
    """The parent is gone: stop as on SIGTERM, and exit hard if that takes too long."""
    os.write(2, f"orchestrator (pid {parent}) is gone: stopping\n".encode())
    os.kill(os.getpid(), signal.SIGTERM)
    time.sleep(GRACE_S)
    os.write(2, f"not stopped within {GRACE_S:g} s of losing the orchestrator: exit\n".encode())
    os._exit(EXIT_ORPHANED)
