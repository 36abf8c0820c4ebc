"""A satellite under the secure profile: ``hil up --only controller --connect`` logs its router
in to the primary's as the controller (``--set zenoh.identity=controller``), and the primary's
generated policy lets the controller's commands, acknowledgements and token through it.

The satellite's own router enforces the run's policy too. An attacker who logs in to it
(``--listen``, tcp on loopback) with valid credentials puts a forged ``nav/state`` (what the
satellite's controller steers by) and forged ``thrusters/cmd`` (which the satellite's link,
logged in to the primary as the controller, would carry on to the thrusters). The satellite's
router drops both: a listener on the satellite hears the primary's navigation and no forged
one, and the primary records the satellite's real commands, in order, and no forged one.
"""

from __future__ import annotations

import json
import threading

import pytest
from hil_testkit import EPOCH_NS, pick_port, read_mcap, run_hil_async
from process_kit import stop_up
from test_forgery import FORGED_X, forged_nav_state
from test_secure_profile import PROFILE
from tls_kit import secure_client_retrying

from runtime import keys
from runtime.config import load

pytestmark = pytest.mark.slow

DURATION_S = 6
FORGED_TAU = 777.0


def forged_command(seq: int) -> bytes:
    """A ``thrusters/cmd`` that passes every schema check: only the access policy can stop it."""
    return json.dumps(
        {
            "stamp": {"sec": 0, "nsec": EPOCH_NS},
            "seq": seq,
            "tau_u": FORGED_TAU,
            "tau_r": 0.0,
            "thrust": [FORGED_TAU / 2, FORGED_TAU / 2],
            "failsafe": False,
        }
    ).encode()


def test_a_satellite_logs_in_as_the_process_it_hosts_and_its_router_drops_forgeries(
    tmp_path, port, secrets_dir
):
    sets = secrets_dir.set_args(port)
    vehicle = load(PROFILE, secrets_dir.overrides(port)).vehicle
    local = pick_port()
    out = tmp_path / "primary.mcap"
    rest = "vehicle,thrusters,sensors,navigation,supervisor,visualizer"
    primary = run_hil_async(
        "up", str(PROFILE), "--clock", "realtime", "--duration", str(DURATION_S), "--only", rest,
        "--record", str(out), "--status-period", "100", *sets, cwd=tmp_path,
    )  # fmt: skip
    satellite = run_hil_async(
        "up", str(PROFILE), "--only", "controller", "--connect", f"tls/127.0.0.1:{port}",
        "--listen", f"tcp/127.0.0.1:{local}", "--no-record", "--status-period", "100", *sets,
        "--set", "zenoh.identity=controller", cwd=tmp_path,
    )  # fmt: skip
    done = threading.Event()
    sent = [0]
    heard: list[bytes] = []

    def attack() -> None:
        with secure_client_retrying(
            local, None, "sensors", secrets_dir.passwords["sensors"], scheme="tcp"
        ) as session:
            nav = session.declare_publisher(keys.data(vehicle, "nav/state"))
            cmd = session.declare_publisher(keys.data(vehicle, "thrusters/cmd"))
            while not done.wait(0.02):
                nav.put(forged_nav_state(sent[0]))
                cmd.put(forged_command(sent[0]))
                sent[0] += 1

    def listen() -> None:
        with secure_client_retrying(
            local, None, "operator", secrets_dir.passwords["operator"], scheme="tcp"
        ) as session:
            sub = session.declare_subscriber(
                keys.data(vehicle, "nav/state"), lambda s: heard.append(s.payload.to_bytes())
            )
            done.wait()
            sub.undeclare()

    threads = [threading.Thread(target=attack), threading.Thread(target=listen)]
    for thread in threads:
        thread.start()
    try:
        stdout, stderr = primary.communicate(timeout=DURATION_S + 90)
    finally:
        done.set()
        for thread in threads:
            thread.join(timeout=30)
        stop_up(primary)
        stop_up(satellite)
    assert primary.returncode == 0, stdout + stderr
    assert sent[0] > 100, sent  # it did attack

    assert len(heard) > 10 * DURATION_S, len(heard)  # the primary's navigation, across the link
    assert not [m for m in heard if str(FORGED_X).encode() in m]
    run = read_mcap(out)
    commands = run.decoded("thrusters/cmd")
    assert len(commands) > 10 * DURATION_S  # the controller's 25 Hz, across the link
    assert [m["seq"] for m in commands] == list(range(commands[0]["seq"], len(commands)))
    assert all(m["tau_u"] != FORGED_TAU for m in commands)
    for topic, messages in run.messages.items():
        for m in messages:
            assert str(FORGED_X).encode() not in m.data, topic
