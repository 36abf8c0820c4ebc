"""``hil arm`` started before ``hil up`` (a script that starts both at once) waits for the router
within its ``--timeout``, not the tools' few seconds for a router that should already be there,
and arms the bridge (the firmware emulator on a pty sees the arm)."""

from __future__ import annotations

import os
import subprocess
import time

import pytest
from bridge_kit import Device, hil_argv, start_up, write_bridge_stack

from runtime.cli import TOOL_CONNECT_TIMEOUT_S

pytestmark = pytest.mark.cores(0.5)  # waits on its peers: tests/conftest.py


@pytest.mark.slow
def test_hil_arm_started_before_hil_up_waits_for_the_router_and_arms(tmp_path):
    device = Device(tmp_path)
    path, _ = write_bridge_stack(
        tmp_path, {"backend": "serial", "serial": {"port": str(device.link)}}
    )
    env = {k: v for k, v in os.environ.items() if k != "HIL_CONNECT_TIMEOUT"}
    arm = subprocess.Popen(
        [*hil_argv(), "arm", str(path), "--timeout", "30"], cwd=tmp_path, env=env,
        stdin=subprocess.DEVNULL, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
    )  # fmt: skip
    up = None
    try:
        time.sleep(TOOL_CONNECT_TIMEOUT_S + 1.0)  # past the tools' own wait for a router
        assert arm.poll() is None, arm.communicate()
        started = time.time_ns()
        up = start_up(path)
        out, err = arm.communicate(timeout=40)
        assert arm.returncode == 0, out + err
        assert "safety/arm: confirmed: armed" in out, out
        device.wait_event("arm", started, armed=True)
    finally:
        for proc in (arm, up):
            if proc is not None and proc.poll() is None:
                proc.kill()
                proc.wait()
        device.stop()
