"""One run of a campaign, as a worker executes it: ``hil sim`` (or a lockstep ``hil up`` on its
own port) recording to DIR/runs/<id>.mcap, then ``hil check`` on that file, then its digest.

The result is a row of results.csv, also written to DIR/runs/<id>.json, the last file a run
writes: a run whose MCAP and JSON are both there is complete (``--resume`` skips it).
"""

from __future__ import annotations

import contextlib
import json
import os
import shlex
import socket
import subprocess
import sys
import time
from collections.abc import Mapping
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any, TextIO

from runtime.executors import RunResult

PROJECT_ROOT = Path(__file__).resolve().parents[2]
"""The folder holding runtime/ and nodes/: on the workers' import path."""

PASS, FAIL, ERROR = "pass", "fail", "error"
"""A run's result: every bound held, a bound failed, or the run did not finish (the reason)."""


@dataclass(frozen=True)
class Job:
    """Everything a worker needs for one run, as plain data (it travels to other machines)."""

    id: str
    base: str
    overrides: dict[str, Any]
    seed: int
    epoch_ns: int
    spec: str
    figures: dict[str, str]
    out: str
    executor: str = "sim"
    writer: str = "inline"
    """Where ``hil sim`` writes the MCAP: in line, or in a child process when a core is spare."""

    @property
    def mcap(self) -> Path:
        return Path(self.out) / "runs" / f"{self.id}.mcap"

    @property
    def result_file(self) -> Path:
        return Path(self.out) / "runs" / f"{self.id}.json"

    @property
    def pid_file(self) -> Path:
        return Path(self.out) / "runs" / f"{self.id}.pid"

    def argv(self, record: bool = True) -> list[str]:
        """The ``hil sim`` arguments of this run (``record``: with its ``--record`` path)."""
        out = [self.base]
        for key, value in self.overrides.items():
            out += ["--set", f"{key}={json.dumps(value)}"]
        out += ["--seed", str(self.seed), "--epoch-ns", str(self.epoch_ns)]
        if record:
            out += ["--record", str(self.mcap)]
        return out

    def command(self) -> str:
        """The shell command that reproduces this run alone."""
        return "hil sim " + shlex.join(self.argv())


def stream_digest(path: Path) -> str:
    """The digest of the stream recorded in ``path`` (``check.RunLog.digest``; ``hil check``
    reports it as ``run.digest``)."""
    from runtime.check import read_run

    return read_run(path, validate=False).digest()


def figure(figures: Mapping[str, Any], dotted: str) -> Any:
    """The figure at ``dotted`` (``supervisor.final_distance``) of ``hil check``, or None."""
    node: Any = figures
    for part in dotted.split("."):
        if not isinstance(node, Mapping) or part not in node:
            return None
        node = node[part]
    return node


def _simulate(job: Job) -> RunResult:
    """``hil sim`` through its own parser and command function, in this process, without the
    node types' summaries (``hil check`` of the run gives the same figures)."""
    from runtime.cli import parse_args, simulate

    argv = ["sim", *job.argv(), "--quiet", "--writer", job.writer]
    return simulate(parse_args(argv), summaries=False)


def _lockstep(job: Job, time_limit: float, log: TextIO) -> RunResult:
    """``hil up --clock lockstep`` on a free loopback port, a child process writing to ``log``."""
    from runtime.transport import free_local_endpoint

    argv = [sys.executable, "-m", "runtime.cli", "up", *job.argv(), "--clock", "lockstep"]
    argv += ["--listen", free_local_endpoint()]
    done = subprocess.run(
        argv, timeout=time_limit, check=False, stdin=subprocess.DEVNULL, stdout=log, stderr=log
    )
    return RunResult(done.returncode, "hil up --clock lockstep")


def execute(job: Job, time_limit: float = 3600.0, sent: float | None = None) -> dict[str, Any]:
    """Run, record and check ``job``; its row of results.csv (also left in ``job.result_file``).
    The row's ``timing`` (kept in the JSON file, not in results.csv) says where its wall time
    went: from ``sent`` (when the driver on this host handed it over, monotonic) to its start,
    loading the stack, building the nodes, stepping them (the recorder's writes included;
    ``recorder_s`` is their share), closing the recording, judging (``hil check`` and the
    digest) and writing the row [s]."""
    from runtime.check import check

    start = time.monotonic()
    job.mcap.parent.mkdir(parents=True, exist_ok=True)
    job.pid_file.write_text(str(os.getpid()))
    row: dict[str, Any] = {"id": job.id, "seed": job.seed, "mcap": str(job.mcap)}
    row["host"] = socket.gethostname()
    try:
        with (
            open(job.mcap.with_suffix(".log"), "w") as log,
            contextlib.redirect_stdout(log),
            contextlib.redirect_stderr(log),
        ):
            ran = _lockstep(job, time_limit, log) if job.executor == "lockstep" else _simulate(job)
        judging = time.monotonic()
        result = check(job.mcap, Path(job.spec))
        row["exit_code"] = ran.code
        row["result"] = PASS if result.ok else FAIL
        row["failed_bounds"] = " ".join(v.where for v in result.verdicts if not v.ok)
        row["error"] = ""
        for column, dotted in job.figures.items():
            row[column] = figure(result.figures, dotted)
        row["digest"] = result.figures["run"]["digest"]
        writing = time.monotonic()
        row["wall_time_s"] = round(writing - start, 3)
        timing = {k: round(v, 4) for k, v in ran.details.get("timing", {}).items() if v is not None}
        row["timing"] = {**timing, "judging_s": round(writing - judging, 4)}
        if sent is not None:
            row["timing"]["dispatch_s"] = round(start - sent, 4)
        checked = result.to_json()
        job.result_file.write_text(json.dumps({"row": row, "check": checked}, default=str))
        row["timing"]["row_s"] = round(time.monotonic() - writing, 4)
    finally:
        job.pid_file.unlink(missing_ok=True)
    return row


def error_row(job: Job, reason: str, wall_time: float | None = None) -> dict[str, Any]:
    """The row of a run that raised, overran its time limit or was killed."""
    return {
        "id": job.id,
        "seed": job.seed,
        "mcap": str(job.mcap),
        "result": ERROR,
        "failed_bounds": "",
        "error": reason,
        "wall_time_s": None if wall_time is None else round(wall_time, 3),
    }


def finished_row(job: Job) -> dict[str, Any] | None:
    """The row of a run already complete on disk (MCAP and check result), else None."""
    if not job.mcap.exists() or not job.result_file.exists():
        return None
    try:
        saved = json.loads(job.result_file.read_text())
    except ValueError:
        return None
    if not saved.get("check", {}).get("figures", {}).get("run", {}).get("complete"):
        return None
    return saved["row"]


def job_data(job: Job) -> dict[str, Any]:
    """``job`` as plain data (for a task's argument)."""
    return asdict(job)
