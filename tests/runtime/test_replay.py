"""``hil replay`` re-drives a live node: same recorded inputs, same outputs.

A lockstep run is recorded; then ``hil replay`` serves nav/state, nav/current and
mission/target (and a real-time clock with the recorded epoch) to a freshly started
``hil node controller``, while a bare Zenoh client records what the controller publishes. Every
new thrusters/cmd must equal the recorded one of the same stamp, and the replay must not
publish the topics the live controller owns.
"""

from __future__ import annotations

import json
import threading

import pytest
from check_fixtures import SCENARIO
from hil_testkit import LiveHil, listen, pick_port, raw_client, read_mcap, run_hil

from runtime.replay import live_outputs, load

pytestmark = pytest.mark.slow

DURATION = 20.0
RATE = 1.0
"""Replay at the recorded pace: the live controller then has a whole 40 ms period per step, so a
loaded machine does not make it skip one (a skipped step changes every later command)."""
INPUTS = ["nav/state", "nav/current", "mission/target"]


def test_live_outputs_follow_the_recorded_graph() -> None:
    graph = {"controller": {"outputs": {"thrusters/cmd": {}, "control/debug": {}}}, "x": {}}
    assert live_outputs({"controller", "recorder"}, graph) == {
        "thrusters/cmd": "controller",
        "control/debug": "controller",
        "stats/controller": "controller",
    }


@pytest.mark.cores(0.5)
@pytest.mark.timing  # the live controller keeps up with a real-time replay, or a step differs
def test_replayed_inputs_reproduce_the_recorded_commands(tmp_path) -> None:
    recorded = tmp_path / "run.mcap"
    up = run_hil(
        "up",
        SCENARIO,
        "--duration",
        str(DURATION),
        "--record",
        str(recorded),
        "--status-period",
        "100",
        *listen(pick_port()),
        cwd=tmp_path,
        timeout=180,
    )
    assert up.returncode == 0, up.stdout + up.stderr
    original = {
        (m["stamp"]["sec"], m["stamp"]["nsec"]): m
        for m in read_mcap(recorded).decoded("thrusters/cmd")
    }
    assert len(load(recorded, INPUTS, None, None).messages) > 1000

    port = pick_port()
    endpoint = f"tcp/127.0.0.1:{port}"
    replay = LiveHil(
        "replay",
        str(recorded),
        "--rate",
        str(RATE),
        "--topics",
        *INPUTS,
        "--listen",
        endpoint,
        "--wait-for",
        "controller",
        "--quiet",
        cwd=tmp_path,
    )
    got: dict[str, list[bytes]] = {"thrusters/cmd": [], "nav/state": [], "control/debug": []}
    lock = threading.Lock()
    controller = None
    session = None
    try:
        session = _connect(port)
        subs = [
            session.declare_subscriber(f"hil/sirene/{topic}", _collect(got[topic], lock))
            for topic in got
        ]
        controller = LiveHil(
            "node", "controller", "--config", SCENARIO, "--connect", endpoint, cwd=tmp_path
        )
        assert replay.wait(DURATION / RATE + 60) == 0, replay.text()
        assert controller.wait(30) == 0, controller.text()
        del subs
    finally:
        replay.kill()
        if controller is not None:
            controller.kill()
        if session is not None:
            session.close()
    assert "not replaying thrusters/cmd: published live by controller" in replay.text()
    assert got["nav/state"], "nothing replayed"
    assert got["control/debug"], "the live controller published no control/debug"
    fresh = [json.loads(d) for d in got["thrusters/cmd"]]
    matched = 0
    for cmd in fresh:
        old = original.get((cmd["stamp"]["sec"], cmd["stamp"]["nsec"]))
        if old is None:
            continue
        matched += 1
        for key in ("tau_u", "tau_r"):
            assert cmd[key] == pytest.approx(old[key], rel=1e-9, abs=1e-9), (cmd, old)
        assert cmd["thrust"] == pytest.approx(old["thrust"], rel=1e-9, abs=1e-9)
        assert cmd["failsafe"] == old["failsafe"]
    assert matched >= 0.95 * len(original), (matched, len(original), len(fresh))
    moving = [c for c in fresh if not c["failsafe"]]
    assert len(moving) > 0.5 * len(fresh), "the controller never got its inputs"


def _connect(port: int):
    """A bare client on the replay's router, retried until the router listens."""
    import time

    deadline = time.monotonic() + 30
    while True:
        try:
            return raw_client(port)
        except Exception:
            if time.monotonic() > deadline:
                raise
            time.sleep(0.1)


def _collect(into: list[bytes], lock: threading.Lock):
    def on_sample(sample) -> None:
        with lock:
            into.append(sample.payload.to_bytes())

    return on_sample
