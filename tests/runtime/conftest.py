"""Fixtures of the runtime tests; the helpers live in ``hil_testkit`` beside this file."""

from __future__ import annotations

import pytest
from hil_testkit import pick_port, read_mcap, stack_runs


@pytest.fixture
def port() -> int:
    """A distinct free port per test, for ``--listen tcp/127.0.0.1:PORT``."""
    return pick_port()


@pytest.fixture(scope="session")
def demo_recordings(tmp_path_factory) -> dict:
    """The demo recorded once in-process and once in lockstep, shared by several tests."""
    tmp = tmp_path_factory.mktemp("demo")
    sim, up, sim_run, up_run = stack_runs(tmp, pick_port())
    assert sim_run.returncode == 0, sim_run.stdout + sim_run.stderr
    assert up_run.returncode == 0, up_run.stdout + up_run.stderr
    return {"sim": read_mcap(sim), "lockstep": read_mcap(up), "up_run": up_run, "dir": tmp}
