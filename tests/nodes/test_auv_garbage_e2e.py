"""Garbage on every input of a live AUV stack (real time, its process groups): the nodes keep
their rate, count every bad payload by topic and reason, and thrusters/cmd stays finite.

A bare Zenoh client publishes, on every input topic of every node, rounds of payloads that are
each invalid in one way (random bytes, wrong JSON, wrong type, 1e999, NaN, a missing or unknown
key, cut in half), and one oversize payload per topic spread over the rounds, while the stack
runs.
"""

from __future__ import annotations

import collections
import time

import pytest
import zenoh
from bad_input_kit import Oracle, finite_everywhere, garbage, inputs_of, oversize
from hil_testkit import (
    REPO,
    listen,
    pick_port,
    raw_client,
    read_mcap,
    run_hil_async,
    wait_for_sample,
)
from process_kit import stop_up

from runtime.codec import Registry, stamp_ns
from runtime.config import load

pytestmark = pytest.mark.slow

CONFIG = REPO / "configs" / "waypoints_current.yaml"
SAFETY = "nodes.thrusters.safety_inputs=true"
DURATION_S = 10
ROUNDS = 10
ROUND_S = 0.2


def test_garbage_on_every_input_keeps_the_rate(tmp_path):
    port = pick_port()
    stack = load(CONFIG, {"nodes.thrusters.safety_inputs": True})
    registry = Registry(stack.schema_dirs())
    targets = sorted({topic for _, topic in inputs_of(stack)})
    schemas = {t: registry.get(stack.nodes[n].inputs[t].type).schema for n, t in inputs_of(stack)}
    stamp = {"sec": 1, "nsec": 0}
    out = tmp_path / "garbage.mcap"
    up = run_hil_async(
        "up", str(CONFIG), "--clock", "realtime", "--duration", str(DURATION_S),
        "--set", SAFETY, "--record", str(out), *listen(port),
        cwd=tmp_path,
    )  # fmt: skip
    sent: collections.Counter = collections.Counter()
    try:
        with raw_client(port) as session:
            assert wait_for_sample(session, "hil/sirene/thrusters/cmd", timeout=60) is not None
            pubs = {
                t: session.declare_publisher(
                    f"hil/sirene/{t}",
                    congestion_control=zenoh.CongestionControl.BLOCK,
                    reliability=zenoh.Reliability.RELIABLE,
                )
                for t in targets
            }
            for k in range(ROUNDS):
                for topic in targets[k::ROUNDS]:  # the big ones spread over the rounds
                    pubs[topic].put(oversize(schemas[topic], stamp))
                    sent[(topic, "oversize")] += 1
                for topic in targets:
                    oracle = Oracle(schemas[topic])
                    for kind, data in garbage(schemas[topic], stamp):
                        assert not oracle.valid(data), (topic, kind)
                        pubs[topic].put(data)
                        sent[(topic, kind)] += 1
                time.sleep(ROUND_S)
        stdout, stderr = up.communicate(timeout=DURATION_S + 90)
    finally:
        stop_up(up)
    assert up.returncode == 0, stdout + stderr
    assert f"duration {DURATION_S} s reached" in stdout

    rec = read_mcap(out)
    per_topic = collections.Counter()
    for (topic, _), n in sent.items():
        per_topic[topic] += n
    for name, node in stack.nodes.items():
        stats = rec.decoded(f"stats/{name}")
        last = stats[-1]
        counted = collections.Counter()
        for d in last["reject_detail"]:
            counted[d["topic"]] += d["count"]
        for topic in node.inputs:
            assert counted[topic] == per_topic[topic], (name, topic, last["reject_detail"])
        nominal = last["period_hz"]
        rates = sorted(w["rate_hz"] for w in stats[1:-1])  # whole windows, under the garbage
        assert rates[len(rates) // 2] == pytest.approx(nominal, abs=1), (name, rates)
        assert rates[0] >= 0.85 * nominal, (name, rates)  # no window starves
        run_s = (stamp_ns(last) - stamp_ns(stats[0])) / 1e9 + 1.0  # the first window is 1 s
        assert abs(last["steps"] - nominal * run_s) <= 0.03 * nominal * run_s, last
    cmd_type = registry.get("auv.ThrusterCmd")
    commands = [registry.decode(cmd_type.name, m) for m in rec.payloads("thrusters/cmd")]
    own = [m for m in commands if isinstance(m, dict) and m["stamp"] != stamp]
    assert len(commands) - len(own) == per_topic["thrusters/cmd"]  # the garbage was on the wire
    assert [m["seq"] for m in own] == list(range(len(own)))  # the controller's own stream
    assert all(finite_everywhere(m) for m in own)
    assert abs(len(own) - 25 * DURATION_S) <= 0.03 * 25 * DURATION_S, len(own)
