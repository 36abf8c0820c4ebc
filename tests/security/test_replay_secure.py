"""``hil replay`` into a secured stack: it logs in (as the operator, or as told) and replays only
what its identity may put; asked to replay a topic it does not own, it says so and puts nothing.

The run file is a short ``hil sim`` of the secure profile; the router is the runtime's own with
the policy ``hil up`` would give it, and it, not the replay, decides what gets through.
"""

from __future__ import annotations

import time

import pytest
from hil_testkit import read_mcap, run_hil
from test_secure_profile import PROFILE, Inbox, secure_stack

from runtime import acl, transport

pytestmark = pytest.mark.slow


def test_replay_puts_only_what_its_identity_owns_and_says_so(tmp_path, secrets_dir, port):
    sets = secrets_dir.set_args(port)
    run = tmp_path / "run.mcap"
    sim = run_hil("sim", str(PROFILE), "--duration", "2", "--record", str(run), "--quiet", *sets,
                  cwd=tmp_path)  # fmt: skip
    assert sim.returncode == 0, sim.stderr
    recorded = read_mcap(run).payloads("nav/state")
    stack = secure_stack(secrets_dir, port)
    replay = ["replay", str(run), "--connect", f"tls/127.0.0.1:{port}", "--rate", "0",
              "--no-clock", "--discover", "0.2", "--quiet", *sets]  # fmt: skip
    with transport.router(stack.config["zenoh"], access_control=acl.for_run(stack)[0]) as router:
        inbox = Inbox(router, "hil/sirene/**")
        as_operator = run_hil(*replay, cwd=tmp_path)
        too_much = run_hil(*replay, "--topics", "nav/state", "thrusters/cmd",
                           "--set", "zenoh.identity=navigation", cwd=tmp_path)  # fmt: skip
        time.sleep(0.5)
        assert inbox.got == []  # a refused replay puts nothing at all
        owned = run_hil(*replay, "--topics", "nav/state", "--set", "zenoh.identity=navigation",
                        cwd=tmp_path)  # fmt: skip
        time.sleep(0.5)
        heard = inbox.payloads("hil/sirene/nav/state")
    assert as_operator.returncode == 2, as_operator.stdout + as_operator.stderr
    assert "operator may not put" in as_operator.stderr and "nav/state" in as_operator.stderr
    assert too_much.returncode == 2 and "may not put thrusters/cmd into" in too_much.stderr
    assert "Traceback" not in as_operator.stderr + too_much.stderr
    assert owned.returncode == 0, owned.stdout + owned.stderr
    assert len(recorded) > 50 and heard == recorded  # the owner's replay gets through, whole
