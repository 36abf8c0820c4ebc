"""Zenoh sessions built from the stack's ``zenoh`` section.

Multicast scouting is off by default and endpoints are explicit. The orchestrator opens a
router-mode session on ``zenoh.listen``; nodes, the recorder and the tools connect to it as
clients. A satellite (``hil up --only ... --connect PRIMARY``) opens a router of its own on a
local endpoint, linked router-to-router to the primary's, and its nodes are clients of that
local router: when the link between the hosts is cut, each side keeps its local traffic.
Zenoh's own keys (TLS, user/password, access control) pass through ``zenoh.config`` into every
session, and through ``zenoh.router`` into the router's session only (the user dictionary and
the access-control policy belong to the router, not to its clients).

Identities: with ``zenoh.credentials`` naming a file of ``user:password`` lines (Zenoh's own
dictionary format), a client session logs in as the user ``zenoh.identity`` (``hil node NAME``
sets it to the node's name, ``hil record`` to ``recorder``), with that user's password from the
file. Passwords so never appear in the stack file, on a command line or in a run's metadata.
"""

from __future__ import annotations

import json
import socket
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import zenoh

from runtime.acl import OPERATOR
from runtime.config import ConfigError

_logging_ready = False

ROUTER_RETRY = {"period_init_ms": 100, "period_max_ms": 1000, "period_increase_factor": 2}
"""How a router re-dials the routers it connects to: first after 0.1 s, then at most every
second, for ever. A satellite's router so rejoins the primary's within a second of a healed
partition; a client instead gives up after 10 s and exits (its router is local and stays)."""


def _merge(base: dict, extra: Mapping[str, Any]) -> dict:
    for key, value in extra.items():
        if isinstance(value, Mapping) and isinstance(base.get(key), dict):
            _merge(base[key], value)
        else:
            base[key] = value
    return base


def connect_endpoints(section: Mapping[str, Any]) -> list[str]:
    """Where clients connect: ``zenoh.connect``, else the router's listen endpoints."""
    if section.get("connect"):
        return list(section["connect"])
    out = []
    for endpoint in section.get("listen", []):
        proto, _, rest = endpoint.partition("/")
        host, _, port = rest.rpartition(":")
        if host in ("0.0.0.0", "[::]"):
            host = "127.0.0.1" if host == "0.0.0.0" else "[::1]"
        out.append(f"{proto}/{host}:{port}")
    return out


def session_config(
    section: Mapping[str, Any],
    mode: str,
    listen: list[str] | None = None,
    connect: list[str] | None = None,
    access_control: Mapping[str, Any] | None = None,
) -> dict:
    """The Zenoh config (as data) for a session of ``mode`` (router, peer or client); a router
    enforces ``access_control`` (runtime/acl.py) when given."""
    lease = int(section.get("lease_ms", 1000))
    conf: dict[str, Any] = {
        "mode": mode,
        "scouting": {
            "multicast": {"enabled": bool(section.get("multicast_scouting", False))},
            "gossip": {"enabled": mode != "client"},
        },
        "transport": {"link": {"tx": {"lease": lease, "keep_alive": 4}}},
    }
    if listen:
        conf["listen"] = {"endpoints": list(listen)}
    else:
        conf["listen"] = {"endpoints": []}
    if connect and mode == "router":
        conf["connect"] = {
            "endpoints": list(connect),
            "timeout_ms": -1,
            "exit_on_failure": False,
            "retry": dict(ROUTER_RETRY),
        }
    elif connect:
        conf["connect"] = {"endpoints": list(connect), "timeout_ms": 10000, "exit_on_failure": True}
    _merge(conf, section.get("config", {}))
    if mode == "router":
        _merge(conf, section.get("router", {}))
        if access_control is not None:
            conf["access_control"] = dict(access_control)
    if section.get("credentials") and (mode != "router" or connect):
        _merge(conf, {"transport": {"auth": {"usrpwd": login(section, mode)}}})
    return conf


def login(section: Mapping[str, Any], mode: str) -> dict[str, str]:
    """User and password of a session that logs in: a client, or a satellite's router (which
    logs in to the primary's router as ``zenoh.identity``, the process whose nodes it hosts)."""
    identity = section.get("identity")
    if not identity:
        who = "a satellite's router" if mode == "router" else "this session"
        raise ConfigError(
            f"zenoh.identity: zenoh.credentials is set, but not who {who} logs in as "
            "(--set zenoh.identity=NAME)"
        )
    return {"user": identity, "password": password_of(Path(section["credentials"]), identity)}


def as_tool(section: Mapping[str, Any]) -> dict:
    """The ``zenoh`` section a tool (``hil topics``, ``echo``, ``fault``, ``arm``...) logs in
    with: its ``zenoh.identity`` when set, else the operator's when the stack has credentials."""
    out = dict(section)
    if out.get("credentials") and not out.get("identity"):
        out["identity"] = OPERATOR
    return out


def password_of(path: Path, user: str) -> str:
    """The password of ``user`` in a file of ``user:password`` lines (Zenoh's dictionary)."""
    try:
        lines = path.read_text().splitlines()
    except OSError as error:
        raise ConfigError(f"zenoh.credentials: {path}: {error.strerror}") from None
    for line in lines:
        name, sep, password = line.partition(":")
        if sep and name == user:
            return password
    raise ConfigError(f"zenoh.credentials: no user {user!r} in {path}")


def open_session(conf: dict) -> zenoh.Session:
    """Open a Zenoh session from a config dict (call after any fork, never before)."""
    global _logging_ready
    if not _logging_ready:
        zenoh.try_init_log_from_env()
        _logging_ready = True
    return zenoh.open(zenoh.Config.from_json5(json.dumps(conf)))


def router(
    section: Mapping[str, Any],
    listen: list[str] | None = None,
    connect: list[str] | None = None,
    access_control: Mapping[str, Any] | None = None,
) -> zenoh.Session:
    """The orchestrator's router-mode session, listening on ``zenoh.listen`` (or ``listen``);
    with ``connect``, also linked to those routers, retrying for ever (``ROUTER_RETRY``); with
    ``access_control``, enforcing that policy (``acl.for_run``)."""
    conf = session_config(
        section, "router", listen=listen or section["listen"], connect=connect,
        access_control=access_control,
    )  # fmt: skip
    return open_session(conf)


def free_local_endpoint() -> str:
    """A loopback TCP endpoint on a port the kernel has just handed out (and freed again)."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as sock:
        sock.bind(("127.0.0.1", 0))
        return f"tcp/127.0.0.1:{sock.getsockname()[1]}"


def client(section: Mapping[str, Any], connect: list[str] | None = None) -> zenoh.Session:
    """A client session connected to the stack's router (or to ``connect``)."""
    return open_session(
        session_config(section, "client", connect=connect or connect_endpoints(section))
    )


def reliable_publisher(session: zenoh.Session, key: str) -> zenoh.Publisher:
    """A publisher whose messages are never dropped under congestion (BLOCK, reliable)."""
    return session.declare_publisher(
        key,
        encoding=zenoh.Encoding.APPLICATION_JSON,
        congestion_control=zenoh.CongestionControl.BLOCK,
        reliability=zenoh.Reliability.RELIABLE,
    )
