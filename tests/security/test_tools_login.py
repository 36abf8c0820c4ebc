"""The tools log in under the secure profile: as the operator by default, or as whoever
``--set zenoh.identity=NAME`` names, and the generated policy holds for them as for the nodes.

The router is the runtime's own with the policy ``hil up`` would give it; the tools are real
``hil`` subprocesses. ``hil fault`` is answered by a queryable on the router's own session (where
the orchestrator serves fault requests), so only the policy decides whether a request gets there.
"""

from __future__ import annotations

import json
import threading

import pytest
import zenoh
from hil_testkit import run_hil
from test_secure_profile import PROFILE, secure_stack
from tls_kit import secure_client

from runtime import acl, keys, transport

pytestmark = pytest.mark.slow


def test_tools_log_in_as_the_operator_or_as_whom_they_are_told(tmp_path, secrets_dir, port):
    stack = secure_stack(secrets_dir, port)
    sets = secrets_dir.set_args(port)
    asked: list[bytes] = []

    def on_fault(query: zenoh.Query) -> None:
        asked.append(query.payload.to_bytes() if query.payload is not None else b"")
        query.reply(keys.fault_request("sirene"), json.dumps({"ok": True, "reason": "queued"}))

    with transport.router(stack.config["zenoh"], access_control=acl.for_run(stack)[0]) as router:
        queryable = router.declare_queryable(keys.fault_request("sirene"), on_fault)
        pw = secrets_dir.passwords
        stop = threading.Event()
        with secure_client(port, secrets_dir.ca, "controller", pw["controller"]) as controller:

            def publish() -> None:
                while not stop.wait(0.05):
                    controller.put("hil/sirene/thrusters/cmd", b'{"from":"controller"}')

            feeder = threading.Thread(target=publish)
            feeder.start()
            try:
                topics = run_hil("topics", "--config", str(PROFILE), *sets, "--duration", "2",
                                 cwd=tmp_path)  # fmt: skip
                echo = run_hil("echo", "thrusters/cmd", "--config", str(PROFILE), *sets,
                               "--count", "1", "--timeout", "20", cwd=tmp_path)  # fmt: skip
            finally:
                stop.set()
                feeder.join()
        fault = ["fault", "sensors", "off", "--target", "position", "--config", str(PROFILE)]
        as_operator = run_hil(*fault, *sets, cwd=tmp_path)
        as_visualizer = run_hil(*fault, *sets, "--set", "zenoh.identity=visualizer", cwd=tmp_path)
        as_nobody = run_hil(*fault, *sets, "--set", "zenoh.identity=nobody", cwd=tmp_path)
        queryable.undeclare()
    assert topics.returncode == 0, topics.stdout + topics.stderr
    assert "hil/sirene/thrusters/cmd" in topics.stdout
    assert echo.returncode == 0 and '"from": "controller"' in echo.stdout, echo.stderr
    assert as_operator.returncode == 0 and "accepted: queued" in as_operator.stdout
    assert as_visualizer.returncode == 1, as_visualizer.stdout  # fault requests are the operator's
    assert "no orchestrator answered" in as_visualizer.stderr
    assert len(asked) == 1 and json.loads(asked[0])["node"] == "sensors"
    assert as_nobody.returncode == 2 and "no user 'nobody'" in as_nobody.stderr
    assert "Traceback" not in as_nobody.stderr
