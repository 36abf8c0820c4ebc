"""``hil campaign`` on a real local Ray (2 CPUs, started once for this module).

Each run is a real ``hil sim`` recording read back by ``hil check``; results.csv must hold the
very figures ``hil check --json`` gives on each run's MCAP, failures must carry their reason,
and the per-run stream digests must not depend on the worker count or on Ray at all.
"""

from __future__ import annotations

import csv
import json
import os
import shlex
import signal
import subprocess
import threading
import time
from pathlib import Path

import pytest
import yaml
from hil_testkit import REPO, hil_argv, run_hil

from runtime.campaign import spec as spec_mod
from runtime.campaign.command import run_campaign
from runtime.campaign.execute import START_GRACE_S, kill_local_runs, overran, ray_session
from runtime.campaign.run import Job, figure, stream_digest
from runtime.cli import find_config, main
from runtime.config import ConfigError

pytestmark = pytest.mark.slow

SMOKE = REPO / "configs" / "campaigns" / "smoke.yaml"


@pytest.fixture(scope="module")
def ray_address():
    """One local Ray for the whole module (2 CPUs); its address lets other drivers join."""
    import ray

    with ray_session(2, None):
        yield ray.get_runtime_context().gcs_address


@pytest.fixture(scope="module")
def smoke_two(ray_address, tmp_path_factory) -> Path:
    """The smoke campaign with 2 workers."""
    out = tmp_path_factory.mktemp("smoke2")
    assert run_campaign(SMOKE, out, workers=2) == 0
    return out


def read_rows(out: Path) -> list[dict[str, str]]:
    with open(out / "results.csv") as stream:
        return list(csv.DictReader(stream))


def variant(tmp_path: Path, **changes) -> Path:
    """The smoke campaign with some keys replaced, written beside the test's files."""
    raw = yaml.safe_load(SMOKE.read_text())
    raw.update(changes)
    path = tmp_path / "campaign.yaml"
    path.write_text(yaml.safe_dump(raw))
    return path


def as_cell(value) -> str:
    """A figure as results.csv writes it."""
    if value is None:
        return ""
    if isinstance(value, list | dict | bool):
        return json.dumps(value)
    return str(value)


def test_smoke_rows_are_the_figures_of_hil_check(smoke_two, tmp_path):
    campaign = spec_mod.load(SMOKE, find_config)
    rows = read_rows(smoke_two)
    assert [r["id"] for r in rows] == [run.id for run in campaign.runs]
    assert len(rows) == 4
    for row in rows:
        assert row["result"] == "pass", row
        done = run_hil(
            "check", row["mcap"], "--json", "--spec", str(smoke_two / "spec.yaml"), cwd=tmp_path
        )
        assert done.returncode == 0, done.stdout
        checked = json.loads(done.stdout)
        for column, dotted in campaign.figures.items():
            assert row[column] == as_cell(figure(checked["figures"], dotted)), column
        assert row["digest"] == stream_digest(Path(row["mcap"]))
    assert float(rows[0]["final_distance"]) > 0.0
    report = (smoke_two / "report.md").read_text()
    assert "![pass rate](heatmap.png)" in report and (smoke_two / "heatmap.png").exists()
    assert "| 0 | 100% | 100% |" in report


def test_the_reported_command_reproduces_the_run(smoke_two, tmp_path):
    report = (smoke_two / "report.md").read_text()
    command = next(
        line.strip() for line in report.splitlines() if line.strip().startswith("hil sim")
    )
    assert "--seed" in command and "--set" in command
    row = next(r for r in read_rows(smoke_two) if r["mcap"] in command)
    mine = tmp_path / "again.mcap"
    argv = shlex.split(command)[2:]
    argv[argv.index("--record") + 1] = str(mine)
    done = run_hil("sim", *argv, "--quiet", cwd=tmp_path)
    assert done.returncode == 0, done.stderr
    assert stream_digest(mine) == row["digest"]


def test_one_worker_gives_the_same_digests(smoke_two, tmp_path):
    assert run_campaign(SMOKE, tmp_path, workers=1) == 0
    one = {r["id"]: r["digest"] for r in read_rows(tmp_path)}
    two = {r["id"]: r["digest"] for r in read_rows(smoke_two)}
    assert one == two
    assert len(set(two.values())) >= 3  # the current changes the stream


def test_a_failed_bound_a_killed_run_and_an_overrun_are_recorded(ray_address, tmp_path):
    speed, long, timeout = (
        "environment.current.speed", "clock.duration", "nodes.supervisor.timeout"
    )  # fmt: skip
    path = variant(
        tmp_path,
        axes={speed: [0.0, 0.3], long: [10, 6000], timeout: [400, 6000]},
        combine="list",
        points=[{speed: 0.0, long: 10, timeout: 400}, {speed: 0.3, long: 10, timeout: 400},
                {speed: 0.0, long: 6000, timeout: 6000}, {speed: 0.3, long: 6000, timeout: 6000}],
        check={"extends": "default", "supervisor": {"V_c": {"max": 0.2}}},
        time_limit=20,
    )  # fmt: skip
    campaign = spec_mod.load(path, find_config)
    victim = campaign.runs[2].id
    out = tmp_path / "out"
    pid_file = out / "runs" / f"{victim}.pid"
    killed: list[int] = []

    def kill_when_started() -> None:
        deadline = time.monotonic() + 60
        while time.monotonic() < deadline:
            if pid_file.exists() and pid_file.read_text():
                time.sleep(1.0)
                pid = int(pid_file.read_text())
                os.kill(pid, signal.SIGKILL)
                killed.append(pid)
                return
            time.sleep(0.1)

    killer = threading.Thread(target=kill_when_started)
    killer.start()
    code = run_campaign(path, out, workers=2)
    killer.join()
    assert killed, "the long run never started"
    assert code == 3  # some runs did not finish
    rows = {r["id"]: r for r in read_rows(out)}
    assert len(rows) == 4
    slow, fast = campaign.runs[0].id, campaign.runs[1].id
    assert rows[slow]["result"] == "pass", rows[slow]
    assert rows[fast]["result"] == "fail"
    assert rows[fast]["failed_bounds"] == "supervisor.V_c"
    assert rows[victim]["result"] == "error"
    assert rows[victim]["error"] == "killed: its worker died"
    overrun = rows[campaign.runs[3].id]
    assert overrun["result"] == "error"
    assert overrun["error"] == "killed: time limit 20 s exceeded"


def test_a_runs_time_limit_counts_from_its_start_not_from_its_submission():
    limit = 20.0
    assert not overran(now=25.0, submitted=0.0, started=10.0, time_limit=limit)  # 15 s in
    assert overran(now=30.5, submitted=0.0, started=10.0, time_limit=limit)
    waiting = START_GRACE_S + limit  # never started: the limit runs after the grace
    assert not overran(now=waiting - 0.5, submitted=0.0, started=None, time_limit=limit)
    assert overran(now=waiting + 0.5, submitted=0.0, started=None, time_limit=limit)


def test_an_interrupt_kills_only_the_workers_of_its_runs(tmp_path):
    """A pid file names a process: it is killed only when its title is a Ray worker's running
    a campaign task (the pid of a run on another host may be anything here)."""
    (tmp_path / "runs").mkdir()
    worker = subprocess.Popen(["bash", "-c", "exec -a ray::_task sleep 60"])
    other = subprocess.Popen(["sleep", "60"])
    jobs = []
    for name, proc in (("ours", worker), ("other", other), ("unstarted", None)):
        job = Job(name, "demo", {}, 1, 0, "spec.yaml", {}, str(tmp_path))
        if proc is not None:
            deadline = time.monotonic() + 5
            while proc is worker and not Path(f"/proc/{proc.pid}/cmdline").read_bytes().startswith(
                b"ray::"
            ):
                assert time.monotonic() < deadline
                time.sleep(0.01)
            job.pid_file.write_text(str(proc.pid))
        jobs.append(job)
    try:
        assert kill_local_runs(jobs) == [worker.pid]
        assert worker.wait(timeout=5) == -signal.SIGKILL
        assert other.poll() is None  # not a campaign task: left alone
    finally:
        worker.kill()
        other.kill()
        worker.wait()
        other.wait()


def pids_in_flight(runs: Path) -> dict[str, int]:
    """The process of each run that has started and not ended (its pid file), by run id."""
    out = {}
    for path in runs.glob("*.pid"):
        try:
            text = path.read_text()
        except FileNotFoundError:  # it ended as we looked
            continue
        if text:
            out[path.stem] = int(text)
    return out


def test_resume_after_an_interrupt_runs_only_what_is_missing(ray_address, tmp_path, capfd):
    path = variant(tmp_path, duration=120)  # runs long enough to be in flight at the interrupt
    out = tmp_path / "out"
    runs = out / "runs"
    proc = subprocess.Popen(
        [*hil_argv(), "campaign", str(path), "--out", str(out), "--address", ray_address],
        cwd=tmp_path,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    deadline = time.monotonic() + 90
    while time.monotonic() < deadline and not list(runs.glob("*.json")):
        assert proc.poll() is None, proc.communicate()
        time.sleep(0.05)
    in_flight = pids_in_flight(runs)
    proc.send_signal(signal.SIGINT)
    _, stderr = proc.communicate(timeout=60)
    assert proc.returncode == 130, stderr
    deadline = time.monotonic() + 10
    for run, pid in in_flight.items():  # the interrupt ended the runs in flight
        while Path(f"/proc/{pid}").exists() and time.monotonic() < deadline:
            time.sleep(0.1)
        assert not Path(f"/proc/{pid}").exists(), f"run {run} still running (pid {pid})"
    assert "interrupted" in (out / "report.md").read_text()
    before = {p.stem: p.stat().st_mtime_ns for p in runs.glob("*.json")}
    kept = read_rows(out)
    assert 0 < len(before) < 4 and len(kept) == len(before)
    capfd.readouterr()
    assert run_campaign(path, out, workers=2, resume=True) == 0
    err = capfd.readouterr().err
    assert f"resume: {len(before)} runs already complete, {4 - len(before)} to run" in err
    after = {p.stem: p.stat().st_mtime_ns for p in runs.glob("*.json")}
    assert len(after) == 4
    assert all(after[k] == v for k, v in before.items())
    assert len(read_rows(out)) == 4


def test_a_bad_axis_key_fails_before_anything_runs(tmp_path, capsys):
    bad = "nodes.controller.gains.k9"
    path = variant(tmp_path, axes={bad: [1.0, 2.0]})
    out = tmp_path / "out"
    assert main(["campaign", str(path), "--out", str(out)]) == 2
    err = capsys.readouterr().err
    sim = run_hil("sim", "positioning", "--set", f"{bad}=1", "--no-record", cwd=tmp_path)
    assert sim.returncode == 2
    assert sim.stderr.strip().removeprefix("hil: config error: ") in err
    assert not out.exists()


def test_a_campaign_file_with_a_duplicate_key_fails_at_load(tmp_path):
    path = tmp_path / "twice.yaml"
    path.write_text(SMOKE.read_text() + "seeds: [7]\n")  # smoke.yaml already says seeds
    with pytest.raises(ConfigError, match=r"twice\.yaml: seeds: duplicate key 'seeds'"):
        spec_mod.load(path, find_config)


def test_without_ray_a_campaign_runs_here_and_only_a_cluster_needs_it(smoke_two, tmp_path):
    blocker = tmp_path / "no_ray" / "ray"
    blocker.mkdir(parents=True)
    (blocker / "__init__.py").write_text("raise ImportError('ray is blocked for this test')\n")
    env = {**os.environ, "PYTHONPATH": f"{blocker.parent}{os.pathsep}{REPO}"}
    argv = [*hil_argv(), "campaign", str(SMOKE)]
    cluster = subprocess.run(
        [*argv, "--out", str(tmp_path / "c"), "--address", "auto"],
        env=env, capture_output=True, text=True,
    )  # fmt: skip
    assert cluster.returncode == 2 and "Ray is not installed" in cluster.stderr
    for workers, said in (("1", "one after another in this process"), ("2", "2 worker processes")):
        out = tmp_path / f"out{workers}"
        done = subprocess.run(
            [*argv, "--out", str(out), "--workers", workers],
            env=env, capture_output=True, text=True,
        )  # fmt: skip
        assert done.returncode == 0, done.stderr
        assert said in done.stderr
        digests = {r["id"]: r["digest"] for r in read_rows(out)}
        assert digests == {r["id"]: r["digest"] for r in read_rows(smoke_two)}


def test_the_shipped_campaigns_load_with_their_runs():
    counts = {"smoke": 4, "current_envelope": 7 * 8 * 3, "mismatch": 7 * 2 * 2}
    for name, count in counts.items():
        campaign = spec_mod.load(REPO / "configs" / "campaigns" / f"{name}.yaml", find_config)
        assert len(campaign.runs) == count, name
        assert len({run.id for run in campaign.runs}) == count, name
    envelope = spec_mod.load(REPO / "configs" / "campaigns" / "current_envelope.yaml", find_config)
    speeds = {run.values["environment.current.speed"] for run in envelope.runs}
    assert speeds == {0.0, 0.1, 0.2, 0.3, 0.4, 0.5, 0.6}
    warned = {
        run.values["environment.current.speed"]
        for run in envelope.runs
        if any("(7) k1 > 2 Vc/gamma" in w for w in run.warnings)
    }
    assert warned == {0.3, 0.4, 0.5, 0.6}  # k1 = 0.04 > 2 Vc / 15 m only below 0.3 m/s


def test_lockstep_runs_give_the_digests_of_hil_sim(ray_address, tmp_path):
    path = variant(tmp_path, axes={"environment.current.speed": [0.3]}, duration=10)
    assert run_campaign(path, tmp_path / "sim", workers=1) == 0
    assert run_campaign(path, tmp_path / "lock", workers=1, executor="lockstep") == 0
    sim, lock = read_rows(tmp_path / "sim"), read_rows(tmp_path / "lock")
    assert len(sim) == len(lock) == 1
    assert lock[0]["result"] == "pass", lock[0]
    assert sim[0]["digest"] == lock[0]["digest"]
    assert Path(lock[0]["mcap"]).read_bytes() != Path(sim[0]["mcap"]).read_bytes()
