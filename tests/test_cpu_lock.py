"""The CPU lock of tests/conftest.py: a ``timing`` test and an ``exclusive_cpu`` test on the
two workers never overlap, two ``timing`` tests do."""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
import textwrap
from pathlib import Path

HERE = Path(__file__).resolve().parent

TESTS = textwrap.dedent(
    """
    import json, os, time
    import pytest

    def hold(name):
        start = time.monotonic()
        time.sleep(1.5)
        with open(os.environ["SPANS"], "a") as out:
            out.write(json.dumps([name, start, time.monotonic()]) + "\\n")

    @pytest.mark.{first}
    def test_first():
        hold("first")

    @pytest.mark.{second}
    def test_second():
        hold("second")
    """
)


def spans(tmp_path: Path, first: str, second: str) -> dict[str, tuple[float, float]]:
    """Run two marked tests on two workers (one each) and return when each held its body; on a
    lock of their own (their TMPDIR), so they do not wait for this suite's timing tests."""
    shutil.copy(HERE / "conftest.py", tmp_path / "conftest.py")
    for name in ("test_a.py", "test_b.py"):
        (tmp_path / name).write_text(TESTS.format(first=first, second=second))
    record = tmp_path / "spans.jsonl"
    argv = [sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider", "-n", "2"]
    argv += ["--dist", "loadfile", "-k", "test_a.py and test_first or test_b.py and test_second"]
    run = subprocess.run(
        [*argv, str(tmp_path)],
        cwd=tmp_path,
        env={"SPANS": str(record), "PATH": "/usr/bin:/bin", "TMPDIR": str(tmp_path)},
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert run.returncode == 0, run.stdout + run.stderr
    rows = [json.loads(line) for line in record.read_text().splitlines()]
    return {name: (start, end) for name, start, end in rows}


def overlap(a: tuple[float, float], b: tuple[float, float]) -> float:
    return min(a[1], b[1]) - max(a[0], b[0])


def test_a_timing_test_waits_for_an_exclusive_one(tmp_path):
    found = spans(tmp_path, "exclusive_cpu", "timing")
    assert overlap(found["first"], found["second"]) <= 0, found


def test_two_timing_tests_run_at_once(tmp_path):
    found = spans(tmp_path, "timing", "timing")
    assert overlap(found["first"], found["second"]) > 0.5, found
