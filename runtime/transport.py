"""Zenoh sessions built from the stack's ``zenoh`` section.

Multicast scouting is off by default and endpoints are explicit. The orchestrator opens a
router-mode session on ``zenoh.listen``; nodes, the recorder and the tools connect to it as
clients. Zenoh's own keys (TLS, user/password, access control) pass through ``zenoh.config``.
"""

from __future__ import annotations

import json
from collections.abc import Mapping
from typing import Any

import zenoh

_logging_ready = False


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
) -> dict:
    """The Zenoh config (as data) for a session of ``mode`` (router, peer or client)."""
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
    if connect:
        conf["connect"] = {"endpoints": list(connect), "timeout_ms": 10000, "exit_on_failure": True}
    return _merge(conf, section.get("config", {}))


def open_session(conf: dict) -> zenoh.Session:
    """Open a Zenoh session from a config dict (call after any fork, never before)."""
    global _logging_ready
    if not _logging_ready:
        zenoh.try_init_log_from_env()
        _logging_ready = True
    return zenoh.open(zenoh.Config.from_json5(json.dumps(conf)))


def router(section: Mapping[str, Any], listen: list[str] | None = None) -> zenoh.Session:
    """The orchestrator's router-mode session, listening on ``zenoh.listen``."""
    return open_session(session_config(section, "router", listen=listen or section["listen"]))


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
