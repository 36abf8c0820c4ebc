"""Zenoh sessions built from the stack's ``zenoh`` section.

Multicast scouting is off by default and endpoints are explicit. The orchestrator opens a
router-mode session on ``zenoh.listen``; nodes, the recorder and the tools connect to it as
clients. A satellite (``hil up --only ... --connect PRIMARY``) opens a router of its own on a
local endpoint, linked router-to-router to the primary's, and its nodes are clients of that
local router: when the link between the hosts is cut, each side keeps its local traffic.
Zenoh's own keys (TLS, user/password, access control) pass through ``zenoh.config`` into every
session, and through ``zenoh.router`` into the router's session only (the user dictionary and
the access-control policy belong to the router, not to its clients).

Zenoh's shared-memory transport is off unless ``zenoh.config`` turns it on
(``transport.shared_memory.enabled``): the stack's messages are small (the largest,
``viz/scene``, about 55 kB once a second), and with it on, every session that sends one over
3 kB reserves a 16 MB pool in /dev/shm that each receiver maps as it meets it: a container's
/dev/shm is often 64 MB, and a long run's resident memory grows by each pool it meets.

Identities: with ``zenoh.credentials`` naming a file of ``user:password`` lines (Zenoh's own
dictionary format), a client session logs in as the user ``zenoh.identity`` (``hil node NAME``
sets it to the node's name, ``hil record`` to ``recorder``), with that user's password from the
file. Passwords so never appear in the stack file, on a command line or in a run's metadata.
"""

from __future__ import annotations

import json
import os
import socket
import ssl
from collections.abc import Iterator, Mapping
from pathlib import Path
from typing import Any

import zenoh

from runtime.acl import OPERATOR
from runtime.config import ConfigError
from runtime.errors import NetworkError, zenoh_text
from runtime.executors import EXIT_CONFIG

_logging_ready = False

ROUTER_RETRY = {"period_init_ms": 100, "period_max_ms": 1000, "period_increase_factor": 2}
"""How a router re-dials the routers it connects to: first after 0.1 s, then at most every
second, for ever. A satellite's router so rejoins the primary's within a second of a healed
partition; a client instead gives up after CONNECT_TIMEOUT_S and exits (its router is local and
stays)."""

CONNECT_TIMEOUT_S = 10.0
"""How long a client waits for its router before it gives up [s] (``HIL_CONNECT_TIMEOUT``)."""


class SessionError(NetworkError, zenoh.ZError):
    """A session that did not open, said in one line naming the endpoint or file (still a
    ``zenoh.ZError`` for code that catches Zenoh's own)."""


def connect_timeout(default: float = CONNECT_TIMEOUT_S) -> float:
    """``HIL_CONNECT_TIMEOUT`` [s] when set, else ``default``: how long a client waits."""
    value = os.environ.get("HIL_CONNECT_TIMEOUT")
    if not value:
        return default
    try:
        seconds = float(value)
    except ValueError:
        seconds = -1.0
    if not 0 < seconds < float("inf"):
        raise ConfigError(
            f"HIL_CONNECT_TIMEOUT: expected a positive number of seconds, got {value!r}"
        )
    return seconds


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
    timeout: float | None = None,
    access_control: Mapping[str, Any] | None = None,
) -> dict:
    """The Zenoh config (as data) for a session of ``mode`` (router, peer or client); a client
    gives up after ``timeout`` [s] (default: ``connect_timeout()``); a router enforces
    ``access_control`` (runtime/acl.py) when given."""
    lease = int(section.get("lease_ms", 1000))
    conf: dict[str, Any] = {
        "mode": mode,
        "scouting": {
            "multicast": {"enabled": bool(section.get("multicast_scouting", False))},
            "gossip": {"enabled": mode != "client"},
        },
        "transport": {
            "link": {"tx": {"lease": lease, "keep_alive": 4}},
            "shared_memory": {"enabled": False},
        },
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
        timeout_ms = round(1000 * (timeout if timeout is not None else connect_timeout()))
        conf["connect"] = {
            "endpoints": list(connect),
            "timeout_ms": timeout_ms,
            "exit_on_failure": True,
        }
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


def open_session(conf: dict, credentials: str | None = None) -> zenoh.Session:
    """Open a Zenoh session from a config dict (call after any fork, never before); a session
    that does not open raises SessionError saying which endpoint or file and what to do
    (``credentials`` names the password file, for that message only)."""
    global _logging_ready
    if not _logging_ready:
        zenoh.try_init_log_from_env()
        _logging_ready = True
    missing = _missing_file(conf)
    if missing:
        raise SessionError(missing, EXIT_CONFIG)
    try:
        return zenoh.open(zenoh.Config.from_json5(json.dumps(conf)))
    except zenoh.ZError as error:
        raise _classify(conf, error, credentials) from error


_FILE_KEYS = (
    "root_ca_certificate",
    "listen_certificate",
    "listen_private_key",
    "connect_certificate",
    "connect_private_key",
    "dictionary_file",
)
"""Zenoh config keys whose value names a file (TLS certificates and keys, the user dictionary)."""


def _files(conf: Mapping[str, Any], path: str = "") -> Iterator[tuple[str, str]]:
    for key, value in conf.items():
        if isinstance(value, Mapping):
            yield from _files(value, f"{path}{key}.")
        elif key in _FILE_KEYS and isinstance(value, str):
            yield f"{path}{key}", value


def _missing_file(conf: Mapping[str, Any]) -> str | None:
    """One line naming the first TLS or credentials file of ``conf`` that is not there."""
    for key, value in _files(conf):
        if not Path(value).is_file():
            return f"{value}: no such file (Zenoh's {key}, from the stack's zenoh section)"
    return None


def _host_port(endpoint: str) -> tuple[str, int] | None:
    proto, _, rest = endpoint.partition("/")
    host, _, port = rest.partition("#")[0].rpartition(":")
    if proto not in ("tcp", "tls") or not port.isdigit():
        return None
    return host.strip("[]"), int(port)


def _answers(endpoint: str) -> bool:
    """Whether anything accepts a TCP connection at ``endpoint`` (tcp/ or tls/)."""
    address = _host_port(endpoint)
    if address is None:
        return False
    try:
        with socket.create_connection(address, timeout=1.0):
            return True
    except OSError:
        return False


def _tls_refusal(endpoint: str, ca: str | None) -> str | None:
    """Why a TLS handshake with ``endpoint`` trusting ``ca`` fails, or None when it succeeds."""
    address = _host_port(endpoint)
    if address is None:
        return None
    if not ca:
        return "no root CA to trust it (zenoh.config.transport.link.tls.root_ca_certificate)"
    try:
        context = ssl.create_default_context(cafile=ca)
    except (ssl.SSLError, OSError) as error:
        return f"{ca} holds no usable CA certificate ({error})"
    context.check_hostname = False
    try:
        with (
            socket.create_connection(address, timeout=1.0) as raw,
            context.wrap_socket(raw, server_hostname=address[0]),
        ):
            return None
    except ssl.SSLCertVerificationError:
        return f"its certificate is not signed by the CA in {ca}"
    except ssl.SSLError as error:
        return f"the TLS handshake failed ({error.reason}) trusting the CA in {ca}"
    except OSError:
        return None


def _classify(
    conf: Mapping[str, Any], error: zenoh.ZError, credentials: str | None
) -> SessionError:
    """The one-line SessionError for a session that did not open."""
    text = zenoh_text(error)
    listen = conf.get("listen", {}).get("endpoints", [])
    connect = conf.get("connect", {}).get("endpoints", [])
    if "Address already in use" in text or "Cannot assign requested address" in text:
        where = [e for e in listen if (hp := _host_port(e)) and f"{hp[0]}:{hp[1]}" in text]
        endpoint = ", ".join(where or listen)
        why = (
            "the address is in use: another stack may be running there"
            if "already in use" in text
            else "no such address on this machine"
        )
        return SessionError(
            f"cannot listen on {endpoint}: {why}; pick another endpoint with --listen "
            f"ENDPOINT or --set zenoh.listen=[ENDPOINT] (e.g. tcp/127.0.0.1:7448)"
        )
    if "Endpoints must be of the form" in text or "invalid port" in text:
        return SessionError(
            f"bad endpoint among {', '.join([*listen, *connect])}: {text} "
            "(an endpoint looks like tcp/127.0.0.1:7447)",
            EXIT_CONFIG,
        )
    if "Unable to connect" in text and connect:
        return _refusal(conf, connect, credentials)
    if "TLS" in text:
        return SessionError(f"TLS: {text}", EXIT_CONFIG)
    return SessionError(f"zenoh could not open a session: {text}")


def _refusal(conf: Mapping[str, Any], connect: list[str], credentials: str | None) -> SessionError:
    """Why a client reached no router: nothing there, or a router that refused it."""
    timeout = conf["connect"].get("timeout_ms", 0) / 1000
    answering = [e for e in connect if _answers(e)]
    if not answering:
        return SessionError(
            f"no router at {', '.join(connect)} within {timeout:g} s: is `hil up` running "
            "there? (point elsewhere with --connect ENDPOINT, or wait longer with "
            "HIL_CONNECT_TIMEOUT=SECONDS)"
        )
    endpoint = answering[0]
    if endpoint.startswith("tls/"):
        ca = conf.get("transport", {}).get("link", {}).get("tls", {}).get("root_ca_certificate")
        why = _tls_refusal(endpoint, ca)
        if why:
            return SessionError(f"the router at {endpoint} is not trusted: {why}", EXIT_CONFIG)
    user = conf.get("transport", {}).get("auth", {}).get("usrpwd", {}).get("user")
    if user:
        source = f" with the password from {credentials}" if credentials else ""
        return SessionError(
            f"the router at {endpoint} refused the login of {user!r}{source} "
            "(wrong password, or a user its dictionary does not hold)",
            EXIT_CONFIG,
        )
    return SessionError(
        f"something at {endpoint} accepted the connection but no Zenoh session opened within "
        f"{timeout:g} s: not a router, one that wants TLS or a login, or one that was still "
        "starting (wait longer with HIL_CONNECT_TIMEOUT=SECONDS)"
    )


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


def client(
    section: Mapping[str, Any], connect: list[str] | None = None, timeout: float | None = None
) -> zenoh.Session:
    """A client session connected to the stack's router (or to ``connect``), giving up after
    ``timeout`` [s] (default: ``connect_timeout()``)."""
    conf = session_config(
        section, "client", connect=connect or connect_endpoints(section), timeout=timeout
    )
    return open_session(conf, section.get("credentials"))


def reliable_publisher(session: zenoh.Session, key: str) -> zenoh.Publisher:
    """A publisher whose messages are never dropped under congestion (BLOCK, reliable)."""
    return session.declare_publisher(
        key,
        encoding=zenoh.Encoding.APPLICATION_JSON,
        congestion_control=zenoh.CongestionControl.BLOCK,
        reliability=zenoh.Reliability.RELIABLE,
    )
