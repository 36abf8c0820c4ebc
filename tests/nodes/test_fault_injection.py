"""Fault injection end to end: every fault type on the sensors is seen in the MCAP of a real
``hil up`` run (garbage as bad bytes on the Zenoh wire), each start and end is logged on
``faults/events/sensors``, and ``hil fault`` injects one at run time.

The stack is the noiseless way-point run, so a clean sensor sample equals the truth one base
tick (20 ms) before it and any difference is the fault's doing.
"""

from __future__ import annotations

import json
import math
import time
from pathlib import Path

import pytest
from hil_testkit import LiveHil, listen, pick_port, raw_client, read_mcap, run_hil, wait_for_sample

from runtime import config

pytestmark = pytest.mark.slow

REPO = Path(__file__).resolve().parents[2]
BASE = REPO / "configs" / "waypoints_current_noiseless.yaml"
NS = 1_000_000_000
TICK = 0.02

STACK = f"""
extends: {BASE}
name: faults_e2e
nodes:
  sensors:
    position:
      faults:
        - {{type: stuck, start: 4, duration: 2}}
        - {{type: slow, start: 8, duration: 2, divisor: 5}}
        - {{type: delayed, start: 12, duration: 2, latency: 0.5}}
        - {{type: "off", start: 16, duration: 2}}
    heading:
      faults:
        - {{type: garbage, start: 4, duration: 1, garbage: bytes}}
        - {{type: garbage, start: 6, duration: 1, garbage: types}}
        - {{type: wrong, start: 10, duration: 2, offset: 0.3}}
    velocity:
      faults:
        - {{type: wrong, start: 4, duration: 2, scale: 2.0}}
    gyro:
      faults:
        - {{type: intermittent, start: 4, duration: 4, p: 0.5}}
"""


def at(messages, epoch: int) -> dict[float, object]:
    """Messages by run time of their MCAP publish time (raw bytes kept as bytes)."""
    out = {}
    for m in messages:
        try:
            value = json.loads(m.data)
        except ValueError:
            value = m.data
        out[round((m.publish_time - epoch) / NS, 3)] = value
    return out


def window(series: dict, start: float, end: float) -> dict:
    return {t: v for t, v in series.items() if start <= t < end - 1e-6}


@pytest.fixture(scope="module")
def faulty_run(tmp_path_factory) -> dict:
    tmp = tmp_path_factory.mktemp("faults")
    stack = tmp / "faults.yaml"
    stack.write_text(STACK)
    out = tmp / "faults.mcap"
    done = run_hil(
        "up", str(stack), "--clock", "lockstep", "--duration", "20", "--record", str(out),
        "--epoch-ns", "1000", *listen(pick_port()), cwd=tmp,
    )  # fmt: skip
    assert done.returncode == 0, done.stdout + done.stderr
    rec = read_mcap(out)
    epoch = 1000
    topic = {name: at(rec.messages[name], epoch) for name in rec.messages}
    return {"rec": rec, "t": topic, "stderr": done.stderr}


def truth_before(truth: dict, t: float) -> dict:
    return truth[round(t - TICK, 3)]


def test_every_fault_type_is_seen_in_the_mcap(faulty_run):
    t = faulty_run["t"]
    truth, pos, head = t["truth/state"], t["sensors/position"], t["sensors/heading"]
    vel, gyro = t["sensors/velocity"], t["sensors/gyro"]
    for when, fix in window(pos, 0, 4).items():  # clean before any fault
        assert fix["x"] == truth_before(truth, when)["x"]
    stuck = window(pos, 4, 6)
    assert len(stuck) == 20 and len({(f["x"], f["y"]) for f in stuck.values()}) == 1
    assert stuck[4.0]["x"] == pos[3.9]["x"] != truth_before(truth, 5.9)["x"]
    assert len(window(pos, 8, 10)) == 4, "slow: 10 Hz / 5 over 2 s"
    for when, fix in window(pos, 12.5, 14).items():  # delayed by 0.5 s
        assert fix["x"] == pytest.approx(truth_before(truth, when - 0.5)["x"])
    assert len(window(pos, 12, 12.5)) == 0
    assert window(pos, 16, 18) == {}, "off: no fix for 2 s"
    assert len(window(pos, 18, 20)) == 20
    raw = window(head, 4, 5)
    assert len(raw) == 25 and all(isinstance(v, bytes) and v[:1] == b"\xff" for v in raw.values())
    typed = window(head, 6, 7)
    assert len(typed) == 25 and all(isinstance(v, dict) and v["seq"] == -1 for v in typed.values())
    for when, h in window(head, 10, 12).items():
        clean = math.remainder(truth_before(truth, when)["psi"], math.tau)
        assert h["psi"] == pytest.approx(clean + 0.3)
    for when, v in window(vel, 4, 6).items():
        assert v["u_r"] == pytest.approx(2.0 * truth_before(truth, when)["u_r"])
    kept = len(window(gyro, 4, 8))
    assert 60 < kept < 140, f"intermittent p = 0.5: kept {kept} of 200"
    assert len(window(gyro, 8, 12)) == 200


def test_garbage_reached_navigation_over_the_wire_and_was_rejected(faulty_run):
    stats = [s for s in faulty_run["rec"].decoded("stats/navigation")]
    detail = {(d["topic"], d["reason"]): d["count"] for d in stats[-1]["reject_detail"]}
    assert detail.get(("sensors/heading", "malformed")) == 25
    assert detail.get(("sensors/heading", "schema")) == 25


def test_every_fault_start_and_end_is_logged(faulty_run):
    events = [e for m in faulty_run["rec"].decoded("faults/events/sensors") for e in m["events"]]
    seen = {(e["target"], e["fault"], e["event"], e["t"]) for e in events}
    expected = {
        ("position", "stuck", 4.0, 6.0),
        ("position", "slow", 8.0, 10.0),
        ("position", "delayed", 12.0, 14.0),
        ("position", "off", 16.0, 18.0),
        ("heading", "garbage", 4.0, 5.0),
        ("heading", "garbage", 6.0, 7.0),
        ("heading", "wrong", 10.0, 12.0),
        ("velocity", "wrong", 4.0, 6.0),
        ("gyro", "intermittent", 4.0, 8.0),
    }
    for target, kind, start, end in expected:
        assert (target, kind, "start", start) in seen, (target, kind)
        assert (target, kind, "end", end) in seen, (target, kind)
    assert len(events) == 2 * len(expected)


def test_shipped_fault_configs_load():
    for path in sorted((REPO / "configs" / "faults").glob("*.yaml")):
        config.load(path)


def test_hil_fault_at_run_time(tmp_path):
    port = pick_port()
    out = tmp_path / "rt.mcap"
    up = LiveHil(
        "up", str(BASE), "--clock", "realtime", "--duration", "8", "--record", str(out),
        *listen(port), cwd=tmp_path,
    )  # fmt: skip
    ep = ["--connect", f"tcp/127.0.0.1:{port}"]
    try:
        with raw_client(port) as session:
            assert wait_for_sample(session, "hil/sirene/sensors/position", 30) is not None
        time.sleep(1.0)
        asked = time.time_ns()
        ok = run_hil("fault", "sensors", "off", "--target", "position", "--duration", "1.5", *ep,
                     cwd=tmp_path)  # fmt: skip
        answered = time.time_ns()
        bad_node = run_hil("fault", "sonar", "off", "--target", "x", *ep, cwd=tmp_path)
        bad_target = run_hil("fault", "sensors", "stuck", "--target", "sonar", *ep, cwd=tmp_path)
        code = up.wait(timeout=60)
    finally:
        up.kill()
    assert code == 0, up.text()
    assert ok.returncode == 0 and ok.stdout.startswith("accepted: off on sensors/position")
    assert bad_node.returncode == 1 and "no node 'sonar'" in bad_node.stdout
    assert bad_target.returncode == 0  # the orchestrator passes it on; the node refuses it
    rec = read_mcap(out)
    epoch = int(rec.metadata["run"]["epoch_ns"])
    (command, _) = rec.decoded("faults/inject/sensors")
    start = command["fault"]["start"]
    # scheduled when the orchestrator took the request: after the command was run, before it
    # answered (however long the command took to start on a loaded host)
    assert (asked - epoch) / NS - 0.001 <= start <= (answered - epoch) / NS + 0.001, start
    events = [e for m in rec.decoded("faults/events/sensors") for e in m["events"]]
    kinds = [(e["fault"], e["event"], e["source"]) for e in events]
    assert sorted(kinds) == [
        ("off", "end", "runtime"),
        ("off", "start", "runtime"),
        ("stuck", "rejected", "runtime"),
    ]
    pos = at(rec.messages["sensors/position"], epoch)
    assert window(pos, start + 0.1, start + 1.4) == {}
    assert len(window(pos, start + 1.6, start + 2.6)) >= 8


def test_thruster_faults_lost_weak_stuck_and_garbage(tmp_path):
    out = tmp_path / "thr.mcap"
    done = run_hil(
        "sim", str(REPO / "configs" / "faults" / "thrusters.yaml"), "--duration", "25",
        "--record", str(out), "--epoch-ns", "1000", "--quiet",
        "--set", "nodes.thrusters.time_constant=0", cwd=tmp_path,
    )  # fmt: skip
    assert done.returncode == 0, done.stderr
    rec = read_mcap(out)
    state = at(rec.messages["thrusters/state"], 1000)
    cmds = sorted(at(rec.messages["thrusters/cmd"], 1000).items())

    def cmd_before(t: float) -> list[float]:
        return [c for when, c in cmds if when < t - 1e-6][-1]["thrust"]

    for t, s in window(state, 5.1, 10).items():  # left weak: half its command
        assert s["thrust"][0] == pytest.approx(0.5 * cmd_before(t)[0], abs=1e-6)
        assert s["thrust"][1] == pytest.approx(cmd_before(t)[1], abs=1e-6)
    assert all(s["thrust"][0] == 0.0 for s in window(state, 12, 15).values())
    assert any(s["thrust"][1] != 0.0 for s in window(state, 12, 15).values())
    stuck = {tuple(s["thrust"])[1] for s in window(state, 17, 20).values()}
    assert len(stuck) == 1
    garbage = window(state, 22, 23)
    assert len(garbage) == 50 and all(isinstance(v, bytes) for v in garbage.values())
    events = [e for m in rec.decoded("faults/events/thrusters") for e in m["events"]]
    assert [(e["target"], e["fault"], e["event"]) for e in events] == [
        ("left", "wrong", "start"), ("left", "wrong", "end"), ("left", "off", "start"),
        ("left", "off", "end"), ("right", "stuck", "start"), ("right", "stuck", "end"),
        ("both", "garbage", "start"), ("both", "garbage", "end"),
    ]  # fmt: skip
