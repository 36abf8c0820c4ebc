"""The reruns of tests/conftest.py, on a real pytest run with a real probe: a ``timing`` test
that fails while the probe is kept from running (stopped with SIGSTOP, as a host that does not
schedule it would) runs again and is named at the end; one that fails beside a probe that ran
on time fails at once; one that fails every time beside stalls fails after its reruns."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
from pathlib import Path

HERE = Path(__file__).resolve().parent

TEST = """
import os, signal, time
from pathlib import Path
import pytest

def probe_pid():
    children = Path(f"/proc/{{os.getpid()}}/task/{{os.getpid()}}/children").read_text().split()
    for pid in children:
        if b"wakeup_probe.py" in Path(f"/proc/{{pid}}/cmdline").read_bytes():
            return int(pid)
    raise AssertionError("no probe beside a timing test")

@pytest.mark.timing
def test_bound():
    runs = Path(os.environ["RUNS"])
    runs.write_text(runs.read_text() + "x" if runs.exists() else "x")
    if {stall}:
        pid = probe_pid()
        os.kill(pid, signal.SIGSTOP)
        time.sleep(0.1)
        os.kill(pid, signal.SIGCONT)
    time.sleep(0.05)
    assert len(runs.read_text()) > {fails}, "the bound"
"""


def run(tmp_path: Path, stall: bool, fails: int) -> tuple[subprocess.CompletedProcess, int]:
    """One ``timing`` test on one worker: stalling the probe or not, failing its first
    ``fails`` runs; pytest's outcome and how often the test ran."""
    shutil.copy(HERE / "conftest.py", tmp_path / "conftest.py")
    shutil.copy(HERE / "wakeup_probe.py", tmp_path / "wakeup_probe.py")
    (tmp_path / "test_bound.py").write_text(TEST.format(stall=stall, fails=fails))
    runs = tmp_path / "runs"
    done = subprocess.run(
        [sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider", "-n", "1", "-rA",
         str(tmp_path)],
        cwd=tmp_path, capture_output=True, text=True, timeout=120,
        env={**os.environ, "RUNS": str(runs), "TMPDIR": str(tmp_path)},
    )  # fmt: skip
    return done, len(runs.read_text())


def test_a_failure_beside_a_stall_of_the_host_runs_again_and_is_named(tmp_path):
    done, runs = run(tmp_path, stall=True, fails=1)
    assert done.returncode == 0, done.stdout + done.stderr
    assert runs == 2
    assert "run again after a stall of the host" in done.stdout, done.stdout
    assert "test_bound.py::test_bound: failed while the host kept a process waiting" in done.stdout
    assert "AssertionError: the bound" in done.stdout


def test_a_failure_beside_a_host_on_time_fails_at_once(tmp_path):
    done, runs = run(tmp_path, stall=False, fails=1)
    assert done.returncode == 1, done.stdout + done.stderr
    assert runs == 1
    assert "run again after a stall of the host" not in done.stdout


def test_a_failure_every_time_fails_after_the_reruns(tmp_path):
    done, runs = run(tmp_path, stall=True, fails=10)
    assert done.returncode == 1, done.stdout + done.stderr
    assert runs == 3  # the first run and HOST_RERUNS more
    assert "1 failed" in done.stdout
