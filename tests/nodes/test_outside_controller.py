"""A process outside the project takes the controller's place by the wire contract alone
(docs/wire.md): tests/nodes/outside_controller.py imports only eclipse-zenoh, json and the
standard library, joins ``hil up --clock realtime --only <the other nodes>``, completes the
positioning mission and passes ``hil check``; the same process sending payloads that break
the schema has them dropped and counted, and the vehicle does not feel them."""

from __future__ import annotations

import json
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest
from hil_testkit import LiveHil, pick_port, read_mcap, run_hil

from runtime.config import shipped_specs

pytestmark = [pytest.mark.slow, pytest.mark.timing]

SPEC = """\
# The positioning spec with room for the host: on a shared 2-core machine a whole real-time
# stack now and then stalls for a few ticks (the gaps of every 50 Hz topic at once); what the
# contract is about (rates, seq, decoding, latency, the mission) keeps its bounds.
extends: {positioning}
topics:
  "*": {{longest_gap_periods: {{max: 15.0}}}}
"""

OUTSIDE = Path(__file__).resolve().with_name("outside_controller.py")
OTHERS = "vehicle,thrusters,sensors,navigation,supervisor,visualizer"
PROJECT = ("runtime", "nodes", "schemas", "configs")
POSITIONING = shipped_specs() / "positioning.yaml"

RUN = """\
import runpy, sys
sys.argv = [{path!r}, *{argv!r}]
runpy.run_path({path!r}, run_name="__main__")
ours = sorted(m for m in sys.modules if m.split(".")[0] in {project!r})
assert not ours, f"the outside controller imported the project: {{ours}}"
"""


def stack(folder: Path, port: int) -> Path:
    path = folder / "outside.yaml"
    path.write_text(textwrap.dedent(f"""\
        extends: positioning
        name: outside_positioning
        clock: {{duration: 60}}
        vehicle: {{initial: {{x: -3}}}}
        zenoh: {{listen: ["tcp/127.0.0.1:{port}"]}}
        check: {{spec: spec.yaml}}
        nodes:
          supervisor: {{hold: 20, timeout: 50}}
        """))  # fmt: skip
    (folder / "spec.yaml").write_text(SPEC.format(positioning=POSITIONING))
    return path


def run_with_outside(tmp_path: Path, *extra: str) -> tuple[int, str, dict, Path]:
    """``hil up`` without its controller, and the outside process in its place."""
    port = pick_port()
    record = tmp_path / "run.mcap"
    up = LiveHil(
        "up", str(stack(tmp_path, port)), "--clock", "realtime", "--only", OTHERS,
        "--record", str(record), cwd=tmp_path,
    )  # fmt: skip
    argv = ["--connect", f"tcp/127.0.0.1:{port}", *extra]
    code = RUN.format(path=str(OUTSIDE), argv=argv, project=PROJECT)
    outside = subprocess.run(
        [sys.executable, "-c", code], cwd=tmp_path, capture_output=True, text=True, timeout=180
    )
    try:
        up_code = up.wait(timeout=60)
    finally:
        up.kill()
    assert outside.returncode == 0, outside.stdout + outside.stderr
    return up_code, up.text(), json.loads(outside.stdout.splitlines()[-1]), record


def test_an_outside_controller_completes_the_positioning_mission(tmp_path):
    code, text, counts, record = run_with_outside(tmp_path)
    assert code == 0, text
    assert "outside_positioning: complete: within 1 m for 20 s" in text, text
    assert counts["steps"] > 400 and counts["bad"] == 0
    check = run_hil("check", str(record), "--json", cwd=tmp_path)
    verdict = json.loads(check.stdout)
    assert check.returncode == 0, verdict["failures"]
    assert verdict["spec"] == str(tmp_path / "spec.yaml")
    figures = verdict["figures"]
    assert figures["supervisor"]["mission_state"] == "complete"
    assert figures["supervisor"]["final_distance"] < 1.0
    assert figures["topics"]["thrusters/cmd"]["decode_failures"] == 0
    print(
        f"final distance {figures['supervisor']['final_distance']:.3f} m, "
        f"thrusters/cmd latency p99 {figures['topics']['thrusters/cmd']['latency_p99_s']}"
    )


def test_a_payload_that_breaks_the_schema_is_dropped_counted_and_not_felt(tmp_path):
    code, text, counts, record = run_with_outside(tmp_path, "--bad-every", "5")
    assert counts["bad"] > 80
    assert code == 0, text  # the mission completes all the same
    rec = read_mcap(record)
    applied = [m["thrust"] for m in rec.decoded("thrusters/state")]
    assert max(abs(f) for pair in applied for f in pair) <= 1500.0  # 1e9 N never reached it
    rejects = [m["rejects"] for m in rec.decoded("stats/thrusters")]
    assert rejects[-1] >= counts["bad"] - 2, rejects  # counted (the last ones may follow stop)
    check = json.loads(run_hil("check", str(record), "--json", cwd=tmp_path).stdout)
    figures = check["figures"]
    assert figures["topics"]["thrusters/cmd"]["decode_failures"] == counts["bad"]
    assert figures["supervisor"]["mission_state"] == "complete"
    assert figures["supervisor"]["final_distance"] < 1.0
    # the valid commands all came (the bad ones are extra): the watchdog has nothing to bite on,
    # beyond a tick the shared host may stall now and then
    assert figures["supervisor"]["watchdog_time_s"] < 0.5
    print(
        f"bad payloads sent {counts['bad']}, rejected by the thrusters {rejects[-1]}, "
        f"final distance {figures['supervisor']['final_distance']:.3f} m, "
        f"watchdog {figures['supervisor']['watchdog_time_s']} s"
    )
    assert any("thrusters/cmd.decode_failures" in f for f in check["failures"])
