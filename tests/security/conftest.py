"""Fixtures of the security tests: fresh secrets per test, a free port."""

from __future__ import annotations

import pytest
from hil_testkit import pick_port
from tls_kit import Secrets, make_secrets


@pytest.fixture
def port() -> int:
    return pick_port()


@pytest.fixture
def secrets_dir(tmp_path) -> Secrets:
    """A throw-away CA, router certificate and credentials in ``tmp_path/secrets``."""
    return make_secrets(tmp_path / "secrets")
