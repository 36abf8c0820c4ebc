"""The secure profile as a whole stack: ``hil up`` behind TLS, user/password and access control.

While the stack runs in real time, a session with valid credentials that are not the
controller's (the operator console) puts well-formed thruster commands, and a session with a
wrong password tries to join. The MCAP (the recorder listens to everything the router lets in)
must hold the controller's commands only (the operator's session heard the controller's
commands, so it was connected while its own were dropped). The visualizer's identity (the node
facing Foxglove, so the first an attacker reaches) puts well-formed navigation states at the
same time: they too never reach the recorder, since nav/state belongs to the navigation node,
and so does its forged "mission complete" in the supervisor's name: the run lasts its duration.
"""

from __future__ import annotations

import json
import time

import pytest
import zenoh
from hil_testkit import read_mcap, run_hil_async, wait_for_sample
from process_kit import stop_up
from test_forgery import FORGED_X, forged_nav_state
from test_secure_profile import PROFILE
from tls_kit import secure_client, secure_client_retrying

pytestmark = pytest.mark.slow

DURATION_S = 8
INTRUDER_TAU_U = 1234.5
"""A marker no controller output carries (the controller's tau_u is a computed float)."""


def forged_command(seq: int) -> bytes:
    """A thruster command that passes every schema check: only the access policy can stop it."""
    stamp = time.time_ns()
    return json.dumps(
        {
            "stamp": {"sec": stamp // 10**9, "nsec": stamp % 10**9},
            "seq": seq,
            "tau_u": INTRUDER_TAU_U,
            "tau_r": 0.0,
            "thrust": [617.25, 617.25],
            "failsafe": False,
        }
    ).encode()


def test_secure_stack_runs_and_keeps_the_operator_off_the_thrusters(tmp_path, port, secrets_dir):
    out = tmp_path / "secure.mcap"
    up = run_hil_async(
        "up", str(PROFILE), "--clock", "realtime", "--duration", str(DURATION_S),
        "--record", str(out), *secrets_dir.set_args(port),
        cwd=tmp_path,
    )  # fmt: skip
    pw = secrets_dir.passwords
    forged = 0
    try:
        with secure_client_retrying(port, secrets_dir.ca, "operator", pw["operator"]) as session:
            assert wait_for_sample(session, "hil/sirene/thrusters/cmd", timeout=30) is not None
            with pytest.raises(zenoh.ZError):
                secure_client(port, secrets_dir.ca, "operator", pw["controller"]).close()
            visualizer = secure_client(port, secrets_dir.ca, "visualizer", pw["visualizer"])
            cmd = session.declare_publisher("hil/sirene/thrusters/cmd")
            nav = visualizer.declare_publisher("hil/sirene/nav/state")
            done = visualizer.declare_publisher("hil/sirene/@clock/request/supervisor")
            forged_done = json.dumps({"ok": True, "reason": "forged: mission complete"})
            for _ in range(50):  # 2 s at the controller's 25 Hz
                cmd.put(forged_command(forged))
                nav.put(forged_nav_state(forged))
                done.put(forged_done)  # the supervisor's own stop request, forged
                forged += 1
                time.sleep(0.04)
            visualizer.close()
        stdout, stderr = up.communicate(timeout=DURATION_S + 60)
    finally:
        stop_up(up)
    assert up.returncode == 0, stdout + stderr
    assert f"duration {DURATION_S} s reached" in stdout

    rec = read_mcap(out)
    assert forged == 50  # the operator was connected (it heard a command) and put...
    commands = rec.decoded("thrusters/cmd")
    assert [m["seq"] for m in commands] == list(range(len(commands)))  # ...never on commands
    assert not [m for m in commands if m["tau_u"] == INTRUDER_TAU_U]
    assert abs(len(commands) - 25 * DURATION_S) <= 0.05 * 25 * DURATION_S, len(commands)
    assert rec.decoded("stats/thrusters")[-1]["rejects"] == 0
    assert not [m for m in rec.decoded("nav/state") if m["x"] == FORGED_X]
    assert len(rec.decoded("mission/target")) > 0  # the supervisor's targets do get through

    # No password left the credentials file: not in the run file, not in the run's logs.
    written = [out.read_bytes(), *(p.read_bytes() for p in out.with_suffix(".mcap.logs").iterdir())]
    for password in pw.values():
        assert not any(password.encode() in blob for blob in written)
