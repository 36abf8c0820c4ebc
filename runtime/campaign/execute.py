"""Fanning the runs of a campaign out: on this machine, a pool of worker processes (one run
each at a time, runtime/campaign/pool.py) or, with one worker, one run after another in this
process; on a Ray cluster joined with an address, one Ray task per run. A run that raises,
overruns its time limit or whose worker dies is an error row with the reason; the campaign goes
on. On Ray, a run whose worker or host is lost (its node died) is run again elsewhere, at most
twice (``RERUNS``), and the report says so. Ctrl-C stops what is in flight and keeps what
finished: the runs in flight on this host are killed and the Ray session's end ends the
others; they are not cancelled through Ray, whose task manager can abort the command when a
task's reply races its cancel ("Tried to complete task that was not pending", Ray 2.61). A Ray
session that the caller holds goes on, so there each task is cancelled. A run over its time
limit is killed the same way when it runs on this host, else cancelled.
"""

from __future__ import annotations

import logging
import os
import signal
import time
from collections import deque
from collections.abc import Callable, Iterable
from contextlib import contextmanager
from typing import Any, TextIO

from runtime.campaign.run import PROJECT_ROOT, Job, error_row, execute, finished_row, job_data
from runtime.config import ConfigError
from runtime.progress import ProgressLine

Row = dict[str, Any]
OnRow = Callable[[Row], None]

POLL_S = 0.5
"""How often the driver looks at the runs in flight for results and overruns [s]."""

START_GRACE_S = 30.0
"""How long a submitted run may take to start (a Ray worker to come up) before its time limit
runs anyway [s]: the limit counts from the run's start, which its pid file marks."""

INTERRUPT_WAIT_S = 5.0
"""After Ctrl-C, how long [s] the command waits for the runs it killed to be gone before it
reads what finished."""


def overran(now: float, submitted: float, started: float | None, time_limit: float) -> bool:
    """Whether a run in flight has used up ``time_limit`` [s]: counted from its start
    (``started``, when its pid file appeared), or, while it has not started, from
    ``START_GRACE_S`` after it was submitted (all times monotonic [s])."""
    since = started if started is not None else submitted + START_GRACE_S
    return now - since > time_limit


class Progress:
    """Runs done / failed / left, runs per minute and time left: a bar on a terminal, else one
    line at each tenth of the runs (runtime/progress.py)."""

    def __init__(self, total: int, stream: TextIO | None = None, skipped: int = 0) -> None:
        self.total = total
        self.display = ProgressLine(total, stream)
        self.tty = self.display.tty
        self.done = skipped
        self.failed = 0
        self.skipped = skipped
        self.start = time.monotonic()

    def line(self) -> str:
        """The progress figures as one line."""
        ran = self.done - self.skipped
        minutes = (time.monotonic() - self.start) / 60.0
        rate = ran / minutes if minutes > 0 and ran else 0.0
        left = self.total - self.done
        eta = f"{left / rate:.1f} min left" if rate else "time left unknown"
        return (
            f"{self.done}/{self.total} done, {self.failed} failed, {left} left, "
            f"{rate:.1f} runs/min, {eta}"
        )

    def count(self, row: Row) -> None:
        """One more run finished; show where the campaign stands."""
        self.done += 1
        self.failed += row.get("result") != "pass"
        if self.tty:
            width = 30
            filled = round(width * self.done / max(self.total, 1))
            bar = "#" * filled + "." * (width - filled)
            self.display.update(self.done, f"[{bar}] {self.line()}")
        else:
            self.display.update(self.done, self.line())

    def close(self) -> None:
        self.display.close()


def ray_available() -> bool:
    """Whether the ``campaign`` extra (Ray) is installed."""
    try:
        import ray  # noqa: F401
    except ImportError:
        return False
    return True


def _task(job: dict[str, Any], time_limit: float) -> Row:
    """The Ray task body: one run; its ``host`` is the address Ray knows its node by."""
    import ray

    row = execute(Job(**job), time_limit)
    row["host"] = ray.util.get_node_ip_address()
    return row


@contextmanager
def ray_session(workers: int, address: str | None):
    """A Ray driver: the one already open in this process, a cluster at ``address``, or a local
    Ray with ``workers`` CPUs (dashboard off, quiet); yields the number of task slots."""
    import ray

    if ray.is_initialized():
        yield min(workers, int(ray.cluster_resources().get("CPU", workers)))
        return
    os.environ.setdefault("RAY_USAGE_STATS_ENABLED", "0")
    path = os.pathsep.join(p for p in (str(PROJECT_ROOT), os.environ.get("PYTHONPATH")) if p)
    options: dict[str, Any] = {
        "logging_level": logging.ERROR,
        "log_to_driver": False,
        "runtime_env": {"env_vars": {"PYTHONPATH": path, "RAY_USAGE_STATS_ENABLED": "0"}},
    }
    if address:
        ray.init(address=address, **options)
        slots = int(ray.cluster_resources().get("CPU", 1))
    else:
        ray.init(num_cpus=workers, include_dashboard=False, **options)
        slots = workers
    try:
        yield slots
    finally:
        ray.shutdown()


def _reason(error: BaseException) -> str:
    """One line saying why a task gave no row."""
    import ray.exceptions as rex

    if isinstance(error, rex.RayTaskError):
        cause = error.cause
        return f"raised {type(cause).__name__}: {cause}"[:300].replace("\n", " ")
    if isinstance(error, rex.TaskCancelledError):
        return "cancelled"
    if isinstance(error, rex.WorkerCrashedError | rex.NodeDiedError):
        return "killed: its worker died"
    return f"{type(error).__name__}: {error}"[:300].replace("\n", " ")


RERUNS = 2
"""How many times a run whose Ray worker or host died is run again before it is an error row:
a host lost mid-campaign is seen first as a dead worker and then, once Ray marks the node dead,
as a dead node, so a first re-run can land on it still."""


def run_on_ray(
    jobs: Iterable[Job],
    time_limit: float,
    workers: int,
    address: str | None,
    on_row: OnRow,
    note: Callable[[str], None] = print,
) -> bool:
    """Every job as a Ray task, at most one per slot in flight; False if interrupted. A run
    whose worker or host died is submitted again (``RERUNS``), said through ``note``."""
    import ray

    owned = not ray.is_initialized()
    """Whether the session is this call's own: its shutdown then ends every task in flight."""
    with ray_session(workers, address) as slots:
        remote = ray.remote(num_cpus=1, max_retries=0)(_task)
        pending = deque(jobs)
        inflight: dict[Any, tuple[Job, float]] = {}
        started: dict[Any, float] = {}
        """When each run in flight began (its pid file appeared) [s, monotonic]."""
        lost: dict[str, int] = {}
        """How many times each run's worker or host died under it."""
        try:
            while pending or inflight:
                while pending and len(inflight) < slots:
                    job = pending.popleft()
                    job.pid_file.unlink(missing_ok=True)  # a killed run's, left behind
                    ref = remote.remote(job_data(job), time_limit)
                    inflight[ref] = (job, time.monotonic())
                ready, _ = ray.wait(list(inflight), num_returns=1, timeout=POLL_S)
                for ref in ready:
                    job, submitted = inflight.pop(ref)
                    begun = started.pop(ref, submitted)
                    try:
                        on_row(ray.get(ref))
                    except ray.exceptions.RayError as error:
                        died = isinstance(
                            error, ray.exceptions.WorkerCrashedError | ray.exceptions.NodeDiedError
                        )
                        lost[job.id] = lost.get(job.id, 0) + died
                        if died and lost[job.id] <= RERUNS:
                            note(f"{job.id}: its Ray worker or host died ({type(error).__name__}); "
                                "running it again")  # fmt: skip
                            pending.appendleft(job)
                            continue
                        on_row(error_row(job, _reason(error), time.monotonic() - begun))
                slots = _slots(slots, address)
                now = time.monotonic()
                for ref, (job, submitted) in list(inflight.items()):
                    if ref not in started and job.pid_file.exists():
                        started[ref] = now
                    if overran(now, submitted, started.get(ref), time_limit):
                        if not kill_local_runs([job]):  # not started, or on another host
                            ray.cancel(ref, force=True)
                        del inflight[ref]
                        begun = started.pop(ref, submitted)
                        reason = f"killed: time limit {time_limit:g} s exceeded"
                        on_row(error_row(job, reason, now - begun))
        except KeyboardInterrupt:
            jobs_in_flight = [job for job, _ in inflight.values()]
            if owned:  # the runs here killed, its end ends the others: none finishes later
                killed = kill_local_runs(jobs_in_flight)
                ray.shutdown()
                wait_gone(killed, INTERRUPT_WAIT_S)
            else:  # the caller's Ray goes on: stop what this campaign started
                for ref in inflight:
                    ray.cancel(ref, force=True)
            for job in jobs_in_flight:
                row = finished_row(job)  # it may have finished as the interrupt came
                if row is not None:
                    on_row(row)
            return False
    return True


def _slots(slots: int, address: str | None) -> int:
    """The task slots of a cluster now (its CPUs: hosts come and go), else ``slots``."""
    if not address:
        return slots
    import ray

    return int(ray.cluster_resources().get("CPU", 0)) or 1


def kill_local_runs(jobs: Iterable[Job]) -> list[int]:
    """Kill the Ray workers on this host that run ``jobs`` (a started run's pid file names its
    worker, whose process title is ``ray::_task``); the pids killed. Ray sees a worker that
    died, as when one crashes; a run on another host is left to the end of the session."""
    title = f"ray::{_task.__name__}".encode()
    killed = []
    for job in jobs:
        try:
            pid = int(job.pid_file.read_text())
            with open(f"/proc/{pid}/cmdline", "rb") as stream:
                if not stream.read().startswith(title):
                    continue
            os.kill(pid, signal.SIGKILL)
        except (OSError, ValueError):  # not started, already ended, or not ours
            continue
        killed.append(pid)
    return killed


def wait_gone(pids: Iterable[int], timeout: float) -> None:
    """Until none of ``pids`` exists any more, or ``timeout`` [s] has passed."""
    deadline = time.monotonic() + timeout
    for pid in pids:
        while os.path.exists(f"/proc/{pid}") and time.monotonic() < deadline:
            time.sleep(0.05)


class _Overrun(Exception):
    """Raised by the alarm when an in-process run overruns its time limit."""


def _alarm(*_: Any) -> None:
    raise _Overrun


def run_in_process(jobs: Iterable[Job], time_limit: float, on_row: OnRow) -> bool:
    """Every job one after another in this process; False if interrupted."""
    previous = signal.signal(signal.SIGALRM, _alarm)
    try:
        for job in jobs:
            start = time.monotonic()
            signal.setitimer(signal.ITIMER_REAL, time_limit)
            try:
                row = execute(job, time_limit)
            except _Overrun:
                row = error_row(job, f"stopped: time limit {time_limit:g} s exceeded")
            except KeyboardInterrupt:
                return False
            except Exception as error:  # a run that raises is recorded; the campaign goes on
                reason = f"raised {type(error).__name__}: {error}"[:300].replace("\n", " ")
                row = error_row(job, reason, time.monotonic() - start)
            finally:
                signal.setitimer(signal.ITIMER_REAL, 0)
            on_row(row)
    finally:
        signal.signal(signal.SIGALRM, previous)
    return True


def check_workers(workers: int, address: str | None) -> None:
    """Fail with one sentence when Ray is needed (a cluster) but absent."""
    if address and not ray_available():
        raise ConfigError(
            "--address: Ray is not installed (pip install 'auv-hil[campaign]'); without "
            "--address the runs go to worker processes on this machine"
        )


def run_all(
    jobs: list[Job],
    time_limit: float,
    workers: int,
    address: str | None,
    on_row: OnRow,
    say: Callable[[str], None],
    note: Callable[[str], None],
) -> bool:
    """On the Ray cluster at ``address``; else on a pool of ``workers`` processes here, or,
    with one worker, in this process. ``say`` is told where they run, ``note`` what happened
    on the way (a run's host lost), which the report repeats."""
    check_workers(workers, address)
    if address:
        say(f"running {len(jobs)} runs on the Ray cluster at {address}")
        return run_on_ray(jobs, time_limit, workers, address, on_row, note)
    if workers > 1:
        from runtime.campaign.pool import run_on_pool

        say(f"running {len(jobs)} runs on {workers} worker processes")
        return run_on_pool(jobs, time_limit, workers, on_row)
    say(f"running the {len(jobs)} runs one after another in this process")
    return run_in_process(jobs, time_limit, on_row)
