"""The runs of a campaign on this machine: a pool of worker processes, each running one run at
a time and many in turn, forked from a server process that imported the runtime once
(multiprocessing's forkserver: no interpreter start or import per run, and no thread of the
caller's, a Ray driver's say, is forked). A worker that dies or overruns its time limit is
killed with its process group (a lockstep run's ``hil up`` with it), its run is an error row
with the reason, and a fresh worker takes its place; Ctrl-C kills the workers and keeps what
finished.
"""

from __future__ import annotations

import multiprocessing
import os
import signal
import time
from collections import deque
from collections.abc import Callable, Iterable
from dataclasses import dataclass
from multiprocessing.connection import Connection, wait
from typing import Any

from runtime.campaign.run import Job, error_row, execute, finished_row, job_data

Row = dict[str, Any]

PRELOAD = ["runtime.cli", "runtime.check", "runtime.campaign.run", "runtime.executors.inprocess"]
"""What the server process imports once, so that every worker forked from it has it."""

POLL_S = 0.5
"""How often the driver looks at the workers for overruns when none has finished [s]."""


def _serve(conn: Connection, time_limit: float) -> None:
    """A worker: its own process group (killed whole), deaf to the terminal's Ctrl-C (the
    driver decides), silent on the terminal (each run writes its own log), one run per job
    received until the pipe closes."""
    os.setpgid(0, 0)
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    quiet = os.open(os.devnull, os.O_WRONLY)
    for fd in (1, 2):
        os.dup2(quiet, fd)
    while True:
        try:
            data = conn.recv()
        except (EOFError, OSError):
            return
        job = Job(**data["job"])
        start = time.monotonic()
        try:
            row = execute(job, time_limit, data["sent"])
        except Exception as error:  # a run that raises is recorded; the worker goes on
            reason = f"raised {type(error).__name__}: {error}"[:300].replace("\n", " ")
            row = error_row(job, reason, time.monotonic() - start)
        conn.send(row)


@dataclass
class _Worker:
    """One worker process, its end of the pipe, and the run it has (None: idle)."""

    process: Any
    conn: Connection
    job: Job | None = None
    sent: float = 0.0
    """When its run was handed over [s, monotonic]."""

    def kill(self) -> None:
        """The worker and every process of its group (a lockstep run's ``hil up``)."""
        for kill in (os.killpg, os.kill):
            try:
                kill(self.process.pid, signal.SIGKILL)
            except OSError:  # gone, or its group not yet made
                continue
        self.process.join(5.0)
        self.conn.close()


class Pool:
    """``workers`` worker processes, started as they are needed."""

    def __init__(self, workers: int, time_limit: float) -> None:
        self.size = workers
        self.time_limit = time_limit
        self.context = multiprocessing.get_context("forkserver")
        self.context.set_forkserver_preload(PRELOAD)
        self.workers: list[_Worker] = []

    def start(self) -> _Worker:
        """One more worker."""
        ours, theirs = self.context.Pipe()
        process = self.context.Process(
            target=_serve, args=(theirs, self.time_limit), name="hil-campaign-worker", daemon=True
        )
        process.start()
        theirs.close()
        worker = _Worker(process, ours)
        self.workers.append(worker)
        return worker

    def drop(self, worker: _Worker) -> None:
        """Kill ``worker`` and forget it."""
        worker.kill()
        self.workers.remove(worker)

    def close(self) -> None:
        """Every worker ended: idle ones by closing their pipe, the others killed."""
        for worker in list(self.workers):
            if worker.job is None:
                worker.conn.close()
                worker.process.join(5.0)
            if worker.process.is_alive():
                worker.kill()
        self.workers.clear()


def run_on_pool(
    jobs: Iterable[Job], time_limit: float, workers: int, on_row: Callable[[Row], None]
) -> bool:
    """Every job on a pool of ``workers`` processes, one run each at a time; False if
    interrupted (the runs in flight killed, those that finished as it came kept)."""
    pending = deque(jobs)
    pool = Pool(workers, time_limit)
    try:
        while pending or any(w.job is not None for w in pool.workers):
            idle = [w for w in pool.workers if w.job is None]
            while pending and (idle or len(pool.workers) < pool.size):
                worker = idle.pop() if idle else pool.start()
                worker.job = pending.popleft()
                worker.job.pid_file.unlink(missing_ok=True)  # a killed run's, left behind
                worker.sent = time.monotonic()
                worker.conn.send({"job": job_data(worker.job), "sent": worker.sent})
            busy = [w for w in pool.workers if w.job is not None]
            waits = [w.conn for w in busy] + [w.process.sentinel for w in busy]
            ready = set(wait(waits, timeout=POLL_S))
            now = time.monotonic()
            for worker in busy:
                job = worker.job
                assert job is not None
                if worker.conn in ready:
                    try:
                        row = worker.conn.recv()
                    except (EOFError, OSError):  # it died as it answered
                        row = None
                    if row is not None:
                        worker.job = None
                        on_row(row)
                        continue
                if worker.conn in ready or worker.process.sentinel in ready:
                    pool.drop(worker)
                    on_row(error_row(job, "killed: its worker died", now - worker.sent))
                elif now - worker.sent > time_limit:
                    pool.drop(worker)
                    reason = f"killed: time limit {time_limit:g} s exceeded"
                    on_row(error_row(job, reason, now - worker.sent))
    except KeyboardInterrupt:
        in_flight = [w.job for w in pool.workers if w.job is not None]
        pool.close()
        for job in in_flight:
            row = finished_row(job)  # it may have finished as the interrupt came
            if row is not None:
                on_row(row)
        return False
    finally:
        pool.close()
    return True
