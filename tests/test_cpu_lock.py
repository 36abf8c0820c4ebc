"""The cores' shares and the CPU lock of tests/conftest.py, on real pytest workers: tests at
once only as far as their ``cores`` add up to the cores (one each unmarked); a ``cores("all")``
test alone; a module's fixture at work on a core as a test is; a ``timing`` test and an
``exclusive_cpu`` test never at once, two ``timing`` tests at once; the files handed out in the
order of tests/conftest.py (as pyproject.toml's ``--dist loadfile --no-loadscope-reorder``
keeps it)."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

HERE = Path(__file__).resolve().parent

TEST = """
import json, os, time
import pytest

{decorator}
def test_hold():
    start = time.monotonic()
    time.sleep(1.5)
    with open(os.environ["SPANS"], "a") as out:
        out.write(json.dumps([{name!r}, start, time.monotonic()]) + "\\n")
"""

FIXTURE = """
import json, os, time
import pytest

@pytest.fixture(scope="module")
def recorded():
    start = time.monotonic()
    time.sleep(1.5)
    with open(os.environ["SPANS"], "a") as out:
        out.write(json.dumps([{name!r}, start, time.monotonic()]) + "\\n")

@pytest.mark.cores(0)
def test_hold(recorded):
    pass
"""
"""A file whose module fixture does the work (as a recorded run shared by a module's tests)."""

MODULE_FIXTURE = "module fixture"
"""The marker ``spans`` takes for a ``FIXTURE`` file."""

CORES = sorted(os.sched_getaffinity(0))[:2]
"""The two cores the inner runs are held to, so that there are two slots on any machine."""

pytestmark = pytest.mark.skipif(len(CORES) < 2, reason="needs two cores")


def spans(tmp_path: Path, *markers: str, workers: int = 0) -> list[tuple[float, float]]:
    """Run one test per marker ("" for none, ``MODULE_FIXTURE`` for a ``FIXTURE`` file), each
    in a file of its own on a worker of its own (or on ``workers`` workers), on two cores, and
    return when each held its body; on slots and a lock of their own (their TMPDIR), so they do
    not wait for this suite's tests."""
    shutil.copy(HERE / "conftest.py", tmp_path / "conftest.py")
    shutil.copy(HERE / "wakeup_probe.py", tmp_path / "wakeup_probe.py")
    for i, marker in enumerate(markers):
        if marker == MODULE_FIXTURE:
            text = FIXTURE.format(name=str(i))
        else:
            decorator = f"@pytest.mark.{marker}" if marker else ""
            text = TEST.format(decorator=decorator, name=str(i))
        (tmp_path / f"test_{i}.py").write_text(text)
    record = tmp_path / "spans.jsonl"
    argv = [sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider"]
    dist = ["-n", str(workers or len(markers)), "--dist", "loadfile", "--no-loadscope-reorder"]
    run = subprocess.run(
        [*argv, *dist, str(tmp_path)],
        cwd=tmp_path,
        env={"SPANS": str(record), "PATH": "/usr/bin:/bin", "TMPDIR": str(tmp_path)},
        capture_output=True,
        text=True,
        timeout=120,
        preexec_fn=lambda: os.sched_setaffinity(0, CORES),
    )
    assert run.returncode == 0, run.stdout + run.stderr
    rows = [json.loads(line) for line in record.read_text().splitlines()]
    assert sorted(int(name) for name, _, _ in rows) == list(range(len(markers))), rows
    return [(start, end) for _, start, end in sorted(rows, key=lambda row: int(row[0]))]


def overlap(a: tuple[float, float], b: tuple[float, float]) -> float:
    return min(a[1], b[1]) - max(a[0], b[0])


def most_at_once(found: list[tuple[float, float]]) -> int:
    """The largest number of the spans that hold one instant."""
    return max(sum(start <= t < end for start, end in found) for t, _ in found)


def test_a_timing_test_waits_for_an_exclusive_one(tmp_path):
    exclusive, timing = spans(tmp_path, "exclusive_cpu", "timing")
    assert overlap(exclusive, timing) <= 0, (exclusive, timing)


def test_two_timing_tests_run_at_once(tmp_path):
    first, second = spans(tmp_path, "timing", "timing")
    assert overlap(first, second) > 0.5, (first, second)


@pytest.mark.parametrize(
    ("markers", "at_once"),
    [
        (("", "", ""), 2),  # one core each: two at a time on two cores
        (("", "cores(0.5)", "cores(0.5)"), 3),  # two that mostly wait beside one core's test
        (("", "", "cores(0.5)"), 2),  # and not beside two of them
        (("", "", "cores(0)"), 3),  # one that takes no core beside anything
    ],
    ids=["unmarked", "two-halves-beside-one", "no-half-beside-two", "none-beside-two"],
)
def test_tests_run_at_once_as_far_as_their_cores_add_up(tmp_path, markers, at_once):
    found = spans(tmp_path, *markers)
    assert most_at_once(found) == at_once, found


def test_a_test_that_needs_the_machine_runs_alone(tmp_path):
    alone, *others = spans(tmp_path, 'cores("all")', "", "")
    assert all(overlap(alone, span) <= 0 for span in others), (alone, others)


def test_a_module_fixture_at_work_holds_a_core(tmp_path):
    (tmp_path / "beside").mkdir()
    found = spans(tmp_path / "beside", "", "", MODULE_FIXTURE)
    assert most_at_once(found) == 2, found
    (tmp_path / "alone").mkdir()
    alone, fixture = spans(tmp_path / "alone", 'cores("all")', MODULE_FIXTURE)
    assert overlap(alone, fixture) <= 0, (alone, fixture)


def test_files_go_out_needing_the_machine_first_then_the_longest_first(tmp_path):
    (tmp_path / "durations.json").write_text(json.dumps({"test_0.py": 1.0, "test_1.py": 5.0}))
    found = spans(tmp_path, "", "", 'cores("all")', workers=1)  # test_2.py: not measured
    assert sorted(range(3), key=lambda i: found[i][0]) == [2, 1, 0], found
