"""``hil topics`` and ``hil echo`` against a live stack, and a node started by hand with
``hil node`` joining a ``hil up --only`` run that waits for it."""

from __future__ import annotations

import json
import signal
import time
from pathlib import Path

import pytest
from hil_testkit import (
    DEMO,
    listen,
    live_demo,
    pick_port,
    read_mcap,
    run_hil,
    run_hil_async,
    wait_until_flowing,
)

from runtime.cli import STACKS_SIGNAL


@pytest.mark.slow
@pytest.mark.cores(0.5)
def test_topics_and_echo_see_a_live_stack(tmp_path: Path) -> None:
    port = pick_port()
    up = run_hil_async(
        "up",
        str(DEMO),
        "--clock",
        "realtime",
        "--duration",
        "60",
        "--no-record",
        *listen(port),
        cwd=tmp_path,
    )
    try:
        wait_until_flowing(port, "hil/demo/signal/summary")
        connect = ["--connect", f"tcp/127.0.0.1:{port}"]
        topics = run_hil("topics", *connect, "--duration", "2", cwd=tmp_path, timeout=30)
        echo = run_hil(
            "echo",
            "signal/summary",
            "--vehicle",
            "demo",
            *connect,
            "--count",
            "2",
            "--timeout",
            "5",
            cwd=tmp_path,
            timeout=30,
        )
    finally:
        up.send_signal(signal.SIGINT)  # the stack ran long enough: end it now
        up.communicate(timeout=60)
    assert topics.returncode == 0, topics.stderr
    rates = {
        line.split()[0]: float(line.split()[1])
        for line in topics.stdout.splitlines()[1:]
        if line.startswith("hil/")
    }
    assert 40 <= rates["hil/demo/signal/raw"] <= 55
    assert 7 <= rates["hil/demo/signal/summary"] <= 12
    assert "hil/demo/stats/filter" in rates
    assert echo.returncode == 0, echo.stderr
    bodies = [json.loads(b.split("\n", 1)[1]) for b in echo.stdout.split("--- ")[1:]]
    assert len(bodies) == 2
    assert bodies[1]["seq"] == bodies[0]["seq"] + 1


def test_echo_gives_up_when_nothing_is_published(tmp_path: Path) -> None:
    port = pick_port()
    up = run_hil_async(
        "up",
        str(DEMO),
        "--clock",
        "realtime",
        "--duration",
        "60",
        "--no-record",
        *listen(port),
        cwd=tmp_path,
    )
    try:
        wait_until_flowing(port)
        echo = run_hil(
            "echo",
            "no/such/topic",
            "--connect",
            f"tcp/127.0.0.1:{port}",
            "--timeout",
            "1",
            cwd=tmp_path,
            timeout=30,
        )
    finally:
        up.send_signal(signal.SIGINT)
        up.communicate(timeout=60)
    assert echo.returncode == 1
    assert echo.stdout == ""


def test_a_running_stack_prints_its_stacks_on_request_and_goes_on(tmp_path: Path) -> None:
    with live_demo(tmp_path) as run:
        run.up.send_signal(STACKS_SIGNAL)
        time.sleep(0.5)
        assert run.up.poll() is None, "hil up ended on the stacks signal"
    assert "Current thread" in run.stderr and "in cmd_up" in run.stderr, run.stderr[-2000:]
    assert run.up.returncode == 130, run.stderr[-2000:]


@pytest.mark.slow
def test_a_node_started_by_hand_joins_the_run(tmp_path: Path) -> None:
    port = pick_port()
    path = tmp_path / "only.mcap"
    up = run_hil_async(
        "up", str(DEMO), "--only", "source,sink", "--record", str(path), *listen(port), cwd=tmp_path
    )
    time.sleep(1.0)
    node = run_hil(
        "node",
        "filter",
        "--config",
        str(DEMO),
        "--connect",
        f"tcp/127.0.0.1:{port}",
        cwd=tmp_path,
        timeout=120,
    )
    out, err = up.communicate(timeout=120)
    assert up.returncode == 0, out + err
    assert node.returncode == 0, node.stderr
    rec = read_mcap(path)
    assert len(rec.payloads("signal/filtered")) == len(rec.payloads("signal/raw")) == 501
