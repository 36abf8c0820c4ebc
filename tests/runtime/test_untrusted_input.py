"""Malformed payloads on every input, from a foreign Zenoh client during a real-time
run, are dropped and counted, and the nodes keep their rate; the run still ends 0.

A raw zenoh-python client publishes one payload of each bad kind (not JSON, wrong type, missing
key, NaN literal, 1e999, oversize > 256 KiB, truncated) onto ``hil/demo/signal/raw`` (the
filter's input) and ``hil/demo/signal/filtered`` (the sink's input).
"""

from __future__ import annotations

import collections
import json
import time

import jsonschema
import pytest
import zenoh
from hil_testkit import (
    DEMO,
    MALFORMED_SIGNALS,
    listen,
    raw_client,
    read_mcap,
    run_hil_async,
    wait_for_sample,
)

from runtime.codec import builtin_schema_dir

pytestmark = pytest.mark.slow

DURATION_S = 5
TARGETS = {"signal/raw": "filter", "signal/filtered": "sink"}


@pytest.mark.cores(0.5)
def test_bad_payloads_are_dropped_counted_and_harmless(tmp_path, port):
    out = tmp_path / "untrusted.mcap"
    up = run_hil_async(
        "up", str(DEMO), "--clock", "realtime", "--duration", str(DURATION_S),
        "--set", "nodes.sink.stop_after=1000", "--record", str(out), *listen(port),
        cwd=tmp_path,
    )  # fmt: skip
    try:
        with raw_client(port) as session:
            assert wait_for_sample(session, "hil/demo/signal/filtered", timeout=30) is not None
            for topic in TARGETS:
                pub = session.declare_publisher(
                    f"hil/demo/{topic}",
                    congestion_control=zenoh.CongestionControl.BLOCK,
                    reliability=zenoh.Reliability.RELIABLE,
                )
                for _, payload, _ in MALFORMED_SIGNALS:
                    pub.put(payload)
                time.sleep(0.5)  # closing right after a put can drop what is still in flight
                pub.undeclare()
        stdout, stderr = up.communicate(timeout=DURATION_S + 60)
    finally:
        if up.poll() is None:
            up.kill()
            up.wait()
    assert up.returncode == 0, stdout + stderr
    assert f"duration {DURATION_S} s reached" in stdout

    expected = collections.Counter(reason for _, _, reason in MALFORMED_SIGNALS)
    rec = read_mcap(out)
    for topic, node in TARGETS.items():
        last = rec.decoded(f"stats/{node}")[-1]
        detail = {d["reason"]: d["count"] for d in last["reject_detail"] if d["topic"] == topic}
        assert detail == dict(expected), (node, last["reject_detail"])
        assert last["rejects"] == len(MALFORMED_SIGNALS), last
        assert last["overruns"] == 0 or last["overruns"] <= 0.01 * last["steps"], last
        for window in rec.decoded(f"stats/{node}")[1:]:  # the rate holds through the burst
            assert window["rate_hz"] == pytest.approx(window["period_hz"], abs=1), window
        log = (tmp_path / "untrusted.mcap.logs" / f"{node}.log").read_text()
        reported = [line for line in log.splitlines() if "dropped" in line and topic in line]
        assert len(reported) == 1, log  # once per burst, with key and reason
        assert MALFORMED_SIGNALS[0][2] in reported[0]
    assert rec.decoded("stats/source")[-1]["rejects"] == 0

    # The foreign messages are on the wire, so in the log; the stack's own stream is intact.
    validator = jsonschema.Draft202012Validator(
        json.loads((builtin_schema_dir() / "demo.Signal.json").read_text())
    )
    for topic in TARGETS:
        valid = [json.loads(m.data) for m in rec.messages[topic] if is_valid(validator, m.data)]
        assert len(rec.messages[topic]) - len(valid) == len(MALFORMED_SIGNALS), topic
        assert [m["seq"] for m in valid] == list(range(len(valid))), topic
        assert abs(len(valid) - DURATION_S * 50) <= 0.02 * DURATION_S * 50, (topic, len(valid))
    summary = rec.decoded("signal/summary")[-1]
    assert summary["received"] >= 0.97 * DURATION_S * 10, summary  # sink steps at 10 Hz


def is_valid(validator, data: bytes) -> bool:
    """Strict JSON (no NaN/Infinity literals, which ``jsonschema`` would let through) + schema."""
    try:
        return validator.is_valid(json.loads(data, parse_constant=reject_constant))
    except ValueError:
        return False


def reject_constant(text: str):
    raise ValueError(text)
