"""Health: restart policies with back-off, failsafe within a bounded time, and resume.

Real ``hil up`` runs on loopback in real time; nodes are killed with SIGKILL and the run's MCAP
is judged afterwards. The figures (SIGKILL of the controller to zero thrust at
the thrusters, and time to restart) are printed from here.
"""

from __future__ import annotations

import os
import signal
import time

import numpy as np
import pytest
from hil_testkit import (
    DEMO,
    LiveHil,
    listen,
    node_pid,
    raw_client,
    read_mcap,
    wait_for_sample,
    wait_until_flowing,
)

from runtime.executors import EXIT_RUNTIME

pytestmark = pytest.mark.slow

KILLS = 10
ZERO_THRUST_WITHIN_S = 0.3
"""Bound on SIGKILL of the controller -> zero thrust: the thrusters' watchdog is 3 controller
periods (0.12 s), plus a thrusters period and scheduling on a loaded 2-core machine."""
FAILSAFE_WITHIN_S = 1.0
"""Bound on SIGKILL of navigation -> mission/status failsafe: exit seen within 50 ms,
health published at once, the supervisor steps at 5 Hz."""


def wait_until(predicate, timeout: float, step: float = 0.05) -> bool:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if predicate():
            return True
        time.sleep(step)
    return False


def count(up: LiveHil, needle: str) -> int:
    return up.text().count(needle)


def stamp_s(message: dict, epoch_ns: int) -> float:
    return (message["stamp"]["sec"] * 1_000_000_000 + message["stamp"]["nsec"] - epoch_ns) / 1e9


@pytest.mark.cores(0.5)
def test_restart_with_backoff_failsafe_and_resume(tmp_path, port):
    out = tmp_path / "health.mcap"
    up = LiveHil(
        "up", "waypoints_current", "--clock", "realtime", "--duration", "200",
        "--record", str(out), *listen(port),
        "--set", "nodes.thrusters.time_constant=0",
        "--set", "nodes.controller.on_failure={restart: 10, backoff: 0.3, factor: 1}",
        "--set", "nodes.navigation.on_failure={restart: 2, backoff: 0.5, factor: 2}",
        cwd=tmp_path,
    )  # fmt: skip
    kills: list[tuple[str, int]] = []
    try:
        with raw_client(port) as session:
            assert wait_for_sample(session, "hil/sirene/thrusters/state", 30) is not None
        time.sleep(3.0)  # the controller commands thrust

        def kill(name: str) -> None:
            pid = node_pid(up.popen.pid, name)
            assert pid is not None, up.text()
            kills.append((name, time.time_ns()))
            os.kill(pid, signal.SIGKILL)

        for i in range(KILLS):
            kill("controller")
            assert wait_until(lambda i=i: count(up, "controller is back") > i, 20), up.text()
            time.sleep(1.5)  # back and healthy: the mission resumes and thrust comes back
        for i in range(3):  # two restarts after 0.5 s and 1 s, then the policy gives up
            kill("navigation")
            if i < 2:
                assert wait_until(lambda i=i: count(up, "navigation is back") > i, 20), up.text()
                time.sleep(1.5)
        code = up.wait(timeout=60)
    finally:
        up.kill()
    text = up.text()
    assert code == EXIT_RUNTIME, text
    assert "navigation exited with code -9; gave up after 2 restart(s)" in text, text

    rec = read_mcap(out)
    epoch = int(rec.metadata["run"]["epoch_ns"])
    states = [(stamp_s(m, epoch), m) for m in rec.decoded("thrusters/state")]
    statuses = [(stamp_s(m, epoch), m) for m in rec.decoded("mission/status")]
    health = [(stamp_s(m, epoch), m) for m in rec.decoded("health/nodes")]

    to_zero, to_restart, to_failsafe = [], [], []
    for name, kill_ns in kills:
        t_kill = (kill_ns - epoch) / 1e9
        if name == "controller":
            zero = next(t for t, m in states if t > t_kill and m["thrust"] == [0.0, 0.0])
            to_zero.append(zero - t_kill)
        died = next(
            t
            for t, m in health
            if t >= t_kill - 0.05 and m["node"] == name and m["event"] in ("died", "failed")
        )
        back = next(
            (t for t, m in health if t > died and m["event"] == "back" and m["node"] == name), None
        )
        if back is None:
            continue  # the last kill: the policy gave up and the run ended at once
        to_restart.append((name, back - t_kill))
        t_safe, failsafe = next(
            (t, m) for t, m in statuses if t > t_kill and m["state"] == "failsafe"
        )
        assert name in failsafe["reason"], failsafe  # mission/status says why
        to_failsafe.append(t_safe - t_kill)
        before = [m for t, m in statuses if t < t_kill][-1]
        resumed = next(m for t, m in statuses if t > back and m["state"] == "running")
        assert resumed["sigma"] >= before["sigma"], (before, resumed)  # same way-point on
        moving = [m for t, m in states if back + 1.0 < t < back + 1.4]
        assert any(m["thrust"] != [0.0, 0.0] for m in moving), "thrust did not come back"

    z = np.asarray(to_zero)
    ctl = np.asarray([d for n, d in to_restart if n == "controller"])
    print(
        f"\nSIGKILL controller -> zero thrust at thrusters/state over {len(z)} kills: "
        f"p50 {1e3 * np.median(z):.0f} ms, max {1e3 * z.max():.0f} ms"
    )
    print(
        f"SIGKILL controller -> back (token again; back-off 0.3 s included) over {len(ctl)}: "
        f"p50 {np.median(ctl):.2f} s, max {ctl.max():.2f} s"
    )
    print(
        f"SIGKILL -> mission/status failsafe: p50 {1e3 * np.median(to_failsafe):.0f} ms, "
        f"max {1e3 * max(to_failsafe):.0f} ms"
    )
    assert len(z) == KILLS and z.max() < ZERO_THRUST_WITHIN_S
    assert max(to_failsafe) < FAILSAFE_WITHIN_S
    assert len(ctl) == KILLS

    # back-off: navigation's restarts waited 0.5 s, then 1.0 s (factor 2)
    nav = [(t, m) for t, m in health if m["node"] == "navigation"]
    died = [t for t, m in nav if m["event"] == "died"]
    restarting = [t for t, m in nav if m["event"] == "restarting"]
    waits = [r - d for d, r in zip(died, restarting, strict=False)]
    assert len(waits) == 2, nav
    assert waits[0] == pytest.approx(0.5, abs=0.15) and waits[1] == pytest.approx(1.0, abs=0.15)
    assert [m["event"] for t, m in nav][-1] == "failed"
    last = health[-1][1]
    ctl_entry = next(e for e in last["nodes"] if e["name"] == "controller")
    assert ctl_entry["restarts"] == KILLS and ctl_entry["deaths"] == KILLS


def test_lockstep_does_not_restart_and_says_why(tmp_path, port):
    up = LiveHil(
        "up", str(DEMO), "--clock", "lockstep", "--duration", "300", "--no-record",
        "--set", "nodes.sink.stop_after=1000",
        "--set", "nodes.filter.on_failure={restart: 3, backoff: 0.1}",
        *listen(port), cwd=tmp_path,
    )  # fmt: skip
    try:
        wait_until_flowing(port)
        pid = node_pid(up.popen.pid, "filter")
        assert pid is not None
        os.kill(pid, signal.SIGKILL)
        code = up.wait(timeout=60)
    finally:
        up.kill()
    assert code == EXIT_RUNTIME, up.text()
    assert "lockstep cannot restart a node" in up.text(), up.text()
