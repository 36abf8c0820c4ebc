"""The secure profile (configs/secure/) against real Zenoh sessions on loopback.

The router is the runtime's own (``transport.router`` on the profile's ``zenoh`` section, as
``hil up`` opens it); the clients are bare zenoh-python sessions, so what is proved is what the
router enforces, not what our client helper happens to send.
"""

from __future__ import annotations

import json
import threading
import time
from pathlib import Path

import pytest
import zenoh
from hil_testkit import REPO
from tls_kit import IDENTITIES, Secrets, secure_client

from runtime import acl, transport
from runtime.config import ConfigError, load

PROFILE = REPO / "configs" / "secure" / "waypoints_current.yaml"
CMD = "hil/sirene/thrusters/cmd"
TARGET = "hil/sirene/mission/target"
SETTLE_S = 0.5


def secure_stack(secrets: Secrets, port: int, **extra):
    return load(PROFILE, {**secrets.overrides(port), **extra})


class Inbox:
    """Payloads seen by one subscriber, by key."""

    def __init__(self, session: zenoh.Session, key: str) -> None:
        self.got: list[tuple[str, bytes]] = []
        self.lock = threading.Lock()
        self.sub = session.declare_subscriber(key, self._on)

    def _on(self, sample: zenoh.Sample) -> None:
        with self.lock:
            self.got.append((str(sample.key_expr), sample.payload.to_bytes()))

    def payloads(self, key: str) -> list[bytes]:
        with self.lock:
            return [data for k, data in self.got if k == key]


def keys_of(value) -> list[str]:
    """Every mapping key in a nested structure."""
    if isinstance(value, dict):
        return [k for key, sub in value.items() for k in [key, *keys_of(sub)]]
    if isinstance(value, list):
        return [k for sub in value for k in keys_of(sub)]
    return []


def test_the_profile_holds_paths_and_policy_but_no_secret():
    assert "BEGIN" not in PROFILE.read_text()  # no PEM block
    stack = load(PROFILE)
    zsec = stack.config["zenoh"]
    assert not {"password", "user"} & set(keys_of(zsec)), sorted(keys_of(zsec))
    assert zsec["listen"][0].startswith("tls/")
    policy, warnings = acl.for_run(stack)
    assert warnings == []
    router = transport.session_config(zsec, "router", listen=zsec["listen"], access_control=policy)
    rules = router["access_control"]
    assert rules["enabled"] and rules["default_permission"] == "deny"
    assert router["transport"]["auth"]["usrpwd"]["dictionary_file"] == zsec["credentials"]
    processes = stack.processes()  # a process logs in: its nodes' outputs are its own
    owners = {t: stack.process_of()[n] for t, n in stack.publisher_of().items()}
    for user in IDENTITIES:
        allowed = acl.allowed_puts(rules, user)
        owned = {t for t, owner in owners.items() if owner == user} | {
            f"stats/{n}" for n in processes.get(user, ())
        }
        data = {k.removeprefix("hil/sirene/") for k in allowed if "@" not in k}
        assert data == owned, user  # exactly its own outputs and statistics...
        plumbing = {k for k in allowed if "@" in k}
        if user in processes or user == "recorder":
            assert f"hil/sirene/@clock/ack/{user}" in plumbing  # ...and its own acknowledgement
        assert not [k for k in plumbing if k.endswith(("/stop", "/finish"))]
        assert not [k for k in plumbing if "/progress/" in k and not k.endswith(f"/{user}")]
    assert "visualizer" not in processes  # it runs in the supervisor's process: no login
    assert acl.allowed_puts(rules, "visualizer") == []
    assert acl.allowed_puts(rules, "controller") == [
        "hil/sirene/thrusters/cmd",
        "hil/sirene/control/debug",
        "hil/sirene/stats/controller",
        "hil/sirene/@clock/progress/controller",
        "hil/sirene/@clock/ack/controller",
        "hil/sirene/@clock/request/controller",
    ]
    with pytest.raises(ConfigError, match=r"^zenoh\.identity:"):
        transport.session_config(zsec, "client", connect=["tls/127.0.0.1:1"])


def test_each_client_logs_in_as_itself_with_its_password_from_the_file(secrets_dir, port):
    zsec = secure_stack(secrets_dir, port, **{"zenoh.identity": "controller"}).config["zenoh"]
    conf = transport.session_config(zsec, "client", connect=transport.connect_endpoints(zsec))
    usrpwd = conf["transport"]["auth"]["usrpwd"]
    assert usrpwd == {"user": "controller", "password": secrets_dir.passwords["controller"]}
    assert "dictionary_file" not in usrpwd and "access_control" not in conf
    assert conf["connect"]["endpoints"] == [f"tls/127.0.0.1:{port}"]
    zsec = dict(zsec, identity="nobody")
    with pytest.raises(ConfigError, match=r"no user 'nobody'"):
        transport.session_config(zsec, "client", connect=["tls/127.0.0.1:1"])
    zsec = dict(zsec, credentials=str(secrets_dir.folder / "missing"))
    with pytest.raises(ConfigError, match=r"^zenoh\.credentials: .*missing"):
        transport.session_config(zsec, "client", connect=["tls/127.0.0.1:1"])


@pytest.mark.cores(0)  # five refused logins, each waited out (0.01 cores)
def test_wrong_password_no_password_and_plain_tcp_are_refused(secrets_dir, port):
    zsec = secure_stack(secrets_dir, port).config["zenoh"]
    ca, pw = secrets_dir.ca, secrets_dir.passwords
    with transport.router(zsec):
        with secure_client(port, ca, "controller", pw["controller"]) as good:
            assert str(good.zid())
        refused = {
            "wrong password": ("controller", pw["operator"], "tls", ca),
            "unknown user": ("intruder", pw["controller"], "tls", ca),
            "no credentials": (None, None, "tls", ca),
            "plain tcp": ("controller", pw["controller"], "tcp", None),
            "untrusted CA": ("controller", pw["controller"], "tls", None),
        }
        for why, (user, password, scheme, root) in refused.items():
            started = time.monotonic()
            with pytest.raises(zenoh.ZError):
                secure_client(port, root, user, password, scheme=scheme).close()
            assert time.monotonic() - started < 10, why


def test_each_identity_puts_only_what_it_owns(secrets_dir, port):
    stack = secure_stack(secrets_dir, port)
    zsec = stack.config["zenoh"]
    ca, pw = secrets_dir.ca, secrets_dir.passwords
    process_of = stack.process_of()
    owners = {f"hil/sirene/{t}": process_of[n] for t, n in stack.publisher_of().items()}
    owners["hil/sirene/stats/controller"] = "controller"
    owners["hil/sirene/stats/sensors"] = "plant"
    owners["hil/sirene/@clock/ack/controller"] = "controller"
    owners["hil/sirene/@clock/progress/plant"] = "plant"
    owners["hil/sirene/@clock/request/supervisor"] = "supervisor"
    probes = [CMD, TARGET, "hil/sirene/nav/state", "hil/sirene/sensors/position",
              "hil/sirene/viz/scene", "hil/sirene/stats/controller", "hil/sirene/stats/sensors",
              "hil/sirene/health/nodes", "hil/sirene/@clock/ack/controller",
              "hil/sirene/@clock/progress/plant", "hil/sirene/@clock/request/supervisor",
              "hil/sirene/@clock/stop"]  # fmt: skip
    with transport.router(zsec, access_control=acl.for_run(stack)[0]) as router:
        router_inbox = Inbox(router, "hil/**")
        router_plumbing = Inbox(router, "hil/sirene/@clock/**")
        listener = secure_client(port, ca, "thrusters", pw["thrusters"])  # hears, never puts
        sessions = {u: secure_client(port, ca, u, pw[u]) for u in IDENTITIES}
        sessions["listener"] = listener
        try:
            thrusters = Inbox(listener, "hil/sirene/**")
            time.sleep(SETTLE_S)
            for user in IDENTITIES:
                for key in probes:
                    sessions[user].put(key, json.dumps({"from": user}))
            time.sleep(SETTLE_S)
            for inbox, plumbing in ((router_inbox, False), (thrusters, False),
                                    (router_plumbing, True)):  # fmt: skip
                for key in [k for k in probes if ("/@" in k) == plumbing]:
                    heard = [json.loads(p)["from"] for p in inbox.payloads(key)]
                    owner = owners.get(key)  # health, stop: the orchestrator's alone
                    assert heard == ([owner] if owner else []), key
        finally:
            for session in sessions.values():
                session.close()


def test_a_hand_written_policy_wins_and_is_warned_of_what_the_graph_does_not_grant():
    written = {
        "enabled": True,
        "default_permission": "deny",
        "rules": [
            {
                "id": "cmd",
                "permission": "allow",
                "messages": ["put"],
                "flows": ["ingress"],
                "key_exprs": ["hil/*/thrusters/cmd"],
            },
            {
                "id": "nav",
                "permission": "allow",
                "messages": ["put"],
                "key_exprs": ["hil/*/nav/state"],
            },
        ],
        "subjects": [{"id": "anyone"}, {"id": "controller", "usernames": ["controller"]}],
        "policies": [
            {"id": "a", "rules": ["cmd"], "subjects": ["controller"]},
            {"id": "b", "rules": ["nav"], "subjects": ["anyone"]},
        ],
    }
    stack = load(PROFILE, {"zenoh.router.access_control": written})
    policy, warnings = acl.for_run(stack)
    assert policy is None  # the stack's own is merged as it is
    router = transport.session_config(stack.config["zenoh"], "router", listen=["tls/[::1]:1"])
    assert router["access_control"] == written
    flagged = {w.split(" lets ")[1].split(" put on ")[0] for w in warnings}
    logins = {*stack.processes(), "recorder", "operator"}  # the identities a run has
    assert flagged == logins - {"navigation"}, warnings  # nav/state is navigation's
    assert all("hil/*/nav/state" in w for w in warnings)  # the controller's command is its own


def test_the_profile_refuses_to_start_without_its_files(tmp_path, port):
    zsec = load(PROFILE, {"zenoh.listen": [f"tls/127.0.0.1:{port}"]}).config["zenoh"]
    assert not Path(zsec["router"]["transport"]["link"]["tls"]["listen_certificate"]).is_absolute()
    with pytest.raises(zenoh.ZError):
        transport.router(zsec).close()  # cwd holds no secrets/: no router, no insecure fallback
