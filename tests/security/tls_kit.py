"""Test secrets for the secure profile, made fresh for each test and never committed.

``make_secrets(folder)`` writes a throw-away certificate authority, a router certificate for
127.0.0.1 and localhost signed by it, and a credentials file (``user:password`` lines, Zenoh's
dictionary format) with a random password for every identity of the stack.
"""

from __future__ import annotations

import datetime
import ipaddress
import json
import secrets
import time
from dataclasses import dataclass
from pathlib import Path

import zenoh
from cryptography import x509
from cryptography.hazmat.primitives import hashes, serialization
from cryptography.hazmat.primitives.asymmetric import ec
from cryptography.x509.oid import ExtendedKeyUsageOID, NameOID

IDENTITIES = (
    "plant",
    "vehicle",
    "thrusters",
    "sensors",
    "navigation",
    "controller",
    "supervisor",
    "visualizer",
    "recorder",
    "operator",
)
"""Every user of the test dictionary: the stack's processes (a grouped one and one per node),
the recorder and an operator console."""

VALIDITY = datetime.timedelta(hours=2)


@dataclass(frozen=True)
class Secrets:
    """Where the files are, and the password of each user."""

    folder: Path
    passwords: dict[str, str]

    @property
    def ca(self) -> Path:
        return self.folder / "ca.pem"

    @property
    def credentials(self) -> Path:
        return self.folder / "credentials"

    def overrides(self, port: int) -> dict[str, object]:
        """Dotted-key overrides that point the secure profile at these files and ``port``."""
        return {
            "zenoh.listen": [f"tls/127.0.0.1:{port}"],
            "zenoh.credentials": str(self.credentials),
            "zenoh.config.transport.link.tls.root_ca_certificate": str(self.ca),
            "zenoh.router.transport.link.tls.listen_certificate": str(self.folder / "router.pem"),
            "zenoh.router.transport.link.tls.listen_private_key": str(self.folder / "router.key"),
            "zenoh.router.transport.auth.usrpwd.dictionary_file": str(self.credentials),
        }

    def set_args(self, port: int) -> list[str]:
        """The same overrides as ``hil --set`` arguments (paths only, never a password)."""
        out = []
        for key, value in self.overrides(port).items():
            out += ["--set", f"{key}={json.dumps(value) if isinstance(value, list) else value}"]
        return out


def _name(common_name: str) -> x509.Name:
    return x509.Name([x509.NameAttribute(NameOID.COMMON_NAME, common_name)])


def _pem(key: ec.EllipticCurvePrivateKey) -> bytes:
    return key.private_bytes(
        serialization.Encoding.PEM,
        serialization.PrivateFormat.PKCS8,
        serialization.NoEncryption(),
    )


def make_secrets(folder: Path) -> Secrets:
    """Write ca.pem, router.pem, router.key and credentials into ``folder``."""
    folder.mkdir(parents=True, exist_ok=True)
    now = datetime.datetime.now(datetime.UTC)
    ca_key = ec.generate_private_key(ec.SECP256R1())
    ca = (
        x509.CertificateBuilder()
        .subject_name(_name("auv-hil test CA"))
        .issuer_name(_name("auv-hil test CA"))
        .public_key(ca_key.public_key())
        .serial_number(x509.random_serial_number())
        .not_valid_before(now - datetime.timedelta(minutes=5))
        .not_valid_after(now + VALIDITY)
        .add_extension(x509.BasicConstraints(ca=True, path_length=0), critical=True)
        .sign(ca_key, hashes.SHA256())
    )
    key = ec.generate_private_key(ec.SECP256R1())
    names = [x509.DNSName("localhost"), x509.IPAddress(ipaddress.ip_address("127.0.0.1"))]
    cert = (
        x509.CertificateBuilder()
        .subject_name(_name("router.auv-hil.test"))
        .issuer_name(ca.subject)
        .public_key(key.public_key())
        .serial_number(x509.random_serial_number())
        .not_valid_before(now - datetime.timedelta(minutes=5))
        .not_valid_after(now + VALIDITY)
        .add_extension(x509.SubjectAlternativeName(names), critical=False)
        .add_extension(x509.BasicConstraints(ca=False, path_length=None), critical=True)
        .add_extension(x509.ExtendedKeyUsage([ExtendedKeyUsageOID.SERVER_AUTH]), critical=False)
        .sign(ca_key, hashes.SHA256())
    )
    (folder / "ca.pem").write_bytes(ca.public_bytes(serialization.Encoding.PEM))
    (folder / "router.pem").write_bytes(cert.public_bytes(serialization.Encoding.PEM))
    (folder / "router.key").write_bytes(_pem(key))
    (folder / "router.key").chmod(0o600)
    passwords = {user: secrets.token_urlsafe(18) for user in IDENTITIES}
    (folder / "credentials").write_text("".join(f"{u}:{p}\n" for u, p in passwords.items()))
    (folder / "credentials").chmod(0o600)
    return Secrets(folder, passwords)


def secure_client(
    port: int,
    ca: Path | None,
    user: str | None,
    password: str | None,
    scheme: str = "tls",
    timeout_ms: int = 2000,
) -> zenoh.Session:
    """A bare zenoh-python client (not the runtime's helper): TLS trusting ``ca``, logging in as
    ``user`` when given. Raises zenoh.ZError when the router refuses it."""
    conf: dict = {
        "mode": "client",
        "connect": {
            "endpoints": [f"{scheme}/127.0.0.1:{port}"],
            "timeout_ms": timeout_ms,
            "exit_on_failure": True,
        },
        "scouting": {"multicast": {"enabled": False}},
        "transport": {},
    }
    if ca is not None:
        conf["transport"]["link"] = {"tls": {"root_ca_certificate": str(ca)}}
    if user is not None:
        conf["transport"]["auth"] = {"usrpwd": {"user": user, "password": password}}
    return zenoh.open(zenoh.Config.from_json5(json.dumps(conf)))


def secure_client_retrying(
    port: int,
    ca: Path | None,
    user: str,
    password: str,
    timeout: float = 30.0,
    scheme: str = "tls",
):
    """``secure_client`` retried until the router listens (for a stack that is starting)."""
    deadline = time.monotonic() + timeout
    while True:
        try:
            return secure_client(port, ca, user, password, scheme)
        except zenoh.ZError:
            if time.monotonic() > deadline:
                raise
            time.sleep(0.2)
