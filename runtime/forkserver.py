"""The processes of a run, forked from one that has imported what they all import.

Every node process and the recorder would otherwise be a fresh interpreter that imports numpy,
zenoh, PyYAML and the runtime before it does anything: about 0.3 s of CPU each (bench/startup.py),
paid by every process of every ``hil up``. So ``hil up`` starts one fork server
(``python -m runtime.forkserver MODULE...``) before its own Zenoh session; the server imports
those modules once and forks a child for each process the orchestrator asks for. The child
becomes ``hil ARGV`` as ``python -m runtime.cli ARGV`` would run it: a session of its own, its
log file on stdout and stderr, the environment it was given, its command line as its title
(what ``ps`` and ``top`` show), and its exit code reported back.

Forking is safe because the server runs one thread and never opens a Zenoh session (it checks
the first at start). It reaps its children and reports each exit to the orchestrator, which
holds a ``Forked`` handle for each (the part of ``subprocess.Popen`` it uses). A child is bound
to the orchestrator by the lifeline through a pidfd the server opened on it (runtime/lifeline.py).
"""

from __future__ import annotations

import gc
import importlib
import io
import json
import logging
import os
import runpy
import select
import signal
import subprocess
import sys
import threading
from collections.abc import Iterable
from pathlib import Path
from typing import Any

import setproctitle

from runtime import lifeline

log = logging.getLogger("hil.up")

PRELOAD = (
    "numpy",
    "zenoh",
    "yaml",
    "runtime.config",
    "runtime.errors",
    "runtime.progress",
    "runtime.scenarios",
    "runtime.executors.dispatch",
)
"""What every process of a run imports (``runtime.cli``'s imports, not itself: the child runs
it as ``__main__``); the orchestrator adds its stack's node types."""

SERVED = ("runtime", "nodes")
"""The packages whose modules the server may preload: this project's, known to start no
thread at import (a user's module is imported by the child that needs it)."""

SPAWN_TIMEOUT_S = 60.0
"""How long a request waits for the server's answer [s]: its imports come first (about 0.4 s
of CPU; more on a loaded host)."""


# --- the server (its own process) ---
def serve(modules: Iterable[str]) -> int:
    """Preload ``modules``, then fork a child for each request line on stdin until it closes
    and every child has been reaped; each fork and each exit is a line on stdout."""
    for name in (*PRELOAD, *modules):
        if name.split(".")[0] in SERVED or name in PRELOAD:
            try:
                importlib.import_module(name)
            except Exception as error:  # the child that needs it says why, in its own log
                print(f"fork server: not preloaded: {name}: {error}", file=sys.stderr)
    threads = len(os.listdir("/proc/self/task"))
    if threads > 1:
        print(f"fork server: {threads} threads after the imports: cannot fork", file=sys.stderr)
        return 1
    gc.freeze()  # what the imports made: never collected, so a child's GC leaves it unshared
    setproctitle.setproctitle(setproctitle.getproctitle())  # finds argv now, while the C
    wake_r, wake_w = os.pipe2(os.O_NONBLOCK | os.O_CLOEXEC)  # environ is the one it started with
    signal.set_wakeup_fd(wake_w)
    signal.signal(signal.SIGCHLD, lambda signum, frame: None)
    requests, replies = sys.stdin.fileno(), sys.stdout.fileno()
    poller = select.poll()
    poller.register(requests, select.POLLIN)
    poller.register(wake_r, select.POLLIN)
    pending, children, open_ = b"", set(), True
    while open_ or children:
        for fd, _ in poller.poll():
            if fd == wake_r:
                os.read(wake_r, 4096)
                continue
            chunk = os.read(requests, 65536)
            if not chunk:
                open_ = False
                poller.unregister(requests)
            pending += chunk
            *lines, pending = pending.split(b"\n")
            for line in lines:
                pid = os.fork()
                if pid == 0:
                    os.close(wake_r)  # stdin and stdout: become() puts others in their place
                    os.close(wake_w)
                    become(json.loads(line))  # raises SystemExit: the child never returns here
                children.add(pid)
                _say(replies, {"pid": pid})
        while children:
            pid, status = os.waitpid(-1, os.WNOHANG)
            if pid == 0:
                break
            children.discard(pid)
            _say(replies, {"exit": pid, "code": os.waitstatus_to_exitcode(status)})
    return 0


def _say(fd: int, message: dict) -> None:
    """A line to the orchestrator; none once it is gone (its children still get reaped)."""
    try:
        os.write(fd, json.dumps(message).encode() + b"\n")
    except BrokenPipeError:
        pass


def become(request: dict[str, Any]) -> None:
    """In the forked child: set up the process as ``python -m runtime.cli ARGV`` would start
    and run it; it exits through SystemExit, so the interpreter finishes as after that."""
    signal.set_wakeup_fd(-1)
    signal.signal(signal.SIGCHLD, signal.SIG_DFL)
    os.setsid()
    out = os.open(request["log"], os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o644)
    null = os.open(os.devnull, os.O_RDONLY)
    os.dup2(null, 0)
    os.dup2(out, 1)
    os.dup2(out, 2)
    os.close(out)
    os.close(null)
    sys.stdout = _unbuffered(1)
    sys.stderr = _unbuffered(2)
    os.chdir(request["cwd"])
    env = request["env"]
    os.environ.clear()
    os.environ.update(env)
    extra = [p for p in env.get("PYTHONPATH", "").split(os.pathsep) if p]
    sys.path[:0] = [p for p in extra if p not in sys.path]
    setproctitle.setproctitle(" ".join(["hil", *request["argv"]]))
    sys.argv = ["", *request["argv"]]
    runpy.run_module("runtime.cli", run_name="__main__", alter_sys=True)  # as python -m does
    sys.exit(0)  # (its __main__ block exits with the command's code before this)


def _unbuffered(fd: int) -> io.TextIOWrapper:
    """A text stream on ``fd`` that writes through at once (``PYTHONUNBUFFERED``)."""
    raw = io.FileIO(fd, "w", closefd=False)
    return io.TextIOWrapper(raw, encoding="utf-8", errors="backslashreplace", write_through=True)


# --- the orchestrator's side ---
class ForkServer:
    """A running fork server and the processes it started for this one."""

    def __init__(self, modules: Iterable[str], env: dict[str, str]) -> None:
        """Start the server with ``env`` (the children's, bound to this process by the
        lifeline); its children's titles leave their environment readable in /proc."""
        self.popen = subprocess.Popen(
            [sys.executable, "-m", "runtime.forkserver", *modules],
            stdin=subprocess.PIPE,
            stdout=subprocess.PIPE,
            env={**env, "SPT_NOENV": "1"},
            start_new_session=True,
        )
        self.children: dict[int, Forked] = {}
        self.ended = False
        """The server has closed its end: it exited (it reports no more)."""
        self._replies: list[int] = []
        self._early: dict[int, int] = {}
        """Exit codes heard before the spawn that started the process had registered it."""
        self._changed = threading.Condition()
        self._spawning = threading.Lock()
        self._reader = threading.Thread(target=self._read, name="forkserver", daemon=True)
        self._reader.start()

    def spawn(self, argv: list[str], env: dict[str, str], log_path: Path) -> Forked:
        """Start ``hil ARGV`` with ``env``, its output to ``log_path``."""
        request = {"argv": argv, "env": env, "log": str(log_path), "cwd": os.getcwd()}
        with self._spawning, self._changed:
            assert self.popen.stdin is not None
            try:
                self.popen.stdin.write(json.dumps(request).encode() + b"\n")
                self.popen.stdin.flush()
            except BrokenPipeError:
                raise RuntimeError(
                    f"the fork server exited with code {self.popen.wait()}"
                ) from None
            if not self._changed.wait_for(self._answered, timeout=SPAWN_TIMEOUT_S):
                raise RuntimeError(f"the fork server did not answer within {SPAWN_TIMEOUT_S:g} s")
            if not self._replies:
                raise RuntimeError(f"the fork server exited with code {self.popen.wait()}")
            pid = self._replies.pop(0)
            child = self.children[pid] = Forked(pid, argv, self._changed)
            child.returncode = self._early.pop(pid, None)
            return child

    def _answered(self) -> bool:
        return bool(self._replies) or self.ended

    def close(self) -> None:
        """Let the server end once its children have (they all have, when the run is over)."""
        if self.popen.stdin is not None and not self.popen.stdin.closed:
            self.popen.stdin.close()
        try:
            self.popen.wait(timeout=5.0)
        except subprocess.TimeoutExpired:
            self.popen.kill()
            self.popen.wait()

    def _read(self) -> None:
        assert self.popen.stdout is not None
        for line in self.popen.stdout:
            message = json.loads(line)
            with self._changed:
                if "pid" in message:
                    self._replies.append(message["pid"])
                elif message["exit"] in self.children:
                    self.children[message["exit"]].returncode = message["code"]
                else:
                    self._early[message["exit"]] = message["code"]
                self._changed.notify_all()
        with self._changed:  # the server is gone: no exit of its children will be heard of
            self.ended = True
            running = [child for child in self.children.values() if child.returncode is None]
            for child in running:
                child.kill()
                child.returncode = -signal.SIGKILL
            self._changed.notify_all()
        if running:
            code = self.popen.wait()
            log.error("the fork server exited with code %d: its %d processes were killed",
                      code, len(running))  # fmt: skip


class Forked:
    """A process the fork server started, with what the orchestrator uses of
    ``subprocess.Popen``: its exit code comes from the server, which reaps it."""

    def __init__(self, pid: int, args: list[str], changed: threading.Condition) -> None:
        self.pid, self.args = pid, args
        self.returncode: int | None = None
        self._changed = changed

    def poll(self) -> int | None:
        return self.returncode

    def wait(self, timeout: float | None = None) -> int:
        with self._changed:
            if not self._changed.wait_for(lambda: self.returncode is not None, timeout):
                raise subprocess.TimeoutExpired(self.args, timeout or 0.0)
        assert self.returncode is not None
        return self.returncode

    def send_signal(self, signum: int) -> None:
        if self.returncode is None:
            try:
                os.kill(self.pid, signum)
            except ProcessLookupError:
                pass

    def terminate(self) -> None:
        self.send_signal(signal.SIGTERM)

    def kill(self) -> None:
        self.send_signal(signal.SIGKILL)


if __name__ == "__main__":
    lifeline.hand_down()
    sys.exit(serve(sys.argv[1:]))
