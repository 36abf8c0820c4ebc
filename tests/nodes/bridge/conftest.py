"""Fixtures of the bridge tests; the helpers live in ``bridge_kit`` beside this file."""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path

import pytest
from bridge_kit import Device


@pytest.fixture
def device(tmp_path: Path) -> Iterator[Device]:
    dev = Device(tmp_path)
    yield dev
    dev.stop()
