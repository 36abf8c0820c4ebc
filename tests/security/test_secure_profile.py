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

from runtime import transport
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
    router = transport.session_config(zsec, "router", listen=zsec["listen"])
    acl = router["access_control"]
    assert acl["enabled"] and acl["default_permission"] == "deny"
    assert router["transport"]["auth"]["usrpwd"]["dictionary_file"] == zsec["credentials"]
    allowed = {
        subject: [
            key
            for policy in acl["policies"]
            if subject in policy["subjects"]
            for rule in acl["rules"]
            if rule["id"] in policy["rules"] and rule.get("flows") == ["ingress"]
            for key in rule["key_exprs"]
        ]
        for subject in ("anyone", "controller", "supervisor")
    }
    assert allowed["controller"] == ["hil/*/thrusters/cmd"]
    assert allowed["supervisor"] == ["hil/*/mission/target"]
    assert not any("thrusters/cmd" in k or ("mission" in k and "target" in k) or k == "hil/**"
                   for k in allowed["anyone"])  # fmt: skip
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


def test_only_the_controller_puts_commands_and_only_the_supervisor_targets(secrets_dir, port):
    zsec = secure_stack(secrets_dir, port).config["zenoh"]
    ca, pw = secrets_dir.ca, secrets_dir.passwords
    with transport.router(zsec) as router:
        router_inbox = Inbox(router, "hil/**")
        listener = secure_client(port, ca, "thrusters", pw["thrusters"])  # hears, never puts
        sessions = {u: secure_client(port, ca, u, pw[u]) for u in IDENTITIES}
        sessions["listener"] = listener
        try:
            thrusters = Inbox(listener, "hil/sirene/**")
            time.sleep(SETTLE_S)
            for user in IDENTITIES:
                for key in (CMD, TARGET, "hil/sirene/nav/state"):
                    sessions[user].put(key, json.dumps({"from": user}))
            time.sleep(SETTLE_S)
            for inbox in (router_inbox, thrusters):
                assert inbox.payloads(CMD) == [b'{"from": "controller"}']
                assert inbox.payloads(TARGET) == [b'{"from": "supervisor"}']
                telemetry = sorted(json.loads(p)["from"] for p in inbox.payloads(
                    "hil/sirene/nav/state"))  # fmt: skip
                assert telemetry == sorted(IDENTITIES)  # everyone was connected and heard
        finally:
            for session in sessions.values():
                session.close()


def test_the_profile_refuses_to_start_without_its_files(tmp_path, port):
    zsec = load(PROFILE, {"zenoh.listen": [f"tls/127.0.0.1:{port}"]}).config["zenoh"]
    assert not Path(zsec["router"]["transport"]["link"]["tls"]["listen_certificate"]).is_absolute()
    with pytest.raises(zenoh.ZError):
        transport.router(zsec).close()  # cwd holds no secrets/: no router, no insecure fallback
