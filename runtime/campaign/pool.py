"""The runs of a campaign on this machine: a pool of worker processes (``python -m
runtime.campaign.pool``), each importing the runtime once and running one run at a time, many
in turn, so a run costs no interpreter start. A worker is a session of its own: the terminal's
Ctrl-C is for the driver, which decides, and a worker that dies or overruns its time limit is
killed with its whole group (a lockstep run's ``hil up`` with it); its run is an error row with
the reason and a fresh worker takes its place. Ctrl-C kills the workers and keeps what finished.

Jobs go to a worker's stdin and rows come back on a pipe of their own, a JSON document a line;
what a worker prints goes to DIR/workers/<n>.log (each run also writes its own log).
"""

from __future__ import annotations

import argparse
import json
import os
import select
import signal
import subprocess
import sys
import time
from collections import deque
from collections.abc import Callable, Iterable
from pathlib import Path
from typing import Any

from runtime.campaign.run import (
    PROJECT_ROOT,
    Job,
    error_row,
    execute,
    finished_row,
    job_data,
)

Row = dict[str, Any]

POLL_S = 0.5
"""How often the driver looks at the workers for overruns when none has answered [s]."""


def serve(jobs: Any, replies: int) -> None:
    """A worker's loop: a job a line from ``jobs``, its row a line to the ``replies`` fd."""
    for line in jobs:
        data = json.loads(line)
        job = Job(**data["job"])
        start = time.monotonic()
        try:
            row = execute(job, data["time_limit"], data["sent"])
        except Exception as error:  # a run that raises is recorded; the worker goes on
            reason = f"raised {type(error).__name__}: {error}"[:300].replace("\n", " ")
            row = error_row(job, reason, time.monotonic() - start)
        text = (json.dumps(row, default=str) + "\n").encode()
        while text:
            text = text[os.write(replies, text) :]


class Worker:
    """One worker process, the pipe its rows come back on, and the run it has (None: idle)."""

    def __init__(self, number: int, log_dir: Path, project_root: Path) -> None:
        read, write = os.pipe()
        log_dir.mkdir(parents=True, exist_ok=True)
        self.log = log_dir / f"{number}.log"
        path = os.pathsep.join(p for p in (str(project_root), os.environ.get("PYTHONPATH")) if p)
        with open(self.log, "ab") as log:
            self.process = subprocess.Popen(
                [sys.executable, "-m", "runtime.campaign.pool", "--replies", str(write)],
                stdin=subprocess.PIPE,
                stdout=log,
                stderr=log,
                pass_fds=(write,),
                start_new_session=True,
                env={**os.environ, "PYTHONPATH": path},
            )
        os.close(write)
        self.replies = read
        self.buffer = b""
        self.job: Job | None = None
        self.sent = 0.0
        """When its run was handed over [s, monotonic]."""

    def give(self, job: Job, time_limit: float) -> None:
        """Hand ``job`` over."""
        self.job, self.sent = job, time.monotonic()
        data = {"job": job_data(job), "sent": self.sent, "time_limit": time_limit}
        assert self.process.stdin is not None
        self.process.stdin.write((json.dumps(data) + "\n").encode())
        self.process.stdin.flush()

    def answer(self) -> Row | None:
        """Its row once a whole line has come (call when its pipe is readable); None while the
        line is not complete. EOFError: it died."""
        chunk = os.read(self.replies, 1 << 16)
        if not chunk:
            raise EOFError
        self.buffer += chunk
        line, newline, rest = self.buffer.partition(b"\n")
        if not newline:
            return None
        self.buffer = rest
        return json.loads(line)

    def kill(self) -> None:
        """The worker and every process of its session's group."""
        try:
            os.killpg(self.process.pid, signal.SIGKILL)
        except OSError:  # already gone
            pass
        self.process.wait(10)
        self.close()

    def close(self) -> None:
        """Its pipes closed: an idle worker reads the end of its input and exits."""
        if self.replies >= 0:
            os.close(self.replies)
            self.replies = -1
        if self.process.stdin is not None and not self.process.stdin.closed:
            try:
                self.process.stdin.close()
            except OSError:  # it died with input unread
                pass


def _handed(worker: Worker, pending: deque[Job], time_limit: float) -> bool:
    """Hand the next of ``pending`` to ``worker``; False (the job put back, the worker killed)
    when its pipe is broken: it died while it had nothing to do."""
    job = pending.popleft()
    try:
        worker.give(job, time_limit)
    except OSError:
        worker.job = None
        pending.appendleft(job)
        worker.kill()
        return False
    return True


def run_on_pool(
    jobs: Iterable[Job], time_limit: float, workers: int, on_row: Callable[[Row], None]
) -> bool:
    """Every job on ``workers`` worker processes, one run each at a time; False if interrupted
    (the runs in flight killed, those that finished as it came kept)."""
    pending = deque(jobs)
    if not pending:
        return True
    log_dir = Path(pending[0].out) / "workers"
    started = 0
    pool: list[Worker] = []
    try:
        while pending or any(w.job is not None for w in pool):
            for worker in list(pool):
                if worker.job is None and pending and not _handed(worker, pending, time_limit):
                    pool.remove(worker)  # it died idle: a fresh one takes its place below
            while pending and len(pool) < workers:
                started += 1
                pool.append(Worker(started, log_dir, PROJECT_ROOT))
                if not _handed(pool[-1], pending, time_limit):
                    raise OSError(f"a campaign worker died at its start: see {pool[-1].log}")
            busy = [w for w in pool if w.job is not None]
            ready, _, _ = select.select([w.replies for w in busy], [], [], POLL_S)
            now = time.monotonic()
            for worker in busy:
                job = worker.job
                assert job is not None
                if worker.replies in ready:
                    try:
                        row = worker.answer()
                    except EOFError:  # it died: its pipe's only writer is gone
                        row = None
                        reason = "killed: its worker died"
                    else:
                        if row is not None:
                            worker.job = None
                            on_row(row)
                        continue
                elif now - worker.sent > time_limit:
                    reason = f"killed: time limit {time_limit:g} s exceeded"
                else:
                    continue
                worker.kill()
                pool.remove(worker)
                on_row(error_row(job, reason, now - worker.sent))
    except KeyboardInterrupt:
        in_flight = [w.job for w in pool if w.job is not None]
        for worker in pool:
            worker.kill()
        pool.clear()
        for job in in_flight:
            row = finished_row(job)  # it may have finished as the interrupt came
            if row is not None:
                on_row(row)
        return False
    finally:
        for worker in pool:
            worker.close()
        for worker in pool:
            try:
                worker.process.wait(10)
            except subprocess.TimeoutExpired:
                worker.kill()
    return True


def main() -> None:
    """``python -m runtime.campaign.pool --replies FD``: a worker (run_on_pool starts them)."""
    p = argparse.ArgumentParser(description=main.__doc__)
    p.add_argument("--replies", type=int, required=True, help="the fd rows are written to")
    args = p.parse_args()
    serve(sys.stdin, args.replies)


if __name__ == "__main__":
    main()
