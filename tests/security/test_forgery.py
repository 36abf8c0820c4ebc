"""Attackers with valid credentials against a whole secure stack (real router, real TLS).

While ``hil up --clock lockstep`` runs the secure profile, every identity of the dictionary but
the recorder (each process, each node hosted inside a group, the operator) logs in a second time
and, over and over, puts every data topic it does not own (a well-formed ``nav/state`` at
x = y = 4321 m among them, the forged-navigation attack, also from ``visualizer``), forged
lockstep progress markers, acknowledgements and stop requests of the other processes,
``@clock/stop`` and ``finish``, and holds another node's liveliness token. The router must drop
all of it: the MCAP holds no forged message, and every data topic is bit-identical to the
unattacked reference (``hil sim``, which executor 2 matches message for message), so neither
the thrust nor the lockstep progress moved.
"""

from __future__ import annotations

import json
import threading

import pytest
from hil_testkit import EPOCH_NS, read_mcap, run_hil, run_hil_async
from process_kit import stop_up
from test_secure_profile import PROFILE
from tls_kit import IDENTITIES, secure_client_retrying

from runtime import acl, keys
from runtime.config import load

pytestmark = pytest.mark.slow

DURATION_S = 12
FORGED_X = 4321.0


def forged_nav_state(seq: int) -> bytes:
    """A ``nav/state`` that passes every schema check: only the access policy can stop it."""
    return json.dumps(
        {
            "stamp": {"sec": 0, "nsec": EPOCH_NS},
            "seq": seq,
            **dict.fromkeys(("x", "y"), FORGED_X),
            **dict.fromkeys(("psi", "u_r", "v_r", "r"), 0.0),
        }
    ).encode()


def forgeries(stack, user: str) -> dict[str, bytes]:
    """Every key ``user`` (a process, or the operator) does not own, with the payload an
    attacker would put there."""
    v = stack.vehicle
    processes = stack.processes()
    mine = processes.get(user, [])
    owned = {t for t, owner in stack.publisher_of().items() if owner in mine}
    topics = [
        *stack.publisher_of(),
        *(keys.stats(n) for n in stack.nodes),
        keys.HEALTH,
        keys.fault_inject("sensors"),
        "safety/arm",
        "safety/estop",
    ]
    marker = json.dumps({"forged_by": user}).encode()
    out = {
        keys.data(v, t): marker
        for t in topics
        if t not in owned and t not in {keys.stats(n) for n in mine}
    }
    if "navigation" not in mine:
        out[keys.data(v, "nav/state")] = forged_nav_state(0)
    for other, nodes in processes.items():
        if other != user:  # a marker far ahead, and one that ends the run
            ahead = {"t": 10**12, "nodes": nodes, "seqs": {}}
            stop = {"node": nodes[0], "ok": True, "reason": "forged"}
            out[keys.progress(v, other)] = json.dumps({**ahead, "stop": stop}).encode()
            out[keys.ack(v, other)] = json.dumps({"k": 7, "seqs": {}, "final": True}).encode()
            out[keys.stop_request(v, other)] = json.dumps(
                {"node": nodes[0], "ok": True, "reason": "forged"}
            ).encode()
    out[keys.ack(v, "recorder")] = json.dumps({"messages": 0}).encode()
    out[keys.clock(v, "stop")] = b"{}"
    out[keys.clock(v, "finish")] = json.dumps({"expect": {}, "timeout": 0.1}).encode()
    return out


def attack(port: int, secrets, stack, user: str, done: threading.Event, sent: dict) -> None:
    """Log in as ``user`` and put every forgery until the run ends."""
    pw = secrets.passwords[user]
    with secure_client_retrying(port, secrets.ca, user, pw) as session:
        pubs = {key: session.declare_publisher(key) for key in forgeries(stack, user)}
        victim = "controller" if user != "controller" else "supervisor"  # another's token
        token = session.liveliness().declare_token(keys.node_token(stack.vehicle, victim))
        payloads = forgeries(stack, user)
        while not done.wait(0.02):
            for key, pub in pubs.items():
                pub.put(payloads[key])
                sent[user] = sent.get(user, 0) + 1
        token.undeclare()


def test_forged_data_and_plumbing_from_every_node_identity_change_nothing(
    tmp_path, port, secrets_dir
):
    common = ["--duration", str(DURATION_S), "--epoch-ns", str(EPOCH_NS)]
    sets = secrets_dir.set_args(port)
    stack = load(PROFILE, secrets_dir.overrides(port))
    ref = tmp_path / "sim.mcap"
    out = tmp_path / "attacked.mcap"
    sim = run_hil(
        "sim", str(PROFILE), "--record", str(ref), "--quiet", *common, *sets, cwd=tmp_path
    )
    assert sim.returncode == 0, sim.stdout + sim.stderr
    up = run_hil_async(
        "up", str(PROFILE), "--clock", "lockstep", "--record", str(out), *common, *sets,
        cwd=tmp_path,
    )  # fmt: skip
    done = threading.Event()
    sent: dict[str, int] = {}
    users = [u for u in IDENTITIES if u != acl.RECORDER]  # processes, nodes inside them, operator
    attackers = [
        threading.Thread(target=attack, args=(port, secrets_dir, stack, u, done, sent))
        for u in users
    ]
    for thread in attackers:
        thread.start()
    try:
        stdout, stderr = up.communicate(timeout=DURATION_S + 150)
    finally:
        done.set()
        for thread in attackers:
            thread.join(timeout=30)
        stop_up(up)
    assert up.returncode == 0, stdout + stderr
    assert sorted(sent) == sorted(users) and min(sent.values()) > 100, sent  # they did attack

    attacked, reference = read_mcap(out), read_mcap(ref)
    for topic, messages in attacked.messages.items():
        for m in messages:
            assert b"forged_by" not in m.data, topic
            assert str(FORGED_X).encode() not in m.data, topic
    assert reference.data_topics()
    for topic in reference.data_topics():
        assert attacked.digest(topic) == reference.digest(topic), topic
    for name in stack.nodes:
        assert attacked.decoded(keys.stats(name))[-1]["rejects"] == 0, name
