"""Progress on a pipe or in a file: plain lines, about ten a run, never a carriage return.

On a terminal ``hil sim``, ``hil up`` and ``hil campaign`` redraw their progress in place; in a
CI log that redrawing is one line hundreds of characters long. The commands here run as real
subprocesses with stdout and stderr pipes, as in a log; the pacing (runtime/progress.py) is
also held against a real pseudo-terminal, where the line must still be redrawn.
"""

from __future__ import annotations

import io
import os
import re
import subprocess

from hil_testkit import DEMO, REPO, hil_argv, listen, pick_port, run_hil

from runtime.campaign.execute import Progress
from runtime.progress import Pace, ProgressLine

SMOKE = REPO / "configs" / "campaigns" / "smoke.yaml"


def sim_line_times(text: str, duration: float) -> list[float]:
    """Run times [s] of the ``t = T / DURATION s`` progress lines of ``hil sim`` in ``text``."""
    pattern = re.compile(rf"^t = +([0-9.]+) / {duration:g} s$")
    return [float(m.group(1)) for line in text.splitlines() if (m := pattern.match(line))]


def test_hil_sim_on_a_pipe_writes_one_line_per_tenth(tmp_path):
    done = run_hil("sim", str(DEMO), "--duration", "5", "--no-record", cwd=tmp_path)
    assert done.returncode == 0, done.stderr
    assert "\r" not in done.stderr + done.stdout
    assert sim_line_times(done.stderr, 5) == [0.5, 1.0, 1.5, 2.0, 2.5, 3.0, 3.5, 4.0, 4.5, 5.0]


def test_hil_sim_on_a_terminal_still_redraws_its_line(tmp_path):
    """The same run with stderr a pseudo-terminal: carriage returns, one per 10 s of run time."""
    leader, follower = os.openpty()
    with os.fdopen(leader, "rb", buffering=0) as out:
        sim = subprocess.Popen(
            [*hil_argv(), "sim", str(DEMO), "--duration", "5", "--no-record"],
            cwd=tmp_path,
            stdin=subprocess.DEVNULL,
            stdout=subprocess.DEVNULL,
            stderr=follower,
        )
        os.close(follower)
        data = b""
        try:
            while chunk := out.read(4096):
                data += chunk
        except OSError:  # the terminal closes when the process ends
            pass
        assert sim.wait(timeout=60) == 0
    text = data.decode()
    assert "\rt =      0.0 / 5 s" in text, text
    assert text.count("\r") - text.count("\r\n") == 1, text  # a 5 s run: t = 0 only


def test_hil_up_on_a_pipe_sums_its_board_up_in_a_line_per_tenth(tmp_path):
    done = run_hil(
        "up", str(DEMO), "--clock", "realtime", "--duration", "2", "--status-period", "0.05",
        "--no-record", *listen(pick_port()), cwd=tmp_path,
    )  # fmt: skip
    assert done.returncode == 0, done.stderr
    assert "\r" not in done.stderr + done.stdout
    lines = [line for line in done.stderr.splitlines() if re.match(r"t = [0-9.]+ / 2 s: ", line)]
    times = [float(line.split()[2]) for line in lines]
    assert 1 <= len(lines) <= 10, done.stderr
    assert times == sorted(times) and all(0 < t <= 2.5 for t in times), lines
    assert all("3 alive" in line or "starting" in line for line in lines), lines


def test_hil_campaign_on_a_pipe_writes_plain_lines(tmp_path):
    """Four runs in this process (Ray blocked, as on a host without the extra): four lines,
    one per run (each is a quarter of the campaign), and no bar."""
    blocker = tmp_path / "no_ray" / "ray"
    blocker.mkdir(parents=True)
    (blocker / "__init__.py").write_text("raise ImportError('ray is blocked for this test')\n")
    env = {**os.environ, "PYTHONPATH": f"{blocker.parent}{os.pathsep}{REPO}"}
    argv = [*hil_argv(), "campaign", str(SMOKE), "--out", str(tmp_path / "out"), "--workers", "1"]
    done = subprocess.run(argv, env=env, capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr
    assert "\r" not in done.stderr + done.stdout and "[#" not in done.stderr
    lines = [line for line in done.stderr.splitlines() if " done, " in line]
    assert [line.split()[0] for line in lines] == ["1/4", "2/4", "3/4", "4/4"], done.stderr


def test_a_campaign_of_many_runs_writes_about_ten_lines():
    stream = io.StringIO()
    progress = Progress(47, stream)
    for k in range(47):
        progress.count({"id": f"run{k}", "result": "pass" if k % 5 else "fail"})
    progress.close()
    lines = stream.getvalue().splitlines()
    assert [line.split()[0] for line in lines] == [
        "5/47", "10/47", "15/47", "19/47", "24/47", "29/47", "33/47", "38/47", "43/47", "47/47"
    ]  # fmt: skip
    assert lines[-1].startswith("47/47 done, 10 failed, 0 left")


def test_pace_without_an_end_writes_every_period():
    now = [0.0]
    pace = Pace(None, period=10.0, clock=lambda: now[0])
    due = []
    for step in range(100):  # 99 s of updates, one per second
        now[0] = float(step)
        due.append(pace.due(step))
    assert [s for s, d in enumerate(due) if d] == [10, 20, 30, 40, 50, 60, 70, 80, 90]


def test_pace_with_an_end_writes_once_per_tenth_however_far_an_update_jumps():
    pace = Pace(60.0)
    assert [t for t in (0, 5, 6, 7, 30, 31, 35.9, 60, 61) if pace.due(t)] == [6, 30, 60]
    assert not pace.finished(60.0)
    assert Pace(60.0).finished(20.0)  # nothing said yet: the end is worth a line


def test_a_progress_line_ends_with_the_last_figure_only_when_it_is_news():
    stream = io.StringIO()
    line = ProgressLine(10.0, stream)
    for t in range(10):
        line.update(t, f"t = {t}")
    line.close(10.0, "t = 10 (end)")
    assert stream.getvalue().splitlines() == [f"t = {t}" for t in range(1, 10)] + ["t = 10 (end)"]
    stream = io.StringIO()
    line = ProgressLine(10.0, stream)
    line.update(5.0, "t = 5")
    line.close(5.0, "t = 5 (stopped)")  # a mission that ended early: said already
    assert stream.getvalue().splitlines() == ["t = 5"]
