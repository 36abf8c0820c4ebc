"""The AUV stack end to end over Zenoh: lockstep equals in-process bit for bit, real time runs.

Both tests run real ``hil`` processes on their own loopback port and judge the MCAP files the
runs wrote.
"""

from __future__ import annotations

from pathlib import Path

import pytest
from hil_testkit import EPOCH_NS, listen, pick_port, read_mcap, run_hil

AUV_TOPICS = {
    "truth/state",
    "thrusters/cmd",
    "thrusters/state",
    "sensors/position",
    "sensors/heading",
    "sensors/velocity",
    "sensors/gyro",
    "nav/state",
    "nav/current",
    "mission/target",
    "mission/status",
    "control/debug",
}


@pytest.mark.slow
def test_lockstep_stream_equals_inprocess(tmp_path: Path) -> None:
    """Same config and seed: same topics, counts, order and payload bytes (floats bit-exact)."""
    sim, up = tmp_path / "sim.mcap", tmp_path / "up.mcap"
    common = ["--duration", "40", "--epoch-ns", str(EPOCH_NS)]
    done = run_hil(
        "sim", "waypoints_current", "--record", str(sim), "--quiet", *common, cwd=tmp_path
    )
    assert done.returncode == 0, done.stderr
    done = run_hil(
        "up",
        "waypoints_current",
        "--clock",
        "lockstep",
        "--record",
        str(up),
        *common,
        *listen(pick_port()),
        cwd=tmp_path,
        timeout=300,
    )
    assert done.returncode == 0, done.stdout + done.stderr
    a, b = read_mcap(sim), read_mcap(up)
    assert set(a.data_topics()) >= AUV_TOPICS
    assert a.data_topics() == b.data_topics()
    for topic in a.data_topics():
        assert len(a.payloads(topic)) == len(b.payloads(topic)), topic
        assert a.digest(topic) == b.digest(topic), f"{topic}: streams differ"
    assert len(a.payloads("truth/state")) == 40 * 50


@pytest.mark.slow
def test_realtime_positioning_runs_end_to_end(tmp_path: Path) -> None:
    """A 20 s positioning run on the wall clock: every topic at its rate, the vehicle moving."""
    path = tmp_path / "rt.mcap"
    done = run_hil(
        "up",
        "positioning_current",
        "--clock",
        "realtime",
        "--duration",
        "20",
        "--record",
        str(path),
        *listen(pick_port()),
        cwd=tmp_path,
        timeout=120,
    )
    assert done.returncode == 0, done.stdout + done.stderr
    rec = read_mcap(path)
    assert set(rec.data_topics()) >= AUV_TOPICS
    rates = {"truth/state": 50, "thrusters/cmd": 25, "sensors/position": 10, "nav/state": 50}
    for topic, hz in rates.items():
        n = len(rec.payloads(topic))
        assert abs(n - 20 * hz) <= 0.03 * 20 * hz + 2, f"{topic}: {n} messages in 20 s"
    truth = rec.decoded("truth/state")
    assert truth[-1]["x"] > truth[0]["x"] + 1.0, "the vehicle did not move towards the target"
    cmd = rec.decoded("thrusters/cmd")
    assert any(not c["failsafe"] for c in cmd), "the controller never commanded thrust"
    assert "final distance to the last point" in done.stdout
