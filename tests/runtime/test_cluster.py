"""``hil campaign --address`` on a real two-host Ray cluster: the head in one network namespace,
a worker host in another, joined by a veth pair (the ``pair`` fixture), ``ray start`` on each,
the campaign driven from the head host with ``--out`` on a folder both see (this machine's).

Then the worker host is lost mid-campaign (every process of its namespace killed, as when a
machine dies): the run it had in flight is run again on the head, no row is lost or written
twice, the report says what happened, and ``--resume`` finds nothing missing.
"""

from __future__ import annotations

import csv
import os
import shutil
import subprocess
import sys
import tempfile
import time
from collections.abc import Iterator
from pathlib import Path

import pytest
import yaml
from hil_testkit import REPO, hil_argv
from netns_kit import Pair

from runtime.campaign.command import run_campaign

pytestmark = pytest.mark.slow

SMOKE = REPO / "configs" / "campaigns" / "smoke.yaml"
RAY = str(Path(sys.executable).with_name("ray"))
PORT = 6379
LOST_AFTER_S = 4.0
"""How soon the head declares a silent node dead here: a health check every second, two
missed (``RAY_health_check_*``), against Ray's default of about 30 s."""
HEAD_ENV = {
    "RAY_USAGE_STATS_ENABLED": "0",
    "RAY_health_check_period_ms": "1000",
    "RAY_health_check_failure_threshold": "2",
    "RAY_health_check_initial_delay_ms": "1000",
}


def ray_start(ns: str, *args: str) -> None:
    """``ray start ARGS`` inside ``ns`` (one CPU, no dashboard); fails the test with its output."""
    argv = ["ip", "netns", "exec", ns, RAY, "start", "--num-cpus", "1", *args]
    done = subprocess.run(
        argv, env={**os.environ, **HEAD_ENV}, capture_output=True, text=True, timeout=120
    )
    assert done.returncode == 0, done.stdout[-2000:] + done.stderr[-2000:]


@pytest.fixture
def cluster(pair: Pair) -> Iterator[str]:
    """A head on ``pair.a`` and a worker host on ``pair.b``; the head's address. Each node keeps
    its files in a folder of its own (short: Ray's socket paths must fit 107 bytes)."""
    head_dir, worker_dir = tempfile.mkdtemp(prefix="ra"), tempfile.mkdtemp(prefix="rb")
    address = f"{pair.addr_a}:{PORT}"
    try:
        ray_start(pair.a, "--head", "--node-ip-address", pair.addr_a, "--port", str(PORT),
                  "--include-dashboard", "false", "--temp-dir", head_dir,
                  "--disable-usage-stats")  # fmt: skip
        ray_start(pair.b, "--address", address, "--node-ip-address", pair.addr_b,
                  "--temp-dir", worker_dir)  # fmt: skip
        yield address
    finally:  # the pair's finalizer kills what runs in the namespaces
        for folder in (head_dir, worker_dir):
            shutil.rmtree(folder, ignore_errors=True)


def campaign_on(pair: Pair, address: str, spec: Path, out: Path) -> subprocess.Popen:
    """``hil campaign SPEC --address ADDRESS --out OUT`` on the head host."""
    argv = ["ip", "netns", "exec", pair.a, *hil_argv(), "campaign", str(spec)]
    argv += ["--address", address, "--out", str(out)]
    return subprocess.Popen(argv, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def read_rows(out: Path) -> list[dict[str, str]]:
    with open(out / "results.csv") as stream:
        return list(csv.DictReader(stream))


def namespace_pids(ns: str) -> set[int]:
    done = subprocess.run(["ip", "netns", "pids", ns], capture_output=True, text=True)
    return {int(p) for p in done.stdout.split()}


@pytest.mark.cores(0.5)
def test_a_campaign_runs_on_two_hosts_and_survives_losing_one(pair, cluster, tmp_path, capfd):
    started = campaign_on(pair, cluster, SMOKE, tmp_path / "two")
    _, stderr = started.communicate(timeout=300)
    assert started.returncode == 0, stderr
    rows = read_rows(tmp_path / "two")
    assert len(rows) == 4 and all(r["result"] == "pass" for r in rows), rows
    assert {r["host"] for r in rows} == {pair.addr_a, pair.addr_b}  # every row says where
    assert run_campaign(SMOKE, tmp_path / "one", workers=1) == 0
    one = {r["id"]: r["digest"] for r in read_rows(tmp_path / "one")}
    assert {r["id"]: r["digest"] for r in rows} == one

    raw = yaml.safe_load(SMOKE.read_text())
    raw.update(base=str(REPO / "configs" / "positioning_current.yaml"), duration=60, seeds=[1, 2])
    spec = tmp_path / "eight.yaml"
    spec.write_text(yaml.safe_dump(raw))
    out = tmp_path / "lost"
    driver = campaign_on(pair, cluster, spec, out)
    victim = None
    deadline = time.monotonic() + 120
    while victim is None:  # the first run that starts on the worker host
        assert time.monotonic() < deadline and driver.poll() is None, driver.communicate()
        on_b = namespace_pids(pair.b)
        for pid_file in (out / "runs").glob("*.pid"):
            try:
                pid = int(pid_file.read_text())
            except (OSError, ValueError):  # it ended, or is being written
                continue
            if pid in on_b:
                victim = pid_file.stem
                for process in on_b:  # the host dies: its raylet, agents and workers
                    os.kill(process, 9)
                break
        time.sleep(0.05)
    _, stderr = driver.communicate(timeout=300)
    assert driver.returncode == 0, stderr
    rows = read_rows(out)
    assert sorted(r["id"] for r in rows) == sorted({r["id"] for r in rows})  # none twice
    assert len(rows) == 8 and all(r["result"] == "pass" for r in rows), rows
    again = next(r for r in rows if r["id"] == victim)
    assert again["host"] == pair.addr_a  # run again on the host that is left
    assert f"{victim}: its Ray worker or host died" in stderr
    report = (out / "report.md").read_text()
    assert "## What happened on the way" in report and victim in report
    capfd.readouterr()
    assert run_campaign(spec, out, workers=1, resume=True) == 0
    assert "resume: 8 runs already complete, 0 to run" in capfd.readouterr().err
