"""The AUV stack end to end over Zenoh: lockstep equals in-process bit for bit, real time runs.

Both tests run real ``hil`` processes on their own loopback port and judge the MCAP files the
runs wrote.
"""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from hil_testkit import (
    EPOCH_NS,
    Recording,
    assert_same_stream,
    listen,
    pick_port,
    read_mcap,
    run_hil,
)

COMMON = ["--duration", "40", "--epoch-ns", str(EPOCH_NS)]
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


@pytest.fixture(scope="module")
def sim_recording(tmp_path_factory: pytest.TempPathFactory) -> Recording:
    """40 s of the way-point mission with current under ``hil sim``, the reference."""
    tmp = tmp_path_factory.mktemp("sim")
    done = run_hil(
        "sim", "waypoints_current", "--record", str(tmp / "sim.mcap"), "--quiet", *COMMON, cwd=tmp
    )
    assert done.returncode == 0, done.stderr
    return read_mcap(tmp / "sim.mcap")


@pytest.mark.slow
@pytest.mark.parametrize("processes", ["config", "per-node"])
def test_lockstep_stream_equals_inprocess(
    tmp_path: Path, sim_recording: Recording, processes: str
) -> None:
    """Same config and seed, with the stack's process groups and with one process per node:
    same topics, counts, order, payload bytes (floats bit-exact) and times."""
    up = tmp_path / "up.mcap"
    done = run_hil(
        "up", "waypoints_current", "--clock", "lockstep", "--processes", processes,
        "--record", str(up), *COMMON, *listen(pick_port()), cwd=tmp_path, timeout=300,
    )  # fmt: skip
    assert done.returncode == 0, done.stdout + done.stderr
    a, b = sim_recording, read_mcap(up)
    assert set(a.data_topics()) >= AUV_TOPICS
    assert_same_stream(a, b)
    assert len(a.payloads("truth/state")) == 40 * 50
    nodes = set(json.loads(b.metadata["graph"]["json"]))
    grouped = {"plant", "navigation", "controller", "supervisor"}
    started = {p.stem for p in Path(str(up) + ".logs").glob("*.log")} - {"recorder"}
    assert started == (grouped if processes == "config" else nodes)


@pytest.mark.slow
@pytest.mark.cores(0.5)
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
