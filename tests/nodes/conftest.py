"""Shared fixtures for the math tests: a seeded generator, never global state."""

import numpy as np
import pytest


@pytest.fixture
def rng() -> np.random.Generator:
    return np.random.default_rng(20240607)
