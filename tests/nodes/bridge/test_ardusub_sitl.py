"""The bridge against real ArduSub SITL, every row of docs/thruster-protocol.md's table.

Optional: runs when ARDUSUB_BIN (an ArduSub SITL binary) and SUB_PARM (its
Tools/autotest/default_params/sub.parm) are set, inside a loopback-only network namespace of
its own (``unshare -n``: SITL binds 0.0.0.0). See the README, "Real thrusters".
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from nodes.bridge.thrustmap import ThrustMap

ROWS = Path(__file__).with_name("sitl_rows.py")
MAP = ThrustMap.from_config({"map": "t200", "scale": 30.0})
NEUTRAL_S = 0.2
"""Documented bound from a dead bridge to neutral at the motors: the watchdog (0.12 s), one
of ArduSub's 50 Hz loops and the telemetry's own period (SERVO_OUTPUT_RAW at 50 Hz)."""

pytestmark = [
    pytest.mark.sitl,
    pytest.mark.skipif(
        not (os.environ.get("ARDUSUB_BIN") and os.environ.get("SUB_PARM")),
        reason="ARDUSUB_BIN and SUB_PARM are not set (an ArduSub SITL build is needed)",
    ),
    pytest.mark.skipif(shutil.which("unshare") is None, reason="no unshare (util-linux)"),
]


@pytest.fixture(scope="module")
def rows(tmp_path_factory) -> dict[str, dict]:
    out = tmp_path_factory.mktemp("sitl") / "rows.json"
    script = f"ip link set lo up && exec {sys.executable} {ROWS} --out {out}"
    done = subprocess.run(["unshare", "-n", "sh", "-c", script], timeout=1800)
    assert done.returncode == 0
    results = {row["row"]: row for row in json.loads(out.read_text())}
    print(json.dumps(results, indent=1))
    return results


def pwm(thrust: list[float]) -> list[int]:
    return [MAP.setpoint(F, "pwm") for F in thrust]


def test_passthrough_with_a_receiver_moves_the_two_thrusters_and_stops_when_killed(rows):
    row = rows["passthrough-receiver-kill-node"]
    assert row["armed"] and row["moving_before"], row
    others = {tuple(phase["servo"][2:8]) for phase in row["phases"]}
    assert len(others) == 1, others  # SERVO3-8 still in every phase
    for phase in row["phases"]:
        assert phase["servo"][:2] == pwm(phase["thrust"])
    assert row["neutral_s"] is not None and row["neutral_s"] <= NEUTRAL_S, row
    assert row["disarm_s"] is not None  # the GCS failsafe, FS_GCS_TIMEOUT later


def test_passthrough_without_a_receiver_is_refused_at_arming(rows):
    row = rows["passthrough-no-receiver"]
    assert not row["armed"]
    assert "ArduSub reports no RC receiver (RC_CHANNELS with 0 channels)" in row["said"]
    assert row["said"].endswith("use output: manual_control, or connect an RC receiver")
    assert row["servo"][:2] == [1500, 1500]


def test_the_default_pilot_map_is_refused_in_full(rows):
    row = rows["passthrough-default-rcmap"]
    assert not row["armed"]
    assert "RCMAP_PITCH is 1: that channel carries a thruster" in row["said"]
    assert row["said"].endswith("would also read it as pilot input")  # the whole sentence


@pytest.mark.parametrize("name", ["manual-no-receiver-kill-node", "manual-receiver-kill-node"])
def test_manual_control_puts_the_maps_pulse_widths_on_the_two_thrusters(rows, name):
    row = rows[name]
    assert row["armed"] and row["moving_before"], row
    for phase in row["phases"]:
        left, right = phase["servo"][1], phase["servo"][0]  # SERVO2 motor 2, SERVO1 motor 1
        want = pwm(phase["thrust"])
        assert abs(left - want[0]) <= 1 and abs(right - want[1]) <= 1, phase
        assert phase["servo"][2] == 1500  # the vertical thruster never moves
    assert row["neutral_s"] is not None and row["neutral_s"] <= NEUTRAL_S, row
    if not row["receiver"]:
        assert row["disarm_s"] is not None and row["disarm_s"] <= NEUTRAL_S + 0.5, row
        assert any(text == "Lost manual control" for _, text in row["texts_after"])


def test_manual_control_full_command_reaches_full_thrust(rows):
    phases = {
        tuple(p["thrust"]): p["servo"] for p in rows["manual-no-receiver-kill-node"]["phases"]
    }
    assert phases[1545.0, 1545.0][:2] == [1900, 1900]
    assert phases[1545.0, -1197.0][:2] == [1100, 1900]  # right astern, left ahead


@pytest.mark.parametrize(
    "name",
    [
        "manual-no-receiver-stop-node",
        "manual-no-receiver-kill-up",
        "manual-no-receiver-interrupt-up",
    ],
)
def test_every_end_of_the_bridge_leaves_the_motors_neutral(rows, name):
    row = rows[name]
    assert row["armed"] and row["moving_before"], row
    assert row["neutral_s"] is not None and row["neutral_s"] <= NEUTRAL_S, row
    assert row["disarm_s"] is not None and row["disarm_s"] <= 1.0, row
    assert row["servo_after"][:3] == [1500, 1500, 1500]


def test_a_low_pilot_gain_is_refused(rows):
    row = rows["manual-default-gain"]
    assert not row["armed"]
    assert "ArduSub's pilot gain is 0.5" in row["said"] and "set JS_GAIN_DEFAULT 1" in row["said"]
