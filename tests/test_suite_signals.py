"""The suite's processes take Ctrl-C as a terminal's foreground job does, however the suite was
started (tests/conftest.py): started with SIGINT ignored, a test's child still stops on it."""

from __future__ import annotations

import os
import shutil
import signal
import subprocess
import sys
from pathlib import Path

HERE = Path(__file__).resolve().parent

TEST = """
import signal, subprocess, sys, time

def test_ctrl_c_stops_a_child():
    child = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(30)"])
    time.sleep(0.5)
    child.send_signal(signal.SIGINT)
    assert child.wait(timeout=10) == -signal.SIGINT  # KeyboardInterrupt, not the sleep's end
"""


def test_a_suite_started_with_sigint_ignored_still_interrupts_its_children(tmp_path):
    shutil.copy(HERE / "conftest.py", tmp_path / "conftest.py")
    shutil.copy(HERE / "wakeup_probe.py", tmp_path / "wakeup_probe.py")
    (tmp_path / "test_child.py").write_text(TEST)
    run = subprocess.run(
        [sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider", "-n", "0", str(tmp_path)],
        cwd=tmp_path,
        env={**os.environ, "TMPDIR": str(tmp_path)},
        capture_output=True,
        text=True,
        timeout=60,
        preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_IGN),
    )
    assert run.returncode == 0, run.stdout + run.stderr
