"""A satellite under the secure profile: ``hil up --only controller --connect`` logs its router
in to the primary's as the controller (``--set zenoh.identity=controller``), and the primary's
generated policy lets the controller's commands, acknowledgements and token through it.
"""

from __future__ import annotations

import pytest
from hil_testkit import read_mcap, run_hil_async
from process_kit import stop_up
from test_secure_profile import PROFILE

pytestmark = pytest.mark.slow

DURATION_S = 6


def test_a_satellite_logs_in_as_the_process_it_hosts(tmp_path, port, secrets_dir):
    sets = secrets_dir.set_args(port)
    out = tmp_path / "primary.mcap"
    rest = "vehicle,thrusters,sensors,navigation,supervisor,visualizer"
    primary = run_hil_async(
        "up", str(PROFILE), "--clock", "realtime", "--duration", str(DURATION_S), "--only", rest,
        "--record", str(out), "--status-period", "100", *sets, cwd=tmp_path,
    )  # fmt: skip
    satellite = run_hil_async(
        "up", str(PROFILE), "--only", "controller", "--connect", f"tls/127.0.0.1:{port}",
        "--no-record", "--status-period", "100", *sets, "--set", "zenoh.identity=controller",
        cwd=tmp_path,
    )  # fmt: skip
    try:
        stdout, stderr = primary.communicate(timeout=DURATION_S + 90)
    finally:
        stop_up(primary)
        stop_up(satellite)
    assert primary.returncode == 0, stdout + stderr
    commands = read_mcap(out).decoded("thrusters/cmd")
    assert len(commands) > 10 * DURATION_S  # the controller's 25 Hz, across the link
    assert [m["seq"] for m in commands] == list(range(commands[0]["seq"], len(commands)))
