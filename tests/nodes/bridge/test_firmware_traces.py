"""The ArduSub peer is held to traces of the real firmware (traces/*.json, recorded from ArduSub
SITL with ``firmware_trace.py record``): the same inputs give the same outputs, armed states and
failsafe texts, and a dead bridge's thrust stops (or holds) as it did at the firmware."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from ardusub_peer import ArduSubPeer
from bridge_kit import free_udp_port
from firmware_trace import SCENARIOS, TRACES, compared, run
from pymavlink import mavutil

pytestmark = pytest.mark.cores(0.5)  # the peer and the bridge wait on 50 Hz loops (0.12 cores)

RECORDED = sorted(TRACES.glob("*.json"))
NEUTRAL_TOLERANCE_S = 0.06
"""ArduSub's 50 Hz loops and this machine's scheduling, on either side."""


def test_every_scenario_has_a_firmware_trace():
    assert {path.stem for path in RECORDED} == set(SCENARIOS)


@pytest.mark.timing
@pytest.mark.parametrize("path", RECORDED, ids=lambda p: p.stem)
def test_the_peer_does_what_ardusub_did(path: Path):
    firmware = json.loads(path.read_text())
    scenario = SCENARIOS[firmware["scenario"]]
    assert firmware["params"] == scenario.params and firmware["receiver"] == scenario.receiver, (
        "the scenario changed since its trace was recorded: record it again"
    )
    port = free_udp_port()
    conn = mavutil.mavlink_connection(
        f"udpin:127.0.0.1:{port}", source_system=255, source_component=190
    )
    peer = ArduSubPeer(port, params=scenario.params, receiver=scenario.receiver)
    try:
        trace = run(conn, scenario, armable_timeout=10.0)
    finally:
        peer.close()
        conn.close()
    assert compared(trace) == compared(firmware)
    for ours, theirs in zip(trace["phases"], firmware["phases"], strict=True):
        if ours["name"] != "dead":
            continue
        if theirs["neutral_after"] is None:  # the firmware held the thrust: so must the peer
            assert ours["neutral_after"] is None, ours
        else:
            assert ours["neutral_after"] == pytest.approx(
                theirs["neutral_after"], abs=NEUTRAL_TOLERANCE_S
            )
